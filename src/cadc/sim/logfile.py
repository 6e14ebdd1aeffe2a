"""The flight log on disk: ``log.parquet`` (default) or ``log.csv`` (SPEC §7).

Both files hold the same named columns (:func:`cadc.sim.result.log_columns`), one row per inner
step, or per ``every``-th step when decimated. They are written from the arrays the engine filled:
each column is a strided view into them, and only one slice of rows at a time is copied (a Parquet
row group, or a block of CSV lines), so writing a log needs a few megabytes on top of the flight,
whatever its length.

The CSV file is byte for byte what ``numpy.savetxt(..., fmt="%.9g")`` of the whole log wrote
before (9 significant digits); the Parquet file keeps every float64 exactly and ``flags`` as int64.
"""

from __future__ import annotations

import math
import os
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
    """Column names of ``log.csv`` / ``log.parquet`` (SPEC §7), plus the ``flags`` bitmask."""
    cols = ["time"]
    cols += list(STATE_NAMES)
    cols += [f"ref_{n}" for n in STATE_NAMES]
    cols += [f"cmd_{n}" for n in INPUT_NAMES]
    cols += [f"applied_{n}" for n in INPUT_NAMES]
    cols += [f"true_{n}" for n in DIST_NAMES]
    cols += [f"est_{n}" for n in DIST_NAMES]
    cols += ["wind_n", "wind_e", "wind_d"]  # SPEC §9: the wind at the vehicle [m/s]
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
    every = _check_every(every)
    names = log_columns()
    views: list[np.ndarray] = []
    for block in result.log_blocks():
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


def _looks_constant(view: np.ndarray) -> bool:
    """Whether 4096 rows spread over the column hold one value (a hint: a dictionary of a
    column that then changes is still right, only less small)."""
    sample = view[:: max(1, len(view) // 4096)]
    return bool(len(sample) == 0 or np.all(sample == sample[0]))


def write_parquet(result: LogSource, path: str | os.PathLike[str], every: int = 1) -> Path:
    """Write ``log.parquet``: the log columns, one row group per :data:`ROWS_PER_CHUNK` rows.

    Float columns are written plain, without compression: a flight's floats do not repeat, so
    a dictionary costs more than the whole rest of the write, and Snappy saves a sixth of the
    file for two fifths more time (``benchmarks/outputs.py``'s 600 s circle, medians of three
    on one machine: 255 MB in 0.94 s with Snappy, 307 MB in 0.65 s without). The columns that
    hold one value all along (a sample of 4096 rows says so: no wind, a fixed yaw) and
    ``flags`` (int64) are written with a dictionary, which leaves them a few bytes a row group
    (the circle: 283 MB).

    Each row group's columns are copied into one contiguous buffer per column, allocated once
    and reused (Arrow reads them in place), so the write allocates ``ROWS_PER_CHUNK`` rows of
    the log, not a row group's worth of Arrow arrays each time (nor pandas, which ``pa.array``
    imports).
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    fields = log_fields(result, every)
    types = [pa.int64() if view.dtype.kind in "iu" else pa.float64() for _, view in fields]
    schema = pa.schema(list(zip((name for name, _ in fields), types, strict=True)))
    n = len(fields[0][1])
    size = max(1, min(n, ROWS_PER_CHUNK))
    buffers = [np.empty(size, np.int64 if t == pa.int64() else np.float64) for t in types]
    path = Path(path)
    dictionary = [name for name, view in fields if name == "flags" or _looks_constant(view)]
    with pq.ParquetWriter(
        path, schema, compression="none", use_dictionary=dictionary, write_statistics=False
    ) as writer:
        for rows in _chunks(n, ROWS_PER_CHUNK) if n else [slice(0, 0)]:
            m = rows.stop - rows.start
            arrays = []
            for buf, (_, view), typ in zip(buffers, fields, types, strict=True):
                np.copyto(buf[:m], view[rows], casting="same_kind")
                arrays.append(pa.Array.from_buffers(typ, m, [None, pa.py_buffer(buf[:m])]))
            # written (encoded and copied into the file's pages) before the buffers are reused
            writer.write_table(pa.Table.from_arrays(arrays, schema=schema))
    return path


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
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
        out: dict[str, np.ndarray] = {name: data[:, j] for j, name in enumerate(names)}
        if "flags" in out:
            out["flags"] = out["flags"].astype(np.int64)
        return out
    raise ConfigError(f"{path}: expected a .parquet or .csv log")


def decimation(n: int, max_points: int) -> int:
    """The smallest step that keeps at most ``max_points`` of ``n`` samples (at least 1)."""
    return max(1, math.ceil(n / max(1, max_points)))
