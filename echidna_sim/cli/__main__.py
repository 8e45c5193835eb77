"""``python -m echidna_sim.cli``: the ``echidna-sim`` command."""

import sys

from echidna_sim.cli import main

sys.exit(main())
