"""The documentation's generated blocks: text between ``<!-- NAME:begin -->`` and
``<!-- NAME:end -->``, in README.md or one of the docs/ pages.

One pair of markers a block, each on a line of its own, so that regenerating a block rewrites
those lines only and merges with any other edit of the page. A block is found where its markers
are: moving it to another page needs no change here.
"""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
PAGES = ROOT / "docs"


def documents() -> list[Path]:
    """README.md and every docs/ page, the files a block may sit in."""
    return [README, *sorted(PAGES.glob("*.md"))]


def markers(name: str) -> tuple[str, str]:
    return f"<!-- {name}:begin -->\n", f"<!-- {name}:end -->\n"


def holder(name: str) -> Path:
    """The one file that holds the block ``name`` (ValueError when none or several do)."""
    begin, _ = markers(name)
    found = [path for path in documents() if begin in path.read_text(encoding="utf-8")]
    if len(found) != 1:
        where = ", ".join(str(path.relative_to(ROOT)) for path in found) or "no file"
        raise ValueError(f"block {name}: expected in one file of README.md and docs/, in {where}")
    return found[0]


def block(text: str, name: str) -> str:
    """The text between the markers of ``name`` (ValueError when they are missing)."""
    begin, end = markers(name)
    if text.count(begin) != 1 or text.count(end) != 1:
        raise ValueError(f"expected one pair of markers {begin.strip()} {end.strip()}")
    start = text.index(begin) + len(begin)
    stop = text.index(end, start)
    return text[start:stop]


def replace(text: str, name: str, body: str) -> str:
    """``text`` with the block of ``name`` replaced by ``body``."""
    old = block(text, name)
    begin, _ = markers(name)
    start = text.index(begin) + len(begin)
    return text[:start] + body + text[start + len(old) :]


def read(name: str) -> str:
    """The block ``name`` as its file holds it."""
    return block(holder(name).read_text(encoding="utf-8"), name)


def write(name: str, body: str) -> Path:
    """Write ``body`` into the block ``name`` where it is; the file written."""
    path = holder(name)
    path.write_text(replace(path.read_text(encoding="utf-8"), name, body), encoding="utf-8")
    return path
