"""The scenario and sweep file references, written from the schemas into their page.

    .venv/bin/python docs/reference.py           # write both blocks (make reference)
    .venv/bin/python docs/reference.py --check   # exit 1 naming each block that is stale

The blocks ``reference`` and ``sweep-reference`` sit wherever their markers are (today
docs/scenario-reference.md); tests/test_config.py and tests/test_sweep.py hold them to the schemas.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:  # run as a file: the repository's packages and docs importable
    sys.path.insert(0, str(ROOT))

from docs import readme  # noqa: E402
from mecanum_hil.mecanum.reference import SECTIONS, SWEEP_SECTIONS, markdown_reference  # noqa: E402

BLOCKS = {"reference": SECTIONS, "sweep-reference": SWEEP_SECTIONS}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--check", action="store_true", help="compare, write nothing")
    args = parser.parse_args(argv)
    stale = []
    for name, sections in BLOCKS.items():
        fresh = markdown_reference(sections)
        if not args.check:
            readme.write(name, fresh)
        elif readme.read(name) != fresh:
            stale.append(name)
            sys.stdout.write(f"{readme.holder(name).relative_to(ROOT)}: block {name} is stale\n")
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())
