"""The paper's five experiments for the model's controllers (the hierarchies its TOML declares:
the paper's three on the shipped models), on one or two plants (``hierbal experiments``): the
runs, with each failure reported instead of stopping the others."""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field, replace

from ..control import get_hierarchy
from ..errors import HierbalError
from .closed_loop import SimOptions, SimResult, run_simulation
from .experiments import EXPERIMENTS, get_experiment


@dataclass
class Campaign:
    """``results[plant][(experiment, hierarchy)]`` and the failed or fallen runs, in words;
    ``hierarchies`` the hierarchies run, in the model's order."""

    plants: list[str]
    hierarchies: list[str] = field(default_factory=list)
    results: dict[str, dict[tuple[str, str], SimResult]] = field(default_factory=dict)
    failures: list[str] = field(default_factory=list)

    def runs(self, plant: str, experiment: str) -> list[SimResult]:
        """The runs of one experiment on one plant, in the hierarchies' order."""
        return [
            self.results[plant][(experiment, h)]
            for h in self.hierarchies
            if (experiment, h) in self.results[plant]
        ]


def run_campaign(
    robot,
    lib,
    names: list[str],
    plants: list[str],
    options: SimOptions,
    duration_scale: float = 1.0,
    progress_for=None,
    on_experiment=None,
    live_for=None,
    hierarchies: list[str] | None = None,
) -> Campaign:
    """Run ``names`` × the model's hierarchies (``hierarchies``: a selection of them, default
    all that its TOML declares, in its order) on each plant. ``options`` gives the plant and
    backend options (its plant and duration are set per run); ``progress_for(label)`` returns a
    context manager yielding a ``progress(k, N)`` callback (or None); ``on_experiment(plant, name,
    runs)`` is called when an experiment's runs (one per hierarchy) are done (plots, recordings);
    ``live_for(experiment, hierarchy, options)`` returns a context manager yielding a live view
    of one run: the ``monitor`` of :func:`run_simulation`, whose ``finish(result)`` is called
    after a successful run (a recording streamed while the run runs)."""
    for n in names:
        get_experiment(n)
    st = robot.structure
    hs = list(st.hierarchy_names) if hierarchies is None else list(hierarchies)
    hs = [get_hierarchy(st, h).name for h in hs]  # any the model declares, refused otherwise
    camp = Campaign(plants=list(plants), hierarchies=hs)
    for pl in plants:
        camp.results[pl] = {}
        for name in names:
            exp = EXPERIMENTS[name]
            for h in hs:
                opts = replace(options, plant=pl, duration=exp.duration * duration_scale)
                ctx = (
                    progress_for(f"{pl:6s} {name:13s} {h:13s}")
                    if progress_for
                    else contextlib.nullcontext()
                )
                live = live_for(name, h, opts) if live_for else contextlib.nullcontext()
                with ctx as progress, live as monitor:
                    try:
                        res = run_simulation(
                            robot, name, h, opts, lib=lib, progress=progress, monitor=monitor
                        )
                    except HierbalError as exc:  # reported; the other runs go on
                        camp.failures.append(f"{pl}/{name}/{h}: {exc}")
                        continue
                    if monitor is not None:
                        monitor.finish(res)
                camp.results[pl][(name, h)] = res
                if res.fell:
                    camp.failures.append(
                        f"{pl}/{name}/{h}: the robot fell at t = {res.time_of_fall:.3f} s "
                        f"({res.fall_reason})"
                    )
            if on_experiment is not None:
                runs = camp.runs(pl, name)
                if runs:
                    on_experiment(pl, name, runs)
    return camp
