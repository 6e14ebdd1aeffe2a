"""The log file's writers and readers on made-up logs, without flying: what each one does at its
edges (the default arguments, suffixes, failures while writing and removing, decimation)."""

from __future__ import annotations

import math
import pathlib

import numpy as np
import pyarrow.parquet as pq
import pytest

import cadc.sim.logfile as logfile
from cadc.errors import ConfigError
from cadc.sim.logfile import (
    ParquetStream,
    decimation,
    log_columns,
    read_log,
    write_csv,
    write_log,
    write_parquet,
)

#: the widths of the log's blocks, in column order (time, x, ref, cmd, applied, true, est, wind,
#: meas, rotor speeds, flags): 65 columns
WIDTHS = [1, 12, 12, 4, 4, 6, 6, 3, 12, 4, 1]


class FakeLog:
    """A log of ``n`` made-up rows: column j of row i is ``i + j / 100`` (flags: ``i % 7``)."""

    def __init__(self, n: int) -> None:
        self.n = n
        blocks: list[np.ndarray] = []
        j = 0
        for w in WIDTHS[:-1]:
            block = np.arange(n)[:, None] + (j + np.arange(w))[None, :] / 100.0
            blocks.append(block[:, 0].copy() if w == 1 else block)
            j += w
        blocks.append((np.arange(n) % 7).astype(np.int64))
        self.blocks = blocks

    def log_blocks(self) -> list[np.ndarray]:
        return self.blocks

    def array(self) -> np.ndarray:
        return np.column_stack([b.astype(float) for b in self.blocks])


def _table(path) -> np.ndarray:
    log = read_log(path)
    assert list(log) == log_columns()
    return np.column_stack([log[n] for n in log_columns()])


def test_the_defaults_keep_every_row():
    src = FakeLog(23)
    fields = logfile.log_fields(src)
    assert [name for name, _ in fields] == log_columns()
    assert all(len(view) == 23 for _, view in fields)
    assert np.array_equal(np.column_stack([v for _, v in fields]), src.array())


def test_write_log_passes_every_on_to_either_format(tmp_path):
    src = FakeLog(23)
    for suffix in ("parquet", "csv"):
        got = _table(write_log(src, tmp_path / f"log.{suffix}", every=3))
        assert got.shape == (8, 65) and np.allclose(got, src.array()[::3], rtol=1e-9, atol=0)


def test_write_log_without_every_writes_every_row_in_the_suffixs_format(tmp_path):
    src = FakeLog(23)
    for name in ("log.parquet", "log.csv", "LOG.CSV", "log.Parquet"):
        path = write_log(src, tmp_path / name)
        assert path == tmp_path / name
        got = _table(path)
        if path.suffix.lower() == ".parquet":
            assert pq.ParquetFile(path).metadata.num_rows == 23
            assert np.array_equal(got, src.array())
        else:
            assert path.read_text(encoding="ascii").startswith("time,x,y,z,")
            assert np.allclose(got, src.array(), rtol=1e-9, atol=0)


@pytest.mark.parametrize(
    ("name", "fmt", "got"),
    [("log.txt", None, "'txt'"), ("log.Xcsv", None, "'xcsv'"), ("log", None, "''"),
     ("log.csv", "CSV", "'CSV'"), ("log.csv", "xml", "'xml'")],
)  # fmt: skip
def test_an_unknown_log_format_is_named_and_nothing_is_written(tmp_path, name, fmt, got):
    with pytest.raises(ConfigError) as info:
        write_log(FakeLog(3), tmp_path / name, fmt)
    assert str(info.value) == f"log format: expected one of parquet, csv, got {got}"
    assert list(tmp_path.iterdir()) == []


def test_csv_in_several_blocks_is_what_savetxt_writes(tmp_path, monkeypatch):
    # blocks of 4 lines: a log of 10 rows ends with a block of 2
    monkeypatch.setattr(logfile, "_CSV_ROWS_PER_BLOCK", 4)
    src = FakeLog(10)
    src.blocks[7][:, 0] *= 1e-12  # wind: numbers that %.9g writes with an exponent
    src.blocks[7][:, 1] *= 1e30
    src.blocks[8][3:5] = np.nan  # a dropped measurement
    src.blocks[9][2, 1] = np.inf
    for every, rows in ((1, 10), (3, 4), (4, 3)):
        old = tmp_path / f"old{every}.csv"
        np.savetxt(old, src.array()[::every], delimiter=",", header=",".join(log_columns()),
                   comments="", fmt="%.9g")  # fmt: skip
        new = write_csv(src, tmp_path / f"new{every}.csv", every)
        assert new.read_bytes() == old.read_bytes()
        assert len(new.read_bytes().splitlines()) == rows + 1
    text = (tmp_path / "new1.csv").read_text(encoding="ascii")
    assert "e-12," in text and "e+30," in text and ",nan," in text and ",inf," in text
    assert (
        write_csv(src, tmp_path / "default.csv").read_bytes()
        == (tmp_path / "old1.csv").read_bytes()
    )


@pytest.mark.parametrize("n", [0, 1, 5, 9, 10, 11, 99, 100, 101, 12345])
@pytest.mark.parametrize("max_points", [-3, 0, 1, 2, 10, 100, 20000])
def test_decimation_is_the_least_stride_that_keeps_at_most_max_points(n, max_points):
    # by search: the first stride s >= 1 whose kept samples ceil(n / s) are at most
    # max(1, max_points) (a wish of fewer than one point keeps one)
    want = next(s for s in range(1, n + 2) if math.ceil(n / s) <= max(1, max_points))
    assert decimation(n, max_points) == want


def _failing_write(monkeypatch, after: int = 1):
    """Row groups whose ``after``-th write raises a full disk's OSError."""
    calls: list[slice] = []
    original = logfile._RowGroups.write

    def write(self, rows):
        calls.append(rows)
        if len(calls) == after:
            raise OSError(28, "No space left on device", "log.parquet")
        return original(self, rows)

    monkeypatch.setattr(logfile._RowGroups, "write", write)
    return calls


def test_a_failed_write_keeps_its_error_when_closing_fails_too(tmp_path, monkeypatch):
    # the writer's close raises as well (a second full-disk error, say): the write's error is
    # what the caller sees, and the partial file is gone
    real_close = pq.ParquetWriter.close

    def close(self):
        real_close(self)
        raise ValueError("closing failed as well")

    monkeypatch.setattr(pq.ParquetWriter, "close", close)
    monkeypatch.setattr(logfile, "ROWS_PER_CHUNK", 4)
    _failing_write(monkeypatch, after=2)
    with pytest.raises(OSError, match="No space left") as info:
        write_parquet(FakeLog(10), tmp_path / "log.parquet")
    assert info.value.errno == 28
    assert list(tmp_path.iterdir()) == []


def test_a_failed_write_keeps_its_error_when_the_file_cannot_be_removed(tmp_path, monkeypatch):
    real_unlink = pathlib.Path.unlink
    tried: list[pathlib.Path] = []

    def unlink(self, missing_ok=False):
        if self.name == "log.parquet":
            tried.append(self)
            raise PermissionError(13, "Permission denied", str(self))
        return real_unlink(self, missing_ok=missing_ok)

    monkeypatch.setattr(pathlib.Path, "unlink", unlink)
    _failing_write(monkeypatch)
    with pytest.raises(OSError, match="No space left") as info:
        write_parquet(FakeLog(10), tmp_path / "log.parquet")
    assert info.value.errno == 28 and tried == [tmp_path / "log.parquet"]
    # discard() of a stream (the flight did not end as a result) says nothing either
    stream = ParquetStream(tmp_path / "log.parquet")
    stream.open(FakeLog(10).log_blocks())
    stream.discard()
    assert len(tried) >= 2  # (the writer, if it started a row group, tried first)


def test_discarding_a_stream_that_wrote_nothing_leaves_no_file(tmp_path):
    stream = ParquetStream(tmp_path / "log.parquet")
    stream.open(FakeLog(10).log_blocks())
    stream.discard()
    assert list(tmp_path.iterdir()) == []
    stream.discard()  # twice: nothing to remove, nothing said


@pytest.mark.parametrize("n", [0, 1, 2])
@pytest.mark.parametrize("suffix", ["csv", "parquet", "CSV", "Parquet"])
def test_a_log_of_no_one_or_two_rows_reads_back_with_int64_flags(tmp_path, n, suffix):
    # a flight that ended at its first step writes a log of no rows: CSV has its header alone
    src = FakeLog(n)
    path = write_log(src, tmp_path / f"log.{suffix}")
    log = read_log(path)
    assert list(log) == log_columns()
    assert all(v.shape == (n,) for v in log.values())
    assert log["flags"].dtype == np.int64 and np.array_equal(log["flags"], src.blocks[-1])
    assert all(log[name].dtype == np.float64 for name in log_columns()[:-1])
    assert np.allclose(_table(path), src.array(), rtol=1e-9, atol=0)


def test_a_csv_without_flags_reads_as_floats_and_its_header_as_utf8(tmp_path, monkeypatch):
    # a CSV cut down by hand: no flags column, a column name beyond ASCII; read under a
    # simulated Latin-1 locale (the codec Python would use for a file opened without one)
    real_open = pathlib.Path.open

    def locale_open(self, mode="r", buffering=-1, encoding=None, *args, **kw):
        if "b" not in mode and encoding is None:
            encoding = "latin-1"
        return real_open(self, mode, buffering, encoding, *args, **kw)

    path = tmp_path / "cut.csv"
    path.write_bytes("time,x,wind_°\n0,1.5,2\n0.001,1.25,3\n".encode())
    monkeypatch.setattr(pathlib.Path, "open", locale_open)
    log = read_log(path)
    assert list(log) == ["time", "x", "wind_°"]
    assert log["wind_°"].tolist() == [2.0, 3.0] and log["x"].dtype == np.float64
    # its header alone, with an empty line after it: no rows
    for tail in ("", "\n"):
        path.write_bytes(f"time,x,wind_°\n{tail}".encode())
        log = read_log(path)
        assert list(log) == ["time", "x", "wind_°"] and all(v.shape == (0,) for v in log.values())


def test_a_log_that_is_neither_parquet_nor_csv_is_named(tmp_path):
    for name in ("log.txt", "log"):
        with pytest.raises(ConfigError) as info:
            read_log(tmp_path / name)
        assert str(info.value) == f"{tmp_path / name}: expected a .parquet or .csv log"


def _settled(stream: ParquetStream) -> None:
    """The writer has ended (within 10 s: a writer left waiting fails the test, not hangs it)."""
    assert stream._thread is not None
    stream._thread.join(10.0)
    assert not stream._thread.is_alive(), "the log's writer is still waiting"


class _Writes:
    """A spy on the row groups' writes: each one's rows, with the steps the engine had finished
    when it began (``done``, set by the test before each ``advance``)."""

    def __init__(self, monkeypatch) -> None:
        import threading

        self.done = 0
        self.made: list[tuple[slice, int]] = []
        self.changed = threading.Condition()
        original = logfile._RowGroups.write

        def write(groups, rows):
            done = self.done  # as the rows are copied
            original(groups, rows)
            with self.changed:
                self.made.append((rows, done))
                self.changed.notify_all()

        monkeypatch.setattr(logfile._RowGroups, "write", write)

    def wait_for(self, count: int, timeout: float = 5.0) -> bool:
        with self.changed:
            return self.changed.wait_for(lambda: len(self.made) >= count, timeout)


@pytest.mark.parametrize(("chunk", "every"), [(4, 1), (4, 3), (1, 1)])
def test_a_row_group_is_written_as_soon_as_its_rows_are_final_and_not_before(
    tmp_path, monkeypatch, chunk, every
):
    # a flight by hand: 30 steps, row groups of `chunk` rows; row i is filled (from NaN) before
    # the engine reports step i + 1 finished. Group g is complete at (g + 1) * chunk * every
    # steps: it must be written then (before the next step), and not earlier
    monkeypatch.setattr(logfile, "ROWS_PER_CHUNK", chunk)
    n, final = 30, FakeLog(30)
    blocks = [np.full_like(b, -1) if b.dtype == np.int64 else np.full_like(b, np.nan)
              for b in final.blocks]  # fmt: skip
    writes = _Writes(monkeypatch)
    stream = ParquetStream(tmp_path / "log.parquet", every)
    stream.open(blocks)
    assert not writes.wait_for(1, timeout=0.2)  # no step finished: nothing to write
    for step in range(1, n + 1):
        for live, done in zip(blocks, final.blocks, strict=True):
            live[step - 1] = done[step - 1]
        writes.done = step
        stream.advance(step)
        complete = step // (chunk * every)
        assert writes.wait_for(complete), (step, writes.made)
        assert len(writes.made) == complete, (step, writes.made)
    stream.end(n)
    _settled(stream)
    assert stream.close() == tmp_path / "log.parquet"
    rows = -(-n // every)
    groups = [slice(s, min(s + chunk, rows)) for s in range(0, rows, chunk)]
    assert [r for r, _ in writes.made] == groups
    for g, (r, done) in enumerate(writes.made):
        assert done >= min(n, r.stop * every), (g, r, done)  # its rows were final
    batch = write_parquet(final, tmp_path / "batch.parquet", every)
    assert (tmp_path / "log.parquet").read_bytes() == batch.read_bytes()


def test_a_flight_that_raised_before_its_first_row_group_writes_none(tmp_path, monkeypatch):
    writes = _Writes(monkeypatch)
    stream = ParquetStream(tmp_path / "log.parquet")
    stream.open(FakeLog(10).log_blocks())
    stream.advance(3)
    stream.end(None)
    _settled(stream)
    with pytest.raises(RuntimeError, match="the flight raised, so no log was written"):
        stream.close()
    assert writes.made == [] and list(tmp_path.iterdir()) == []


def test_a_stream_whose_write_fails_raises_that_error_at_close(tmp_path, monkeypatch):
    # the writer removed its partial file already: close() raises the write's error
    monkeypatch.setattr(logfile, "ROWS_PER_CHUNK", 4)
    _failing_write(monkeypatch, after=2)
    stream = ParquetStream(tmp_path / "log.parquet")
    stream.open(FakeLog(10).log_blocks())
    stream.advance(10)
    stream.end(10)
    _settled(stream)
    with pytest.raises(OSError, match="No space left") as info:
        stream.close()
    assert info.value.errno == 28 and list(tmp_path.iterdir()) == []


def test_a_stream_opens_once_in_a_thread_named_cadc_log(tmp_path):
    path = tmp_path / "log.parquet"
    stream = ParquetStream(path)
    assert stream.every == 1
    with pytest.raises(RuntimeError) as info:
        stream.close()
    assert str(info.value) == f"{path}: this log stream was never opened"
    stream.advance(5)  # before open: nothing to wake
    stream.open(FakeLog(10).log_blocks())
    assert stream._thread is not None and stream._thread.name == "cadc-log"
    assert stream._thread.daemon
    with pytest.raises(RuntimeError) as info:
        stream.open(FakeLog(10).log_blocks())
    assert str(info.value) == f"{path}: this log stream is open already"
    stream.advance(10)
    stream.end(10)
    assert stream.close() == path
    assert np.array_equal(_table(path), FakeLog(10).array())


@pytest.mark.parametrize("n", [0, 1, 4, 5])
def test_a_streamed_log_of_few_rows_is_the_file_write_parquet_writes(tmp_path, monkeypatch, n):
    # no rows: one empty row group, as write_parquet writes; 4 rows: one full group, no other
    monkeypatch.setattr(logfile, "ROWS_PER_CHUNK", 4)
    src = FakeLog(n)
    stream = ParquetStream(tmp_path / "streamed.parquet")
    stream.open(src.log_blocks())
    stream.advance(n)
    stream.end(n)
    _settled(stream)
    streamed = stream.close().read_bytes()
    assert streamed == write_parquet(src, tmp_path / "batch.parquet").read_bytes()
    assert pq.ParquetFile(tmp_path / "streamed.parquet").metadata.num_row_groups == max(
        1, -(-n // 4)
    )


def test_the_log_columns_spelled_out():
    states = ["x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "dphi", "dtheta", "dpsi"]
    inputs = ["thrust", "u_phi", "u_theta", "u_psi"]
    dist = ["d_x", "d_y", "d_z", "d_phi", "d_theta", "d_psi"]
    want = ["time", *states, *(f"ref_{s}" for s in states), *(f"cmd_{u}" for u in inputs),
            *(f"applied_{u}" for u in inputs), *(f"true_{d}" for d in dist),
            *(f"est_{d}" for d in dist), "wind_n", "wind_e", "wind_d",
            *(f"meas_{s}" for s in states),
            *(f"rotor_speed_{i}" for i in (1, 2, 3, 4)), "flags"]  # fmt: skip
    assert log_columns() == want and len(want) == 65 == sum(WIDTHS)


@pytest.mark.parametrize("every", [0, -1, True, False, 2.0, "2", None])
def test_a_bad_every_is_named(tmp_path, every):
    with pytest.raises(ConfigError) as info:
        logfile.log_fields(FakeLog(3), every)
    assert str(info.value) == (
        f"log every: expected a whole number >= 1 (1 keeps every step), got {every!r}"
    )
    assert len(logfile.log_fields(FakeLog(3), np.int64(2))[0][1]) == 2


def test_blocks_and_names_of_different_counts_are_an_error():
    blocks = FakeLog(3).log_blocks()
    for wrong, count in ((blocks[:-1], 64), ([*blocks, blocks[-1]], 66)):
        with pytest.raises(RuntimeError) as info:
            logfile.log_fields(type("Src", (), {"log_blocks": lambda self, b=wrong: b})())
        assert str(info.value) == f"log has {count} columns but 65 names"


def test_parquet_columns_are_uncompressed_without_statistics_and_constants_use_a_dictionary(
    tmp_path,
):
    src = FakeLog(50)
    src.blocks[7][:] = 0.0  # no wind: constant columns
    meta = pq.ParquetFile(write_parquet(src, tmp_path / "log.parquet")).metadata
    group = meta.row_group(0)
    names = log_columns()
    for j in range(group.num_columns):
        column = group.column(j)
        assert column.compression == "UNCOMPRESSED" and not column.is_stats_set, names[j]
    wind = group.column(names.index("wind_n"))
    assert "RLE_DICTIONARY" in wind.encodings and wind.total_uncompressed_size < 200
    assert meta.schema.to_arrow_schema().field("flags").type == "int64"


def test_a_column_whose_values_do_not_repeat_falls_back_to_plain_after_its_first_batch(tmp_path):
    # 5000 distinct floats: plain, 8 bytes each, and the first batch's small dictionary; kept in
    # a dictionary (Parquet's default limit, 1 MB) they would cost a sixth more
    assert logfile.DICTIONARY_PAGE_LIMIT == 256
    meta = pq.ParquetFile(write_parquet(FakeLog(5000), tmp_path / "log.parquet")).metadata
    x = meta.row_group(0).column(log_columns().index("x"))
    assert 8 * 5000 < x.total_uncompressed_size < 8 * 5000 * 1.05
