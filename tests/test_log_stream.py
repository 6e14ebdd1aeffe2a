"""log.parquet written while the flight runs (issue 16): the same file, whatever happens.

:class:`cadc.sim.logfile.ParquetStream` is held to :func:`~cadc.sim.logfile.write_parquet` of the
flight's result, byte for byte, with row groups small enough that most of them are written
while the flight runs; and to what it must leave behind when the flight or its writer fails.
"""

import tomllib

import numpy as np
import pyarrow.parquet as pq
import pytest

import cadc
import cadc.sim.logfile as logfile
from cadc.scenario import Scenario, load_scenario
from cadc.sim.logfile import ParquetStream, read_log, write_parquet
from cadc.sim.result import SimStatus, log_columns

SHORT = """
name = "short-hop"
duration = 3.0
[reference]
kind = "waypoints"
times = [0.0, 1.0, 3.0]
points = [[0.0, 0.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.5, -1.0]]
[[disturbances]]
kind = "step"
start = 0.5
force = [0.4, -0.2, 0.0]
"""


@pytest.fixture
def small_groups(monkeypatch):
    """Row groups of 250 rows: a 3 s flight's log is 12 of them, most written in flight."""
    monkeypatch.setattr(logfile, "ROWS_PER_CHUNK", 250)
    return 250


def _short(duration: float = 3.0) -> Scenario:
    return Scenario.validate_raw(tomllib.loads(SHORT.replace("3.0\n", f"{duration}\n", 1)))


@pytest.mark.parametrize("engine", ["compiled", "numpy"])
@pytest.mark.parametrize("every", [1, 3])
def test_the_streamed_log_is_the_file_write_parquet_writes(tmp_path, small_groups, engine, every):
    sc = _short(3.0 if engine == "compiled" else 1.0)
    stream = ParquetStream(tmp_path / "streamed.parquet", every)
    r = cadc.simulate(sc, engine=engine, log_stream=stream)
    assert r.ok and stream.close() == tmp_path / "streamed.parquet"
    batch = write_parquet(r, tmp_path / "batch.parquet", every)
    assert (tmp_path / "streamed.parquet").read_bytes() == batch.read_bytes()
    rows = -(-len(r.t) // every)
    assert pq.ParquetFile(batch).metadata.num_row_groups == -(-rows // small_groups) > 1
    log = read_log(batch)
    assert np.array_equal(
        np.column_stack([log[n] for n in log_columns()]), r.log_array()[::every], equal_nan=True
    )


def test_the_rows_are_written_while_the_flight_runs(tmp_path, small_groups):
    # at nine tenths of the flight, most of the log is on disk already
    import time

    sc = _short()
    path = tmp_path / "log.parquet"
    stream = ParquetStream(path)
    sizes: list[int] = []

    def progress(fraction: float) -> None:
        if fraction >= 0.9 and not sizes:
            deadline = time.monotonic() + 30.0  # the writer is a thread: give it its time
            while (size := path.stat().st_size if path.exists() else 0) < 0.5 * final:
                if time.monotonic() > deadline:
                    break
                time.sleep(0.01)
            sizes.append(size)

    final = sc.n_steps * 50 * 8  # a little less than the file: 65 columns, most of them plain
    cadc.simulate(sc, log_stream=stream, progress=progress)
    assert path.stat().st_size > 0 and sizes, "the flight reported no progress past 90 %"
    assert sizes[0] >= 0.5 * final, (sizes, path.stat().st_size)
    stream.close()


def test_a_flight_that_ends_early_streams_the_rows_of_its_result(tmp_path, small_groups):
    sc = load_scenario("paper-step20")
    raw = sc.model_dump()
    raw["plant"]["max_rotor_speed"] = 300.0  # cannot hover: ends early, beyond authority
    sc = Scenario.model_validate(raw)
    stream = ParquetStream(tmp_path / "log.parquet")
    r = cadc.simulate(sc, log_stream=stream)
    assert r.status is SimStatus.BEYOND_AUTHORITY and r.t.size < sc.n_steps
    streamed = stream.close().read_bytes()
    assert streamed == write_parquet(r, tmp_path / "batch.parquet").read_bytes()


def test_a_writer_that_fails_leaves_the_flight_whole_and_raises_at_close(tmp_path):
    stream = ParquetStream(tmp_path / "no-such-folder" / "log.parquet")
    r = cadc.simulate(_short(0.5), log_stream=stream)
    assert r.ok and r.t.size == 500
    with pytest.raises(FileNotFoundError):
        stream.close()


def test_a_flight_that_raises_leaves_no_log(tmp_path, small_groups):
    path = tmp_path / "log.parquet"
    stream = ParquetStream(path)

    def progress(fraction: float) -> None:
        if fraction > 0.5:
            raise KeyboardInterrupt  # the user's ^C, half way

    with pytest.raises(KeyboardInterrupt):
        cadc.simulate(_short(), log_stream=stream, progress=progress)
    with pytest.raises(RuntimeError, match="the flight raised"):
        stream.close()
    assert not path.exists()
    # discard(), as the command line calls it, says nothing and leaves nothing
    other = ParquetStream(tmp_path / "other.parquet")
    with pytest.raises(KeyboardInterrupt):
        cadc.simulate(_short(), log_stream=other, progress=progress)
    other.discard()
    assert list(tmp_path.iterdir()) == []
    ParquetStream(tmp_path / "never-opened.parquet").discard()  # a stream never opened


def test_a_stream_opens_once_and_closes_only_once_opened(tmp_path):
    stream = ParquetStream(tmp_path / "log.parquet")
    with pytest.raises(RuntimeError, match="never opened"):
        stream.close()
    with pytest.raises(cadc.ConfigError, match="log every"):
        ParquetStream(tmp_path / "log.parquet", every=0)
    r = cadc.simulate(_short(0.2), log_stream=stream)
    with pytest.raises(RuntimeError, match="open already"):
        stream.open(r.log_blocks())
    assert stream.close().exists()


def test_constant_columns_keep_a_dictionary_and_varying_ones_fall_back_to_plain(tmp_path):
    # no wind: wind_n holds 0.0 all along, a few bytes a row group; x does not repeat
    r = cadc.simulate(_short())
    meta = pq.ParquetFile(write_parquet(r, tmp_path / "log.parquet")).metadata
    names = log_columns()
    group = meta.row_group(0)
    wind, x = group.column(names.index("wind_n")), group.column(names.index("x"))
    assert wind.total_uncompressed_size < 200 < 8 * group.num_rows <= x.total_uncompressed_size
    assert "PLAIN" in x.encodings


# --- cadc run streams its log -------------------------------------------------------------------


def _toml(tmp_path, duration: float = 2.0):
    path = tmp_path / "short.toml"
    path.write_text(SHORT.replace("3.0\n", f"{duration}\n", 1))
    return path


def test_cadc_run_streams_the_log_that_write_parquet_writes(tmp_path, small_groups):
    from typer.testing import CliRunner

    from cadc.cli import app

    toml = _toml(tmp_path)
    res = CliRunner().invoke(app, ["run", str(toml), "--out", str(tmp_path / "o")])
    assert res.exit_code == 0, res.output
    names = {p.name for p in (tmp_path / "o").iterdir()}
    assert {"metrics.json", "log.parquet", "pitch.png", "disturbance.png"} <= names
    r = cadc.simulate(_short(2.0))  # the same flight: deterministic
    batch = write_parquet(r, tmp_path / "batch.parquet")
    assert (tmp_path / "o" / "log.parquet").read_bytes() == batch.read_bytes()


def test_cadc_run_whose_log_cannot_be_written_exits_2_and_leaves_nothing(
    tmp_path, small_groups, monkeypatch
):
    from typer.testing import CliRunner

    from cadc.cli import app

    def full(self, rows):
        raise OSError(28, "No space left on device", "log.parquet")

    monkeypatch.setattr(logfile._RowGroups, "write", full)
    res = CliRunner().invoke(app, ["run", str(_toml(tmp_path)), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "No space left on device" in res.output, res.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["short.toml"]  # no folder, no stage


def test_cadc_run_interrupted_in_flight_leaves_nothing(tmp_path, small_groups, monkeypatch):
    from typer.testing import CliRunner

    from cadc import cli, cli_support

    def interrupt(self, key, fraction):
        if fraction > 0.5:
            raise KeyboardInterrupt

    monkeypatch.setattr(cli_support.LazyProgress, "update", interrupt)
    res = CliRunner().invoke(cli.app, ["run", str(_toml(tmp_path)), "--out", str(tmp_path / "o")])
    assert res.exit_code == 130, res.output  # as a ^C ends cadc
    assert sorted(p.name for p in tmp_path.iterdir()) == ["short.toml"]


def test_a_write_that_fails_keeps_its_error_and_leaves_no_file(tmp_path, small_groups, monkeypatch):
    # write_parquet (the library's own call, without cadc run's staging folder) and the stream
    r = cadc.simulate(_short(1.0))
    calls = []

    def full(self, rows):
        calls.append(rows)
        if len(calls) == 2:
            raise OSError(28, "No space left on device", "log.parquet")
        return original(self, rows)

    original = logfile._RowGroups.write
    monkeypatch.setattr(logfile._RowGroups, "write", full)
    with pytest.raises(OSError, match="No space left"):
        write_parquet(r, tmp_path / "log.parquet")
    calls.clear()
    stream = ParquetStream(tmp_path / "streamed.parquet")
    cadc.simulate(_short(1.0), log_stream=stream)
    with pytest.raises(OSError, match="No space left"):
        stream.close()
    assert list(tmp_path.iterdir()) == []
