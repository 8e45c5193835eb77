"""Regenerate the README's configuration table from the parameters' one definition.

python scripts/config_table.py           # print it
python scripts/config_table.py --write   # replace it in README.md, between its markers
"""

import argparse
import sys
from pathlib import Path

from echidna_sim.pipeline.run_config import config_table

README = Path(__file__).resolve().parent.parent / "README.md"
BEGIN, END = "<!-- config-table:begin -->", "<!-- config-table:end -->"


def replaced(text: str, table: str) -> str:
    head, sep, rest = text.partition(BEGIN)
    _, sep2, tail = rest.partition(END)
    if not (sep and sep2):
        raise SystemExit(f"{README}: no {BEGIN} ... {END} markers")
    return f"{head}{BEGIN}\n{table}{END}{tail}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help="write it into README.md")
    args = ap.parse_args()
    table = config_table()
    if args.write:
        README.write_text(replaced(README.read_text(), table))
    else:
        sys.stdout.write(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
