"""The time series file, written in chunks: the same CSV and Parquet whatever the chunk size, and
the memory a write adds bounded by a chunk, not by the run's length (the series are kept whole,
1.25 kB per control step for Talos; the velocities, which no output uses, are not kept)."""

from __future__ import annotations

import tracemalloc
from types import SimpleNamespace

import numpy as np
import pyarrow.parquet as pq
import pytest

from hierbal_cli.io import timeseries


def _csv(path):
    lines = path.read_text().splitlines()
    return lines[0].split(","), np.loadtxt(lines[1:], delimiter=",", ndmin=2)


@pytest.mark.parametrize("rows", [1, 7, 10_000])
def test_chunked_writes_give_the_columns_of_the_run(robot, short_runs, tmp_path, monkeypatch, rows):
    run, st = short_runs[0], robot.structure
    cols = timeseries.timeseries_columns(run, st)
    monkeypatch.setattr(timeseries, "CHUNK_ROWS", rows)
    timeseries.write_timeseries(tmp_path / "a.csv", run, st)
    timeseries.write_timeseries(tmp_path / "a.parquet", run, st)
    names, data = _csv(tmp_path / "a.csv")
    assert names == list(cols)
    table = pq.read_table(tmp_path / "a.parquet")
    assert table.column_names == list(cols)
    n = len(cols["t"])
    assert data.shape == (n, len(cols)) and table.num_rows == n
    if rows < n:
        assert pq.ParquetFile(tmp_path / "a.parquet").metadata.num_row_groups == -(-n // rows)
    for j, name in enumerate(names):
        want = np.asarray(cols[name])
        np.testing.assert_array_equal(table.column(name).to_numpy(), want, err_msg=name)
        np.testing.assert_allclose(data[:, j], want.astype(float), rtol=1e-8, atol=0, err_msg=name)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no staged file left


@pytest.mark.slow  # tracemalloc traces every allocation of a 30 s series: about a minute
def test_a_write_adds_a_chunk_not_a_copy_of_the_series(robot, short_runs, tmp_path, monkeypatch):
    """The NumPy memory a CSV write allocates at its peak (traced) is a small part of the series'
    size when the chunk is a tenth of the run: here 30 s of series (the short run's rows
    repeated)."""
    run = short_runs[0]
    long = SimpleNamespace(
        series={k: np.repeat(v, 100, axis=0) for k, v in run.series.items()},
        joint_names=run.joint_names,
    )
    n = len(long.series["t"])
    st = robot.structure
    series_bytes = sum(a.nbytes for a in timeseries.timeseries_columns(long, st).values())
    monkeypatch.setattr(timeseries, "CHUNK_ROWS", n // 10)
    tracemalloc.start()
    try:
        timeseries.write_timeseries(tmp_path / "a.csv", long, st)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 0.25 * series_bytes, (peak, series_bytes)


def test_the_series_memory_per_step(robot, short_runs):
    from hierbal_cli.sim.closed_loop import _Recorder

    rec = _Recorder(robot, 10)
    assert rec.bytes_per_step() == 1250  # the README's 1.25 MB per simulated second
    assert "v" not in short_runs[0].series
    run = short_runs[0]
    assert sum(a.nbytes for a in run.series.values()) == 1250 * len(run.series["t"])
