"""Reading the tables users give (catalogues, tiles, homes): FITS, ECSV or CSV by file name,
with one-line errors."""

from __future__ import annotations

import io
import warnings
from pathlib import Path

from .errors import InputError

__all__ = ["TABLE_FORMATS", "table_format", "read_table_file"]

TABLE_FORMATS = {
    ".fits": "fits",
    ".fit": "fits",
    ".fz": "fits",
    ".ecsv": "ascii.ecsv",
    ".csv": "ascii.csv",
}


def table_format(name: str, what: str) -> str:
    """astropy's format name for a file called ``name``; ``what`` names the table in errors."""
    suffix = "." + name.rsplit(".", 1)[-1].lower() if "." in name else ""
    fmt = TABLE_FORMATS.get(suffix)
    if fmt is None:
        raise InputError(f"{name}: unknown {what} format (use .fits, .ecsv or .csv)")
    return fmt


def read_table_file(path: str | Path, what: str, data: bytes | None = None):
    """The astropy Table in file ``path`` (or in its bytes ``data``, e.g. package data): a
    missing, unknown or unreadable file is one ``InputError`` line naming it and ``what``."""
    from astropy.table import Table  # heavy: only when a table is read

    where = str(path)
    if data is None and not Path(path).is_file():
        raise InputError(f"{where}: no such {what} file")
    fmt = table_format(where, what)
    try:
        with warnings.catch_warnings():  # a truncated file: the error below is the one line
            warnings.simplefilter("ignore")
            if data is None:
                return Table.read(path, format=fmt)
            if fmt == "fits":
                return Table.read(io.BytesIO(data), format=fmt)
            return Table.read(data.decode("utf-8").splitlines(), format=fmt)
    except Exception as exc:  # astropy raises many kinds; the user needs one line
        first = (str(exc).splitlines() or [type(exc).__name__])[0]
        raise InputError(f"{where}: cannot read {what}: {first}") from None
