"""What the command line's commands share: a progress bar that appears only for long jobs, and
an output folder written beside its target and moved into place only when complete."""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

from cadc.errors import CadcError

__all__ = ["LazyProgress", "staging"]


class LazyProgress:
    """A progress bar on ``console`` that appears only when a job takes longer than a second."""

    def __init__(self, console: Console) -> None:
        self._console = console
        self._progress: Progress | None = None
        self._tasks: dict[str, Any] = {}
        self._start = time.perf_counter()

    def update(self, key: str, fraction: float) -> None:
        if self._progress is None:
            if time.perf_counter() - self._start < 1.0:
                return
            self._progress = Progress(
                TextColumn("{task.description:<16}"),
                BarColumn(),
                TextColumn("{task.percentage:>3.0f}%"),
                TimeRemainingColumn(),
                console=self._console,
                transient=False,
            )
            self._progress.start()
        if key not in self._tasks:
            self._tasks[key] = self._progress.add_task(key, total=1.0)
        self._progress.update(self._tasks[key], completed=fraction)

    def callback(self, key: str) -> Callable[[float], None]:
        return lambda f: self.update(key, f)

    def close(self) -> None:
        if self._progress is not None:
            self._progress.stop()


@contextmanager
def staging(target: Path) -> Iterator[Path]:
    """Write into a fresh folder beside ``target`` and move it into place only when done."""
    target = target.resolve()
    target.parent.mkdir(parents=True, exist_ok=True)
    if target.exists() and not target.is_dir():
        raise CadcError(f"--out {target}: exists and is not a folder")
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}-", dir=target.parent))
    try:
        yield tmp
        clash = [p.name for p in tmp.iterdir() if (target / p.name).is_dir()]
        if clash:  # checked before anything moves, so the folder is never left half-written
            raise CadcError(f"--out {target}: {', '.join(clash)} is a folder there; remove it")
        target.mkdir(exist_ok=True)
        for item in tmp.iterdir():
            os.replace(item, target / item.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
