"""A campaign's progress on the terminal: flights done, flights per second and the time left."""

from __future__ import annotations

import time

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn


class FlightsBar:
    """Flights done, flights per second and the time left."""

    def __init__(self, total: int, name: str, console: Console) -> None:
        self._progress = Progress(
            TextColumn(f"{name[:24]:<24}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[rate]} flights/s"),
            TimeRemainingColumn(),
            console=console,
            transient=False,
        )
        self._task = self._progress.add_task(name, total=total, rate="-")
        self._start: tuple[float, int] | None = None
        self._progress.start()

    def update(self, done: int, total: int) -> None:
        now = time.perf_counter()
        if self._start is None:
            self._start = (now, done)
        t0, d0 = self._start
        rate = f"{(done - d0) / (now - t0):.2f}" if now > t0 and done > d0 else "-"
        self._progress.update(self._task, completed=done, total=total, rate=rate)

    def close(self) -> None:
        self._progress.stop()
