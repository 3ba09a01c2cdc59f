"""Fixtures of the output tests: short closed-loop runs (recorded once per session) and readers of
a recording's data and blueprint, as the viewer will see them."""

from __future__ import annotations

import collections
from dataclasses import dataclass, field

import numpy as np
import pytest

DURATION = 0.3


@pytest.fixture(scope="session")
def short_runs(robot, lib):
    """com-step for 0.3 s with Int. over CoM and HRO (the Python DAQP backend)."""
    from hierbal_cli.sim import SimOptions, run_simulation

    opts = SimOptions(duration=DURATION, backend="daqp")
    return [run_simulation(robot, "com-step", h, opts, lib=lib) for h in ("int-over-com", "hro")]


@pytest.fixture(scope="session")
def visual(robot):
    from hierbal_cli.io import recording

    return recording.load_visual(robot)


@dataclass
class Recording:
    """A recording read back: its store entries, chunks by entity, and its blueprint's views."""

    path: object
    recordings: list
    blueprints: list
    chunks: list
    rows: collections.Counter = field(default_factory=collections.Counter)
    static: dict = field(default_factory=lambda: collections.defaultdict(set))
    views: list = field(default_factory=list)
    blueprint: dict = field(default_factory=dict)

    @property
    def entities(self) -> set[str]:
        return set(self.rows) | set(self.static)

    def column(self, entity: str, component: str) -> tuple[np.ndarray, list]:
        """(sim_time [s], values per row) of a time-varying component, in time order."""
        t, vals = [], []
        for c in self.chunks:
            if c.entity_path != entity or c.is_static:
                continue
            rb = c.to_record_batch()
            if component in rb.schema.names:
                t.extend(rb.column("sim_time").cast("int64").to_pylist())
                vals.extend(rb.column(component).to_pylist())
        order = np.argsort(t, kind="stable")
        return np.asarray(t, dtype=float)[order] * 1e-9, [vals[i] for i in order]

    def static_value(self, entity: str, component: str):
        for c in self.chunks:
            if c.entity_path == entity and c.is_static:
                rb = c.to_record_batch()
                if component in rb.schema.names:
                    return rb.column(component).to_pylist()[0]
        return None


def read_recording(path) -> Recording:
    """Every chunk of the one recording in ``path`` and the components of its blueprint."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    rec = Recording(path, reader.recordings(), reader.blueprints(), [])
    for store in rec.recordings:
        rec.chunks += reader.stream(store=store).to_chunks()
    for c in rec.chunks:
        if c.is_static:
            rec.static[c.entity_path] |= set(c.to_record_batch().schema.names)
        else:
            rec.rows[c.entity_path] += c.num_rows
    for store in rec.blueprints:
        for c in reader.stream(store=store).to_chunks():
            rb = c.to_record_batch()
            comps = {n: rb.column(n).to_pylist()[-1] for n in rb.schema.names if ":" in n}
            rec.blueprint.setdefault(c.entity_path, {}).update(comps)
    for ent, comps in rec.blueprint.items():
        if "ViewBlueprint:class_identifier" in comps:
            rec.views.append(
                {
                    "entity": ent,
                    "class": comps["ViewBlueprint:class_identifier"][0],
                    "name": (comps.get("ViewBlueprint:display_name") or [""])[0],
                    "origin": comps["ViewBlueprint:space_origin"][0],
                    "props": {
                        k: v
                        for e, v in rec.blueprint.items()
                        if e.startswith(ent + "/")
                        for k in [e[len(ent) + 1 :]]
                    },
                }
            )
    return rec


@pytest.fixture(scope="session")
def read_rrd():
    return read_recording
