"""The time series of a run as named columns, written as CSV or Parquet (atomically)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from hierbal_cli.base.structure import Structure

from ..errors import OutputError
from .files import staged_writer
from .quantities import com_task, error_rows, hand_task, task_error_keys

_AXES = ("x", "y", "z")
#: Names of the force variables of each kind of contact (world axes at the contact).
_FORCE = {"surface6d": ("fx", "fy", "fz", "mx", "my", "mz"), "point3d": ("fx", "fy", "fz")}
_WRENCH = ("fx", "fy", "fz", "mx", "my", "mz")


def _frame_errors(cols: dict, e: np.ndarray, t, keys) -> None:
    """Columns ``<key>_pos_err_<axis>`` and ``<key>_rot_err_<axis>`` of a task's errors ``e``."""
    for key, (pos, rot) in zip(keys, error_rows(t)):
        for tag, sl in (("pos", pos), ("rot", rot)):
            if sl is not None:
                for a, ax in enumerate(_AXES):
                    cols[f"{key}_{tag}_err_{ax}"] = e[:, sl.start + a]


def timeseries_columns(result, structure: Structure) -> dict[str, np.ndarray]:
    """Flat named columns of a :class:`~hierbal_cli.sim.SimResult` of a model with ``structure``
    (one row per step): the hand task's errors, positions and desired positions per frame (named
    by the frame keys: ``hand_l_pos_err_x``, ``hand_r_pos_d_z`` on Talos), the ``com_frame``
    task's (``com_pos_err_x``, ``com_x``, ``com_d_x``), every other task's errors per frame, the
    scale ``s_<task>`` and potential ``V_<task>`` of every task, the commanded ``F_bal_<contact>_*``
    and measured ``F_sole_<contact>_*`` of every contact, the torques, status and timings."""
    S = result.series
    hand, com = hand_task(structure), com_task(structure)
    keys = task_error_keys(structure)
    cols: dict[str, np.ndarray] = {"t": S["t"]}
    if hand is not None:
        _frame_errors(cols, S["e_int"], hand, hand.keys)
        for f, key in enumerate(hand.keys):
            for a, ax in enumerate(_AXES):
                cols[f"{key}_pos_{ax}"] = S["hand_pos"][:, f, a]
                cols[f"{key}_pos_d_{ax}"] = S["hand_pos_d"][:, f, a]
    if com is not None:
        _frame_errors(cols, S["e_c"], com, ("com",))
    for a, ax in enumerate(_AXES):
        cols[f"com_{ax}"] = S["com"][:, a]
        if com is not None:
            cols[f"com_d_{ax}"] = S["com_d"][:, a]
    for t in structure.tasks:
        if t.type != "posture" and t not in (hand, com):
            _frame_errors(cols, S[keys[t.name]], t, t.keys or (t.name,))
    for i, t in enumerate(structure.tasks):
        cols[f"s_{t.name}"] = S["s"][:, i]
    for i, (c, sl) in enumerate(zip(structure.contacts, structure.force_slices())):
        for j, comp in enumerate(_FORCE[c.type]):
            cols[f"F_bal_{c.name}_{comp}"] = S["F_bal"][:, sl.start + j]
        for j, comp in enumerate(_WRENCH):
            cols[f"F_sole_{c.name}_{comp}"] = S["F_sole"][:, i, j]
    for j, name in enumerate(result.joint_names):
        cols[f"tau_{name}"] = S["tau"][:, j]
    cols["status"] = S["status"].astype(np.int64)
    cols["contact_violated"] = S["violated"].astype(np.int64)
    for i, t in enumerate(structure.tasks):
        cols[f"V_{t.name}"] = S["V"][:, i]
    cols["core_us"], cols["qp_us"] = S["core_us"], S["qp_us"]
    return cols


#: Rows per chunk written at a time: what a write adds to the series it reads (~150 columns of
#: 8 bytes: ~12 MB per chunk), whatever the run's length.
CHUNK_ROWS = 10_000


def write_timeseries(path: Path, result, structure: Structure, fmt: str | None = None) -> None:
    """The columns of :func:`timeseries_columns` of a run of a model with ``structure``; ``fmt``
    ``.csv`` or ``.parquet`` (default: the suffix of ``path``), written atomically.

    The columns are views of the run's series; they are written :data:`CHUNK_ROWS` rows at a time
    (CSV lines, Parquet row groups), so the file is never assembled in memory beside them."""
    path = Path(path)
    fmt = (fmt or path.suffix).lower()
    if fmt not in (".csv", ".parquet"):
        raise OutputError(f"time series {path.name}: use a .csv or .parquet file name")
    cols = timeseries_columns(result, structure)
    names = list(cols)
    n_rows = len(cols["t"])
    chunks = (slice(k, min(k + CHUNK_ROWS, n_rows)) for k in range(0, max(n_rows, 1), CHUNK_ROWS))
    with staged_writer(path) as tmp:
        if fmt == ".csv":
            with open(tmp, "w", encoding="ascii", newline="\n") as fh:
                fh.write(",".join(names) + "\n")
                for sl in chunks:
                    data = np.column_stack([np.asarray(cols[n][sl], dtype=float) for n in names])
                    np.savetxt(fh, data, delimiter=",", fmt="%.9g")
        else:
            schema = pa.schema([(n, pa.from_numpy_dtype(np.asarray(cols[n]).dtype)) for n in names])
            with pq.ParquetWriter(str(tmp), schema) as writer:
                for sl in chunks:
                    writer.write_table(
                        pa.table({n: np.asarray(cols[n][sl]) for n in names}, schema=schema)
                    )
