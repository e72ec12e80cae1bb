"""A progress bar on a terminal, nothing otherwise."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from tqdm import tqdm


@contextmanager
def progress_bar(total: float, label: str, unit: str = "s") -> Iterator[Callable[[float], None]]:
    """Yields ``update(done)``; draws on stderr only when stderr is a terminal."""
    bar = tqdm(
        total=total,
        desc=label,
        unit=unit,
        disable=not sys.stderr.isatty(),
        leave=False,
        bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} {unit} [{elapsed}]",
    )

    def update(done: float) -> None:
        bar.update(min(done, total) - bar.n)  # tqdm itself limits how often it redraws

    try:
        yield update
    finally:
        bar.close()
