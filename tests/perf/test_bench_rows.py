"""``hierbal bench``: the rows of the embedded step's stages (its own clock, ``t_us``), and the
controller rows over the model's structure."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest
from click.testing import CliRunner

from hierbal_cli.base.contract import TIMING_STAGES
from hierbal_cli.perf import bench

STAGE_ROWS = [
    f"embedded_stage_{s}" for s in ("terms", "tasks", "hierarchy", "qp", "ladder", "total")
]


class _Stepper:
    """A controller double whose step reports the stages of a known sequence (µs)."""

    def __init__(self, n: int):
        rng = np.random.default_rng(4)
        self.stages = [
            {"terms": 5 + x[0], "tasks": 2 + x[1], "hierarchy": 8 + x[2], "qp": 10 + x[3]}
            for x in rng.uniform(0, 3, size=(n, 4))
        ]
        for k, s in enumerate(self.stages):
            s["total"] = sum(s.values()) + 1.0 + 0.01 * k  # the ladder: 1 µs and a trend
        self.k = 0
        self.hierarchy = SimpleNamespace(name="int-over-com")

    def step(self, q, v, refs):
        out = SimpleNamespace(stage_us=dict(self.stages[self.k % len(self.stages)]))
        self.k += 1
        return out


def test_stage_rows_are_the_steps_own_stages_and_the_ladder():
    n, warmup = 400, 50
    ctrl = _Stepper(n + warmup)
    rows = bench.bench_stages(ctrl, [(None, None, None)], n_calls=n, warmup=warmup)
    assert [r.name for r in rows] == STAGE_ROWS
    by = {r.name: r for r in rows}
    timed = ctrl.stages[warmup : warmup + n]
    for stage in TIMING_STAGES:
        ts = np.array([s[stage] for s in timed])
        r = by[f"embedded_stage_{stage}"]
        assert r.median_us == pytest.approx(np.median(ts), rel=1e-12), stage
        assert r.p95_us == pytest.approx(np.percentile(ts, 95), rel=1e-12), stage
        assert r.p99_us == pytest.approx(np.percentile(ts, 99), rel=1e-12), stage
        assert r.max_us == pytest.approx(ts.max(), rel=1e-12), stage
    ladder = np.array([1.0 + 0.01 * k for k in range(warmup, warmup + n)])
    r = by["embedded_stage_ladder"]
    assert r.median_us == pytest.approx(np.median(ladder), rel=1e-9)
    assert r.max_us == pytest.approx(ladder.max(), rel=1e-9)
    assert all(set(r.as_dict()) >= {"median_us", "p95_us", "p99_us", "max_us"} for r in rows)


def test_no_stage_rows_without_the_steps_clock():
    """A Python backend's step has no ``stage_us``: no stage rows."""

    class _Python(_Stepper):
        def step(self, q, v, refs):
            return SimpleNamespace(stage_us=None)

    assert bench.bench_stages(_Python(10), [(None, None, None)], n_calls=10, warmup=1) == []


@pytest.mark.slow
def test_bench_controller_rows_over_the_structure(lib, tmp_path):
    """``hierbal bench --no-build --no-sim``: the model rows of every projected hierarchy, the
    controller rows, the stage rows, the C loop of every hierarchy; ``-H`` chooses the
    controller rows' hierarchy."""
    from hierbal_cli.cli.main import cli

    out = tmp_path / "b.json"
    r = CliRunner().invoke(
        cli,
        ["-q", "bench", "--calls", "100", "--no-build", "--no-sim", "-H", "com-over-int"]
        + ["--json", str(out)],
        catch_exceptions=False,
    )
    assert r.exit_code == 0, r.output
    rows = {row["name"]: row for row in json.loads(out.read_text())["rows"]}
    for name in (
        "model_and_projectors_int_over_com",
        "model_and_projectors_com_over_int",
        "hierarchy_int_over_com",
        "controller_step_embedded",
        *STAGE_ROWS,
    ):
        assert name in rows, (name, sorted(rows))
    for name in STAGE_ROWS:
        row = rows[name]
        assert all(np.isfinite(row[k]) for k in ("median_us", "p95_us", "p99_us", "max_us")), name
        assert "com-over-int" in row["note"]
    assert "model_and_projectors_hro" not in rows  # HRO has no projectors
