"""Where a command will write, checked before it starts its work.

A sweep that runs for minutes and then fails on a read-only folder, or on an ``--out`` that names a file, loses
its results; so every command checks its output locations first and reports the first bad one as one line
(exit 2). The check leaves nothing behind: it creates no folder, only a probe file that it deletes at once.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable
from pathlib import Path

from afsp.cli.app import UsageError

FIGURE_SUFFIXES = (".png", ".pdf", ".svg", ".jpg", ".jpeg")
"""What matplotlib writes by the name's suffix; without one it would append ``.png`` to the name it was given."""


def check_out_dir(path: Path | None, option: str = "--out") -> Path | None:
    """A folder the command writes into (made later, when there is something to write)."""
    if path is None:
        return None
    if path.exists() and not path.is_dir():
        raise UsageError(f"{option}: {path} is a file; expected a folder to write into")
    _check_writable_below(path, option)
    return path


def check_out_file(path: Path | None, option: str, suffixes: Iterable[str] | None = None) -> Path | None:
    """A file the command writes (its folder is made later); ``suffixes`` are the accepted name endings."""
    if path is None:
        return None
    if path.is_dir():
        raise UsageError(f"{option}: {path} is a folder; expected a file name"
                         + (f" ending in {_or(suffixes)}" if suffixes else ""))
    if suffixes is not None and path.suffix.lower() not in tuple(suffixes):
        raise UsageError(f"{option}: expected a file name ending in {_or(suffixes)}, got {str(path)!r}")
    if path.exists() and not os.access(path, os.W_OK):
        raise UsageError(f"{option}: cannot write {path}: the file is read-only")
    _check_writable_below(path.parent, option, shown=path)
    return path


def check_memory_file(path: Path | None, option: str = "--memory") -> Path | None:
    """The refinement memory (SQLite): a file, in a folder where SQLite can also write its journal."""
    return check_out_file(path, option)


def _check_writable_below(folder: Path, option: str, shown: Path | None = None) -> None:
    """The nearest existing folder on the way to ``folder`` must take a new file: that is where ``mkdir`` and
    the write will happen, and a probe there catches read-only mounts, permissions and pseudo file systems
    (/sys, /proc) alike, for root too (for whom ``os.access`` says yes to everything)."""
    shown = shown or folder
    existing = folder.absolute()
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise UsageError(f"{option}: cannot write {shown}: {existing} is a file, not a folder")
    try:
        with tempfile.TemporaryFile(dir=existing):
            pass
    except OSError as exc:
        raise UsageError(f"{option}: cannot write {shown}: {exc.strerror or exc} in {existing}") from None


def _or(suffixes: Iterable[str] | None) -> str:
    items = list(suffixes or ())
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " or " + items[-1]
