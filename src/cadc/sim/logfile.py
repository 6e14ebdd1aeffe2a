"""The flight log on disk: ``log.parquet`` (default) or ``log.csv`` (docs/reference/cli.md).

Both files hold the same named columns (:func:`cadc.sim.result.log_columns`), one row per inner
step, or per ``every``-th step when decimated. They are written from the arrays the engine filled:
each column is a strided view into them, and only one slice of rows at a time is copied (a Parquet
row group, or a block of CSV lines), so writing a log needs a few megabytes on top of the flight,
whatever its length. :class:`ParquetStream` writes ``log.parquet`` while the flight runs (the
file that :func:`write_parquet` writes after it), so that ``cadc run`` is left with the figures
when the flight ends.

The CSV file is byte for byte what ``numpy.savetxt(..., fmt="%.9g")`` of the whole log wrote
before (9 significant digits); the Parquet file keeps every float64 exactly and ``flags`` as int64.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Literal, Protocol

import numpy as np

from cadc.errors import ConfigError
from cadc.indices import DIST_NAMES, INPUT_NAMES, STATE_NAMES

LogFormat = Literal["parquet", "csv"]
LOG_FORMATS: tuple[str, ...] = ("parquet", "csv")
#: rows per Parquet row group and per block of CSV lines
ROWS_PER_CHUNK = 16384
_CSV_ROWS_PER_BLOCK = 8192


class LogSource(Protocol):
    """What the writers need of a result (:class:`cadc.sim.result.SimulationResult` has it)."""

    def log_blocks(self) -> list[np.ndarray]: ...


def log_columns() -> list[str]:
    """Column names of ``log.csv`` / ``log.parquet`` (docs/reference/cli.md), plus the ``flags``
    bitmask."""
    cols = ["time"]
    cols += list(STATE_NAMES)
    cols += [f"ref_{n}" for n in STATE_NAMES]
    cols += [f"cmd_{n}" for n in INPUT_NAMES]
    cols += [f"applied_{n}" for n in INPUT_NAMES]
    cols += [f"true_{n}" for n in DIST_NAMES]
    cols += [f"est_{n}" for n in DIST_NAMES]
    cols += ["wind_n", "wind_e", "wind_d"]  # docs/real-world.md: the wind at the vehicle [m/s]
    cols += [f"meas_{n}" for n in STATE_NAMES]  # what the controllers measured (NaN: missing)
    cols += [f"rotor_speed_{i}" for i in range(1, 5)]  # actual [rad/s]
    cols += ["flags"]
    return cols


def _check_every(every: int) -> int:
    if isinstance(every, bool) or not isinstance(every, int | np.integer) or every < 1:
        raise ConfigError(
            f"log every: expected a whole number >= 1 (1 keeps every step), got {every!r}"
        )
    return int(every)


def log_fields(result: LogSource, every: int = 1) -> list[tuple[str, np.ndarray]]:
    """(name, (k,) view) for every log column, in file order; views share the result's memory.

    Parameters
    ----------
    result : SimulationResult (anything with ``log_blocks()``)
    every : int
        Keep every ``every``-th inner step (1: all of them), starting with the first.
    """
    return _fields(result.log_blocks(), _check_every(every))


def _fields(blocks: list[np.ndarray], every: int) -> list[tuple[str, np.ndarray]]:
    names = log_columns()
    views: list[np.ndarray] = []
    for block in blocks:
        if block.ndim == 1:
            views.append(block[::every])
        else:
            views.extend(block[::every, j] for j in range(block.shape[1]))
    if len(views) != len(names):  # a block added without its column names, or the reverse
        raise RuntimeError(f"log has {len(views)} columns but {len(names)} names")
    return list(zip(names, views, strict=True))


def _chunks(n: int, size: int) -> Iterator[slice]:
    for start in range(0, n, size):
        yield slice(start, min(start + size, n))


#: [bytes] each row group's column is dictionary-encoded while its distinct values fit in this
#: much: a column that holds one value (no wind, a fixed yaw; the flags) then costs a few bytes
#: a row group, and one whose values do not repeat falls back to plain after its first batch
DICTIONARY_PAGE_LIMIT = 256


class _RowGroups:
    """A ``log.parquet`` being written: :meth:`write` adds the rows of ``fields`` as a row group.

    Float columns are written plain, without compression: a flight's floats do not repeat, and
    Snappy saves a sixth of the file for two fifths more time (``benchmarks/outputs.py``'s 600 s
    circle, medians of three on one machine: 255 MB in 0.94 s with Snappy, 307 MB in 0.65 s
    without). The dictionary (:data:`DICTIONARY_PAGE_LIMIT`) leaves the columns that hold one
    value a few bytes a row group (the circle: 270 MB), whichever row group they are constant in.

    Each row group's columns are copied into one contiguous buffer per column, allocated once
    and reused (Arrow reads them in place), so the write allocates ``ROWS_PER_CHUNK`` rows of
    the log, not a row group's worth of Arrow arrays each time (nor pandas, which ``pa.array``
    imports). The buffers of a block of columns (the 12 states, say) are the rows of one
    array, filled by one transposing copy, and a full row group's Arrow table over them is made
    once: a row group costs a dozen calls from Python, so that :class:`ParquetStream`'s thread
    seldom asks the flight for the GIL.
    """

    def __init__(self, path: Path, blocks: list[np.ndarray], every: int) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        self._pa, self._path = pa, path
        self._views = [block[::every] for block in blocks]
        fields = _fields(blocks, every)  # the names, and the count of columns checked
        self.rows = len(fields[0][1])
        self._size = max(1, min(self.rows, ROWS_PER_CHUNK))
        self._buffers = [
            np.empty((self._size,) if v.ndim == 1 else (v.shape[1], self._size),
                     np.int64 if v.dtype.kind in "iu" else np.float64)
            for v in self._views
        ]  # fmt: skip
        # each column's buffer, in file order: a 1-D block's, or a row of a 2-D block's
        self._columns = [col for buf in self._buffers for col in ([buf] if buf.ndim == 1 else buf)]
        types = [pa.int64() if c.dtype == np.int64 else pa.float64() for c in self._columns]
        self._types = types
        self._schema = pa.schema(list(zip((name for name, _ in fields), types, strict=True)))
        self._full = self._table(self._size)
        self._writer = pq.ParquetWriter(
            path,
            self._schema,
            compression="none",
            use_dictionary=True,
            dictionary_pagesize_limit=DICTIONARY_PAGE_LIMIT,
            write_statistics=False,
        )

    def _table(self, m: int) -> object:
        pa = self._pa
        arrays = [
            pa.Array.from_buffers(typ, m, [None, pa.py_buffer(col[:m])])
            for col, typ in zip(self._columns, self._types, strict=True)
        ]
        return pa.Table.from_arrays(arrays, schema=self._schema)

    def write(self, rows: slice) -> None:
        """Add rows ``rows`` (at most :data:`ROWS_PER_CHUNK`) of every column as one row group."""
        m = rows.stop - rows.start
        for buf, view in zip(self._buffers, self._views, strict=True):
            if view.ndim == 1:
                np.copyto(buf[:m], view[rows], casting="same_kind")
            else:
                np.copyto(buf[:, :m], view[rows].T, casting="same_kind")
        # written (encoded and copied into the file's pages) before the buffers are reused
        self._writer.write_table(self._full if m == self._size else self._table(m))

    def close(self) -> None:
        self._writer.close()

    def abandon(self) -> None:
        """Close after a failed write, keeping that failure (not one of closing), and remove the
        partial file."""
        with contextlib.suppress(Exception):
            self._writer.close()
        with contextlib.suppress(OSError):
            self._path.unlink(missing_ok=True)


def write_parquet(result: LogSource, path: str | os.PathLike[str], every: int = 1) -> Path:
    """Write ``log.parquet``: the log columns, one row group per :data:`ROWS_PER_CHUNK` rows
    (the layout and encodings of :class:`_RowGroups`; :class:`ParquetStream` writes the same
    file while the flight runs)."""
    path = Path(path)
    groups = _RowGroups(path, result.log_blocks(), _check_every(every))
    try:
        for rows in _chunks(groups.rows, ROWS_PER_CHUNK) if groups.rows else [slice(0, 0)]:
            groups.write(rows)
    except BaseException:
        groups.abandon()
        raise
    groups.close()
    return path


class ParquetStream:
    """``log.parquet`` written while the flight runs: a thread writes each row group as soon as
    the engine has filled its rows, so that when the flight ends only the last one is left.

    The file is the one :func:`write_parquet` writes of the flight's result, byte for byte.
    The compiled engine runs without the GIL (``nogil``), and so do Arrow's encoder and the
    file's writes, so the thread works on a second core beside the flight; it holds the GIL only
    to hand Arrow each row group's 65 buffers (a fraction of a millisecond, ~40 times in a
    600 s flight). The flight's loop calls :meth:`advance`, which costs an integer comparison
    until a row group is complete.

    Used by :func:`cadc.sim.simulator.simulate` (``log_stream=``): it calls :meth:`open` with
    the engine's arrays before the flight, :meth:`advance` after each re-plan's steps, and
    :meth:`end` with the result's length (or None when the flight raised). The owner then
    calls :meth:`close`, which waits for the thread and raises what it raised (an ``OSError``
    of a full disk, for instance; the partial file is removed); a flight that raised leaves no
    file. Only Parquet streams: a CSV line is formatted in Python, which would hold the GIL
    against the flight.
    """

    def __init__(self, path: str | os.PathLike[str], every: int = 1) -> None:
        self.path = Path(path)
        self.every = _check_every(every)
        self._cond = threading.Condition()
        self._steps = 0  # steps the engine has finished (rows 0 .. steps - 1 are final)
        self._wake_at = sys.maxsize  # the steps that complete the next row group
        self._final: int | None = None  # the result's rows, once the flight has ended
        self._failed = False  # the flight raised: write nothing more
        self._error: BaseException | None = None
        self._thread: threading.Thread | None = None

    def open(self, blocks: list[np.ndarray]) -> None:
        """Start the writer on the log's arrays (:meth:`cadc.sim.result.StepLog.blocks`:
        every step of the flight, in column order), which the engine is about to fill."""
        if self._thread is not None:
            raise RuntimeError(f"{self.path}: this log stream is open already")
        _fields(blocks, self.every)  # the count of columns, checked here
        self._wake_at = ROWS_PER_CHUNK * self.every
        self._thread = threading.Thread(
            target=self._run, args=(blocks,), name="cadc-log", daemon=True
        )
        self._thread.start()

    def advance(self, steps: int) -> None:
        """The engine has finished ``steps`` steps: their rows of the log are final."""
        self._steps = steps
        if steps >= self._wake_at:
            with self._cond:
                self._cond.notify()

    def end(self, rows: int | None) -> None:
        """The flight ended with ``rows`` rows in its result (None: it raised; write nothing)."""
        with self._cond:
            if rows is None:
                self._failed = True
            else:
                self._final = rows
            self._cond.notify()

    def close(self) -> Path:
        """Wait for the writer; raise what it raised (the partial file removed), or the path."""
        if self._thread is None:
            raise RuntimeError(f"{self.path}: this log stream was never opened")
        self._thread.join()
        if self._error is not None or self._failed:
            self.path.unlink(missing_ok=True)
            if self._error is not None:
                raise self._error
            raise RuntimeError(f"{self.path}: the flight raised, so no log was written")
        return self.path

    def discard(self) -> None:
        """Stop the writer (the flight did not end as a result), wait for it, remove its file."""
        if self._thread is None:
            return
        self.end(None)
        self._thread.join()
        with contextlib.suppress(OSError):  # what the caller is handling matters more
            self.path.unlink(missing_ok=True)

    def _ready(self, group: int) -> int:
        """Rows of the log that are final, waiting until row group ``group`` is complete or the
        flight has ended (-1: it raised)."""
        with self._cond:
            while True:
                if self._failed:
                    return -1
                if self._final is not None:
                    return -(-self._final // self.every)  # rows kept of the result's steps
                if self._steps >= (group + 1) * ROWS_PER_CHUNK * self.every:
                    return (group + 1) * ROWS_PER_CHUNK
                self._wake_at = (group + 1) * ROWS_PER_CHUNK * self.every
                self._cond.wait()

    def _run(self, blocks: list[np.ndarray]) -> None:
        try:
            groups = _RowGroups(self.path, blocks, self.every)
            try:
                group = 0
                while (rows := self._ready(group)) >= 0:
                    start = group * ROWS_PER_CHUNK
                    if start >= rows and (rows or group):  # all written (a log of 0 rows
                        break  # gets one empty row group, as write_parquet gives it)
                    groups.write(slice(start, min(start + ROWS_PER_CHUNK, rows)))
                    group += 1
            except BaseException:
                groups.abandon()
                raise
            groups.close()
        except BaseException as exc:  # handed to close(), in the owner's thread
            self._error = exc


def write_csv(result: LogSource, path: str | os.PathLike[str], every: int = 1) -> Path:
    """Write ``log.csv``: a header line, then one line per row, every value as ``%.9g``."""
    fields = log_fields(result, every)
    n = len(fields[0][1])
    row_format = ",".join(["%.9g"] * len(fields))
    block = np.empty((min(n, _CSV_ROWS_PER_BLOCK), len(fields)))
    path = Path(path)
    with path.open("w", encoding="utf-8", newline="\n") as f:
        f.write(",".join(name for name, _ in fields) + "\n")
        for rows in _chunks(n, _CSV_ROWS_PER_BLOCK):
            m = rows.stop - rows.start
            for j, (_, view) in enumerate(fields):
                block[:m, j] = view[rows]
            lines = [row_format % tuple(r) for r in block[:m].tolist()]
            f.write("\n".join(lines))
            f.write("\n")
    return path


def write_log(
    result: LogSource,
    path: str | os.PathLike[str],
    fmt: str | None = None,
    every: int = 1,
) -> Path:
    """Write the log as Parquet or CSV; ``fmt`` None takes it from the suffix of ``path``."""
    path = Path(path)
    if fmt is None:
        fmt = path.suffix.lstrip(".").lower()
    if fmt == "parquet":
        return write_parquet(result, path, every)
    if fmt == "csv":
        return write_csv(result, path, every)
    raise ConfigError(f"log format: expected one of {', '.join(LOG_FORMATS)}, got {fmt!r}")


def read_log(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """Read ``log.parquet`` or ``log.csv`` back: column name -> (k,) array (flags as int64)."""
    path = Path(path)
    if path.suffix.lower() == ".parquet":
        import pyarrow.parquet as pq

        table = pq.read_table(path)
        return {name: table.column(name).to_numpy() for name in table.column_names}
    if path.suffix.lower() == ".csv":
        with path.open(encoding="utf-8") as f:
            names = f.readline().strip().split(",")
            rows = bool(f.readline().strip())  # write_csv of no rows writes the header alone
        if rows:
            data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
        else:  # (np.loadtxt would warn, and return one column)
            data = np.empty((0, len(names)))
        out: dict[str, np.ndarray] = {name: data[:, j] for j, name in enumerate(names)}
        if "flags" in out:
            out["flags"] = out["flags"].astype(np.int64)
        return out
    raise ConfigError(f"{path}: expected a .parquet or .csv log")


def decimation(n: int, max_points: int) -> int:
    """The smallest step that keeps at most ``max_points`` of ``n`` samples (at least 1)."""
    return max(1, math.ceil(n / max(1, max_points)))
