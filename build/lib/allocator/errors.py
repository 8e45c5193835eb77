"""The one exception type for bad user input (catalogue, TOML, command-line value).

The command line turns it into a one-line message and exit code 2.
"""

__all__ = ["InputError"]


class InputError(ValueError):
    """A user-supplied input is invalid; the message names the file, row or key."""
