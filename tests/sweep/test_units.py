"""The client's order of a bisection study's Dask tasks (no Dask): chains with a coarse grid
find the plain bisection's limits on any outcomes (also where survival is not monotonic in the
push), each run once; a resumed study runs only what is missing; chains whose grid runs failed
are dropped, not waited for."""

from __future__ import annotations

import random
import zlib

import pytest

from hierbal_cli.sweep import build_plan, chain_limits, parse_study
from hierbal_cli.sweep.execute import _Units, run_chain, run_nodes


def _study(coarse: int = 0):
    magnitude = {"bisect": [0, 640], "steps": 7, **({"coarse": coarse} if coarse else {})}
    return parse_study(
        {
            "axes": {
                "hierarchy": ["int-over-com", "hro"],
                "push": {"azimuth": {"start": 0, "stop": 330, "step": 30}, "magnitude": magnitude},
            }
        }
    )


def _fell(task) -> bool:
    """Falls above a limit per direction, the outcome flipped for one run in 7 (seeded by the
    key): not monotonic in the push."""
    limit = 100 + 5 * (zlib.crc32(repr(task["push.azimuth"]).encode()) % 30)
    fell = task["push.magnitude"] > limit
    return fell if zlib.crc32(task.key.encode()) % 7 else not fell


def _drive(plan, stored=None, window=8, fail=()):
    """Run the units in order of submission (the oldest finishes first), ``window`` in flight;
    a unit whose index is in ``fail`` fails. Returns ({key: fell} of the runs made, the most
    units in flight, the runs of the chains dropped)."""
    stored = dict(stored or {})
    units = _Units(plan, stored, lambda: 3)
    made: dict[str, bool] = {}
    in_flight, most, index, dropped = [], 0, 0, 0
    while True:
        while len(in_flight) < window and (unit := units.next()) is not None:
            in_flight.append((index, unit))
            index += 1
        most = max(most, len(in_flight))
        if not in_flight:
            dropped = sum(c.steps - c.levels for c in units.blocked())
            return made, most, dropped
        i, (fn, args, runs, _key) = in_flight.pop(0)
        results = []
        if fn is run_chain:
            chain, state = args
            while state.step < chain.steps:
                task = chain.task(state)
                results.append((task.key, _fell(task), "", 0.1))
                state = state.after(_fell(task))
        else:
            assert fn is run_nodes
            results = [
                (chain.task(st).key, _fell(chain.task(st)), "", 0.1) for chain, st in args[0]
            ]
        assert len(results) == runs
        if i in fail:
            continue
        for key, fell, *_ in results:
            assert key not in made and key not in stored, "a run made twice"
            made[key] = fell
        units.record(results)


def _limits(plan, outcomes) -> list[tuple[float, bool]]:
    cols = {"key": list(outcomes), "fell": list(outcomes.values())}
    return [(lim["limit"], lim["complete"]) for lim in chain_limits(plan, cols)]


@pytest.mark.parametrize("coarse", [2, 4, 8, 128])
def test_coarse_grid_gives_the_plain_limits_on_any_outcome(robot, coarse):
    plain = build_plan(_study(), robot)
    plain_runs, plain_most, _ = _drive(plain)
    plan = build_plan(_study(coarse), robot)
    runs, most, _ = _drive(plan)
    assert len(plain_runs) == plain.total == 168 and len(runs) == plan.total
    assert _limits(plan, runs) == _limits(plain, plain_runs)
    assert all(complete for _, complete in _limits(plan, runs))
    assert set(plain_runs) <= set(runs)  # the plain bisection's runs, with their keys
    assert most == plain_most == 8


def test_coarse_grid_resumed_runs_only_what_is_missing(robot):
    """Stored: some grid runs of each chain, and for some chains whose path is stored the whole
    rest (a task's rows are one part: all or none)."""
    plan = build_plan(_study(8), robot)
    full, _, _ = _drive(plan)
    rng = random.Random(3)
    stored = {}
    for c in plan.chains:
        stored.update(
            {c.task(s).key: full[c.task(s).key] for s in c.coarse_states() if rng.random() < 0.7}
        )
        state, on_path, keep_rest = c.start(), True, rng.random() < 0.5
        while state.step < c.steps:
            key = c.task(state).key
            if state.step < c.levels:
                on_path &= key in stored
            elif on_path and keep_rest:
                stored[key] = full[key]
            state = state.after(full[key])
    made, _, _ = _drive(plan, stored)
    assert set(made) | set(stored) == set(full) and not set(made) & set(stored)


def test_chains_of_a_failed_grid_task_are_dropped(robot):
    plan = build_plan(_study(8), robot)
    made, _, dropped = _drive(plan, fail={0})  # the first batch of grid runs: 3 runs of chain 0
    assert dropped == 4  # chain 0's 4 steps after its grid cannot run
    assert len(made) == plan.total - 3 - 4
