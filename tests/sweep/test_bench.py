"""``hierbal bench --sweep``: the ways run the same runs and the figures are consistent (a smoke
test with 4 short runs, not a multiple of 3; the figures themselves are in the README)."""

from __future__ import annotations

import json

from click.testing import CliRunner


def test_bench_sweep_smoke(tmp_path):
    from hierbal_cli.cli.main import cli

    out = tmp_path / "bench.json"
    res = CliRunner().invoke(
        cli,
        [
            "-q",
            "bench",
            "--sweep",
            "4",
            "--sweep-duration",
            "0.2",
            "--repeats",
            "1",
            "--json",
            str(out),
        ],
    )
    assert res.exit_code == 0, res.output
    r = json.loads(out.read_text())
    ways = {"plain", "dask-1", "dask-1/run", "dask-2", "dask-2/run"}
    assert r["tasks"] == 4 and set(r["median_s"]) == ways  # --sweep 4 runs 4
    assert r["dask_tasks"]["dask-1/run"] == r["dask_tasks"]["dask-2/run"] == 4  # one per run
    assert 1 <= r["dask_tasks"]["dask-1"] <= 4
    assert r["speedup_1_to_2"] == r["median_s"]["dask-1"] / r["median_s"]["dask-2"]
    assert r["noop_tasks_per_s"] > 10 and "speed-up 1 -> 2 workers" in res.output
