"""A generated block of README.md or a docs/ page: the runs it needs, how its table and its
figures are made from them."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from docs.runs import Job, Outcome

Outcomes = dict[Job, Outcome]


def _no_jobs(figures: bool) -> list[Job]:
    return []


@dataclass(frozen=True)
class Block:
    """A generated block: the runs it needs, its table, and the figures it draws.

    ``jobs(figures)`` may ask for more runs when the figures are drawn too; ``table`` gets the
    outcomes of the runs it asked for; ``draw`` the same (with their traces) and the folder to
    write into, and returns the files it wrote. A campaign runs itself instead: ``campaign``
    gets the workers and the figures' folder (or None) and returns its table and files.
    """

    name: str
    summary: str
    jobs: Callable[[bool], list[Job]] = _no_jobs
    table: Callable[[Outcomes], str] | None = None
    draw: Callable[[Outcomes, Path], list[str]] | None = None
    campaign: Callable[[int, Path | None], tuple[str, list[str]]] | None = None
    cheap: bool = True
    figures: tuple[str, ...] = field(default=())
    machine_bound: bool = False
    """Its figures are the machine's (speed, lateness): a new run writes new ones."""
