"""The time series of a run as named columns, written as CSV or Parquet (atomically)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ..errors import OutputError
from .files import staged_writer

#: Time-series columns: (name, series key, component labels).
_AXES = ("x", "y", "z")


def timeseries_columns(result) -> dict[str, np.ndarray]:
    """Flat named columns of a :class:`~hierbal_cli.sim.SimResult` (one row per step)."""
    S = result.series
    cols: dict[str, np.ndarray] = {"t": S["t"]}
    for side, h in (("l", 0), ("r", 1)):
        for a, ax in enumerate(_AXES):
            cols[f"hand_{side}_pos_err_{ax}"] = S["e_int"][:, 6 * h + a]
        for a, ax in enumerate(_AXES):
            cols[f"hand_{side}_rot_err_{ax}"] = S["e_int"][:, 6 * h + 3 + a]
        for a, ax in enumerate(_AXES):
            cols[f"hand_{side}_pos_{ax}"] = S["hand_pos"][:, h, a]
            cols[f"hand_{side}_pos_d_{ax}"] = S["hand_pos_d"][:, h, a]
    for a, ax in enumerate(_AXES):
        cols[f"com_pos_err_{ax}"] = S["e_c"][:, a]
    for a, ax in enumerate(_AXES):
        cols[f"com_rot_err_{ax}"] = S["e_c"][:, 3 + a]
    for a, ax in enumerate(_AXES):
        cols[f"com_{ax}"] = S["com"][:, a]
        cols[f"com_d_{ax}"] = S["com_d"][:, a]
    for i, k in enumerate(("interaction", "com", "posture")):
        cols[f"s_{k}"] = S["s"][:, i]
    comp = ("fx", "fy", "fz", "mx", "my", "mz")
    for side, h in (("l", 0), ("r", 1)):
        for c in range(6):
            cols[f"F_bal_{side}_{comp[c]}"] = S["F_bal"][:, 6 * h + c]
            cols[f"F_sole_{side}_{comp[c]}"] = S["F_sole"][:, h, c]
    for j, name in enumerate(result.joint_names):
        cols[f"tau_{name}"] = S["tau"][:, j]
    cols["status"] = S["status"].astype(np.int64)
    cols["contact_violated"] = S["violated"].astype(np.int64)
    cols["V_int"], cols["V_c"], cols["V_pose"] = S["V"][:, 0], S["V"][:, 1], S["V"][:, 2]
    cols["core_us"], cols["qp_us"] = S["core_us"], S["qp_us"]
    return cols


#: Rows per chunk written at a time: what a write adds to the series it reads (~150 columns of
#: 8 bytes: ~12 MB per chunk), whatever the run's length.
CHUNK_ROWS = 10_000


def write_timeseries(path: Path, result, fmt: str | None = None) -> None:
    """``fmt`` ``.csv`` or ``.parquet`` (default: the suffix of ``path``), written atomically.

    The columns are views of the run's series; they are written :data:`CHUNK_ROWS` rows at a time
    (CSV lines, Parquet row groups), so the file is never assembled in memory beside them."""
    path = Path(path)
    fmt = (fmt or path.suffix).lower()
    if fmt not in (".csv", ".parquet"):
        raise OutputError(f"time series {path.name}: use a .csv or .parquet file name")
    cols = timeseries_columns(result)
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
