"""Progress of long commands, always on stderr (stdout carries the results and --json).

On a terminal it is a rich progress bar. Anywhere else (CI logs, ``| tee``, a notebook, a job scheduler) a bar
draws nothing until it ends, and a command of minutes looks hung; there it is plain lines instead, about
twenty per command, each with the count and the elapsed time.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from rich.console import Console

PLAIN_LINES = 20
"""About how many lines a command prints without a terminal."""

Tick = Callable[[int, int], None]
"""``tick(done, total)``, as the experiment runners call it."""


@contextmanager
def progress(label: str, total: int, unit: str, transient: bool = False,
             console: Console | None = None) -> Iterator[Tick]:
    """Report ``done`` of ``total`` ``unit`` under ``label``; ``transient`` clears the bar at the end."""
    console = console or Console(stderr=True)
    if console.is_terminal:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        with Progress(TextColumn(label), BarColumn(), MofNCompleteColumn(), TextColumn(unit), TimeElapsedColumn(),
                      console=console, transient=transient) as bar:
            task = bar.add_task(unit, total=total)
            yield lambda done, new_total: bar.update(task, completed=done, total=new_total)
        return
    yield _plain_lines(label, total, unit)


def _plain_lines(label: str, total: int, unit: str) -> Tick:
    start = time.monotonic()
    printed = -1

    def tick(done: int, new_total: int) -> None:
        nonlocal printed
        new_total = new_total or total
        step = max(1, -(-new_total // PLAIN_LINES))
        # A line at each step and at the end; a repeated count (a runner reporting twice) prints nothing.
        if done == printed or (done % step and done != new_total):
            return
        printed = done
        print(f"{label}: {done}/{new_total} {unit} ({time.monotonic() - start:.0f} s)", file=sys.stderr, flush=True)

    print(f"{label}: 0/{total} {unit}", file=sys.stderr, flush=True)
    printed = 0
    return tick
