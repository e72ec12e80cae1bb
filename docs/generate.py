"""The documentation's measured tables and figures, regenerated from the code and the scenarios.

    .venv/bin/python docs/generate.py            # every block and figure (make docs)
    .venv/bin/python docs/generate.py NAME ...   # those blocks only
    .venv/bin/python docs/generate.py --check    # exit 1 naming each block a page has stale
    .venv/bin/python docs/generate.py --print    # the tables on stdout, nothing written
    .venv/bin/python docs/generate.py --list     # the blocks, their cost and their figures

Each block sits in README.md or a docs/ page (whichever holds its markers) between
``<!-- NAME:begin -->`` and ``<!-- NAME:end -->``. Its first line names the command that
writes it. The cheap blocks (lockstep and offline runs, 20 s of runs in all) are held equal to
their pages by tests/test_readme.py, a tripwire for every block: the code that changes one of
them changes them all. The others (the larger tables, and the campaigns, minutes each) are not
run by the tests: their line says when they were last written and what that took, and stays as
it is while a new run gives the same table.
"""

from __future__ import annotations

import argparse
import datetime
import os
import re
import sys
import time
from collections.abc import Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:  # run as a file: the repository's packages and docs importable
    sys.path.insert(0, str(ROOT))

from docs import readme  # noqa: E402
from docs.blocks import Block  # noqa: E402
from docs.runs import execute_all  # noqa: E402

FIGURES = ROOT / "docs" / "figures"
COMMAND = ".venv/bin/python docs/generate.py"
STAMP = re.compile(r"` on \d{4}-\d\d-\d\d, in [\d.]+ (s|min) on \d+ cores;")


def header(block: Block, stamp: str = "") -> str:
    """The block's first line: the command that writes it, and who holds it to the code."""
    command = f"`{COMMAND} {block.name}`"
    if block.cheap:
        return f"(written by {command}; a test holds it to the code)\n\n"
    if block.machine_bound:
        return f"(written by {command}{stamp}; this machine's figures, not run by the tests)\n\n"
    return f"(written by {command}{stamp}; deterministic, not run by the tests)\n\n"


def blocks() -> list[Block]:
    from docs.figures import (
        campaigns,
        compensation_cases,
        frame_loss_cases,
        join_cases,
        loss_cases,
        noise_and_compensation,
        plant_cases,
        simulation,
        speed,
    )

    return [
        *simulation.BLOCKS,
        *noise_and_compensation.BLOCKS,
        *compensation_cases.BLOCKS,
        *plant_cases.BLOCKS,
        *loss_cases.BLOCKS,
        *frame_loss_cases.BLOCKS,
        *join_cases.BLOCKS,
        *campaigns.BLOCKS,
        *speed.BLOCKS,
    ]


def produce(
    chosen: Sequence[Block], workers: int, figures: Path | None
) -> tuple[dict[str, str], float]:
    """The tables (their headers excluded) of the chosen blocks that are made of runs, all of
    whose runs share one pool of ``workers``, and the seconds that took."""
    made = [block for block in chosen if block.campaign is None]
    wanted = {block.name: block.jobs(figures is not None) for block in made}
    started = time.perf_counter()
    jobs = [job for block in made for job in wanted[block.name]]
    outcomes = execute_all(jobs, workers, traces=figures is not None)
    tables: dict[str, str] = {}
    for block in made:
        assert block.table is not None, block.name
        mine = {job: outcomes[job] for job in wanted[block.name]}
        tables[block.name] = block.table(mine)
        if figures is not None and block.draw is not None:
            _wrote(block.draw(mine, figures))
    return tables, time.perf_counter() - started


def run_campaign(block: Block, workers: int, figures: Path | None) -> tuple[str, float]:
    """A campaign block's table and the seconds it took."""
    assert block.campaign is not None, block.name
    started = time.perf_counter()
    table, written = block.campaign(workers, figures)
    _wrote(written)
    return table, time.perf_counter() - started


def _wrote(names: list[str]) -> None:
    for name in names:
        sys.stderr.write(f"wrote {FIGURES.relative_to(ROOT) / name}\n")


def stamp(seconds: float) -> str:
    """When a campaign's table was written, and what it took on this machine."""
    took = f"{seconds:.0f} s" if seconds < 120 else f"{seconds / 60:.1f} min"
    return f" on {datetime.date.today().isoformat()}, in {took} on {os.cpu_count()} cores"


def updated(text: str, block: Block, table: str, seconds: float) -> str:
    """A page's ``text`` with ``block`` written; a campaign's stamp stays while its table does."""
    if block.cheap:
        return readme.replace(text, block.name, header(block) + table)
    old = readme.block(text, block.name)
    first, _, old_table = old.partition("\n\n")
    found = STAMP.search(first)
    if found and old_table == table:
        return text
    return readme.replace(text, block.name, header(block, stamp(seconds)) + table)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("names", nargs="*", help="blocks to write (default: all)")
    parser.add_argument("--check", action="store_true", help="compare, write nothing")
    parser.add_argument("--print", action="store_true", help="print the tables, write nothing")
    parser.add_argument("--cheap", action="store_true", help="the blocks the tests check only")
    parser.add_argument("--no-figures", action="store_true", help="the tables only")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--list", action="store_true", help="name the blocks and stop")
    args = parser.parse_args(argv)
    known = {block.name: block for block in blocks()}
    if args.list:
        for block in known.values():
            cost = "cheap, tested" if block.cheap else "not run by the tests"
            drawn = f"; draws {', '.join(block.figures)}" if block.figures else ""
            sys.stdout.write(f"{block.name:<22} {block.summary} ({cost}{drawn})\n")
        return 0
    unknown = [name for name in args.names if name not in known]
    if unknown:
        parser.error(f"no block {', '.join(unknown)} (--list names them)")
    chosen = [known[n] for n in args.names] if args.names else list(known.values())
    if args.cheap:
        chosen = [block for block in chosen if block.cheap]
    figures = None if args.check or args.print or args.no_figures else FIGURES
    # the tested blocks share one pool; each other one runs alone, so its stamp says what it took
    tables, seconds = produce([b for b in chosen if b.cheap], args.workers, figures)
    sys.stderr.write(f"the tested blocks: {seconds:.1f} s on {args.workers} workers\n")
    stale: list[str] = []
    for block in chosen:
        took = seconds
        if block.campaign is not None:
            try:
                tables[block.name], took = run_campaign(block, args.workers, figures)
            except RuntimeError as error:  # what it reads is not there, or a run failed
                sys.stderr.write(f"{block.name}: not written: {error}\n")
                stale.append(block.name)
                continue
        elif not block.cheap:
            alone, took = produce([block], args.workers, figures)
            tables[block.name] = alone[block.name]
        if not block.cheap:  # written as soon as it is done: these take minutes
            sys.stderr.write(f"{block.name}: {took:.1f} s\n")
        page = readme.holder(block.name)
        text = page.read_text(encoding="utf-8")
        if args.print:
            sys.stdout.write(f"{block.name}:\n{tables[block.name]}\n")
        elif args.check:
            current = readme.block(text, block.name)
            fresh = header(block) + tables[block.name]
            if current != fresh and (block.cheap or _table(text, block.name) != tables[block.name]):
                stale.append(block.name)
                sys.stdout.write(
                    f"{page.relative_to(ROOT)}: block {block.name} is stale: "
                    f"{COMMAND} {block.name}\n"
                )
        else:
            page.write_text(updated(text, block, tables[block.name], took), encoding="utf-8")
    return 1 if stale else 0


def _table(text: str, name: str) -> str:
    return readme.block(text, name).partition("\n\n")[2]


if __name__ == "__main__":
    sys.exit(main())
