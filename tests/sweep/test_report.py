"""The report from stored rows (runs made in this process, no Dask): the limits of bisection
chains with their censoring, the tables, the heat map over a random axis, the worst case, and a
row mapped back to its task."""

from __future__ import annotations

import json

import pytest

from hierbal_cli.sweep import (
    ResultsWriter,
    TaskRunner,
    build_plan,
    chain_limits,
    parse_study,
    read_results,
    standing_bound,
    write_report,
)
from hierbal_cli.sweep.report import task_of_row, worst_row
from hierbal_cli.sweep.results import as_columns


@pytest.fixture(scope="module")
def runner():
    return TaskRunner("talos")


def _store(tmp_path, rows):
    w = ResultsWriter(tmp_path)
    for r in rows:
        w.add(r)
    w.flush()
    return read_results(tmp_path)


def _info(runner):
    return {"model_hash": runner.model_hash, "hierbal_version": "0.2.0"}


def test_chain_limits_and_censoring(tmp_path, runner):
    plan = build_plan(
        parse_study(
            {
                "study": {"duration": 0.4},
                "axes": {
                    "push": {
                        "onset": 0.1,
                        "azimuth": [0, 90],
                        "magnitude": {"bisect": [0, 80], "steps": 2},
                    }
                },
            }
        ),
        runner.robot,
    )
    rows = []
    for chain in plan.chains:
        state = chain.start()
        while state.step < chain.steps:
            row, state = runner.bisect_step(chain, state)
            rows.append(row)
    cols = as_columns(_store(tmp_path, rows))
    limits = chain_limits(plan, cols)
    assert [lim["limit"] for lim in limits] == [
        60.0,
        60.0,
    ]  # 40 and 60 N survived: the limit is >= 60
    assert all(lim["censored"] == "≥" and lim["complete"] and lim["runs"] == 2 for lim in limits)
    partial = chain_limits(plan, {k: v[:1] for k, v in cols.items()})
    assert partial[0]["runs"] == 1 and not partial[0]["complete"] and partial[1]["runs"] == 0
    i = worst_row(plan, cols)
    assert task_of_row(cols, i).key == cols["key"][i]
    write_report(
        tmp_path, plan, read_results(tmp_path), _info(runner), standing_bound(runner.robot)
    )
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["limits"][0]["bound"] > 200 and rep["limits"][0]["ratio"] == pytest.approx(
        60.0 / rep["limits"][0]["bound"]
    )
    assert (tmp_path / "polar.png").is_file()
    assert "≥60" in (tmp_path / "report.md").read_text()


@pytest.mark.slow
def test_report_of_random_axes(tmp_path, runner):
    study = parse_study(
        {
            "study": {"duration": 0.3, "samples": 6, "seed": 1},
            "axes": {
                "hierarchy": ["int-over-com", "hro"],
                "push": {"magnitude": 200, "onset": 0.05},
                "com_offset": {"x": {"uniform": [-0.03, 0.03]}},
                "mass_scale": [0.9, 1.1],
            },
            "report": {"heatmap": ["com_offset.x", "mass_scale"]},
        }
    )
    plan = build_plan(study, runner.robot)
    table = _store(tmp_path, [runner.run(t) for t in plan.tasks])
    assert table.num_rows == 24
    write_report(tmp_path, plan, table, _info(runner), standing_bound(runner.robot), runner)
    text = (tmp_path / "report.md").read_text()
    assert "Survival against each random axis" in text and "| com_offset.x |" in text
    assert text.count("| 0.9 | 6 |") == 2 and "Worst case (`worst.rrd`)" in text
    assert (tmp_path / "heatmap.png").is_file() and (tmp_path / "worst.rrd").is_file()
    assert not (tmp_path / "polar.png").exists()


def test_both_bounds_and_the_controllers_side_by_side(runner):
    """The finite-duration bound against the instantaneous m ω d (computed here from the LIP's
    parameters), and the comparison table's resolution rule."""
    import math

    from hierbal_cli.sweep.report import _compare_table

    b = standing_bound(runner.robot)
    for az in (0.0, 90.0, 180.0):
        hand = b.mass * math.sqrt(9.81 / b.height) * b.distance(az)
        assert b.short_impulse(az) == pytest.approx(hand, rel=1e-12)
        wT = b.omega * 0.1
        assert b.impulse(az, 0.1) / b.short_impulse(az) == pytest.approx(wT / (1 - math.exp(-wT)))
    assert [round(b.short_impulse(a), 1) for a in (0.0, 180.0, 90.0)] == [25.0, 29.6, 40.5]
    assert round(100 * (b.impulse(0.0, 0.1) / b.short_impulse(0.0) - 1)) == 18

    plan = build_plan(
        parse_study(
            {
                "axes": {
                    "hierarchy": ["int-over-com", "hro"],
                    "push": {"azimuth": [0, 90], "magnitude": {"bisect": [0, 640], "steps": 7}},
                }
            }
        ),
        runner.robot,
    )
    rows = [
        {"hierarchy": h, "push.azimuth": az, "limit": lim, "censored": "", "resolution": 5.0}
        for h, az, lim in [
            ("int-over-com", 0.0, 160.0),
            ("hro", 0.0, 120.0),
            ("int-over-com", 90.0, 175.0),
            ("hro", 90.0, 170.0),
            ("int-over-com", 180.0, 160.0),
            ("hro", 180.0, 165.0),
        ]
    ]
    text = "\n".join(_compare_table(plan, rows))
    assert "| 0 | 160 | 120 | 40 | int-over-com |" in text
    assert "| 90 | 175 | 170 | 5 | within resolution |" in text
    assert "| 180 | 160 | 165 | 5 | within resolution |" in text


def test_heat_map_bins_keep_several_runs_per_cell():
    """64 random samples are not binned 8 × 8 (one run per cell): equal-count bins that keep
    ~10 runs per cell; a grid axis keeps its distinct values."""
    import numpy as np

    from hierbal_cli.sweep.report import RUNS_PER_CELL, _bins

    x = np.random.default_rng(3).uniform(0.8, 1.2, 64)
    for others in (1, 2, 4):
        idx, labels = _bins(x, others=others)
        counts = np.bincount(idx, minlength=len(labels))
        assert 2 <= len(labels) <= 8 and counts.min() * others >= RUNS_PER_CELL * 0.8, counts
    assert len(_bins(x, others=8)[1]) == 2
    idx, labels = _bins(np.array([0.0, 60.0, 0.0, 60.0]))
    assert labels == ["0", "60"] and idx.tolist() == [0, 1, 0, 1]
