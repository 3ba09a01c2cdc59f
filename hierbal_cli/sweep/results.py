"""The results of a sweep: one row per run in a Parquet dataset, written as the tasks finish.

Layout of an output folder ``DIR``::

    DIR/.sweep.lock       held by the sweep that writes into DIR (see execute.output_lock)
    DIR/study.toml        the study file as given (copied at the start)
    DIR/study.json        the parsed study, its hash, the model hash and the hierbal version
    DIR/results/          the dataset: part-<id>.parquet, one per Dask task, written by the worker
                          that ran it, every row's schema :data:`SCHEMA` (read it with
                          :func:`read_results`: one row per key)
    DIR/report.md, ...    written when the sweep is done (see :mod:`hierbal_cli.sweep.report`)

The dataset is incremental by design: each task's rows are one part file (:func:`write_part`),
written atomically (a hidden temporary file renamed into place, which pyarrow's dataset
discovery skips) before the task reports back. A run that is stopped or killed leaves the parts
written so far, every one whole; the runs of unfinished tasks run again with ``--resume``, which
reads the keys of the stored rows and skips those runs. A task that Dask ran twice (its worker
died after writing) wrote its rows twice: :func:`read_results` keeps one row per key, and refuses
a part whose columns are not :data:`SCHEMA`.
"""

from __future__ import annotations

import io
import math
import os
import socket
import time
import uuid
from collections.abc import Set as AbstractSet
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.dataset as pads
import pyarrow.parquet as pq

from hierbal_cli.base.contract import STATUS_CODES

from ..errors import ResultsWriteError, SweepError
from ..io.files import atomic_write_bytes
from .runner import COUNT_METRICS, ERROR_METRICS
from .study import AXES

RESULTS = "results"


def _schema() -> pa.Schema:
    f64, i64, s, b = pa.float64(), pa.int64(), pa.string(), pa.bool_()
    fields = [
        ("key", s),
        ("chain", s),
        ("step", i64),
        ("bisect_axis", s),
        ("bisect_survives", f64),
        ("bisect_falls", f64),
        ("model", s),
        ("model_hash", s),
        ("hierbal_version", s),
        ("duration", f64),
        ("max_foot_slide", f64),
    ]
    fields += [(n, s if a.kind in ("choice", "frame") else f64) for n, a in AXES.items()]
    fields += [
        ("fell", b),
        ("time_of_fall", f64),
        ("fall_reason", s),
        ("error", s),
        ("sim_time_s", f64),
        ("run_wall_time_s", f64),
        ("wall_time_s", f64),
    ]
    fields += [(k, f64) for k in ERROR_METRICS] + [(k, i64) for k in COUNT_METRICS]
    fields += [(f"steps_{st}", i64) for st in STATUS_CODES]
    fields += [
        ("cop_margin_min", f64),
        ("friction_margin_min", f64),
        ("normal_force_min", f64),
        ("foot_slide_max", f64),
        ("worker", s),
        ("finished_at", pa.timestamp("ms", tz="UTC")),
    ]
    return pa.schema(fields)


#: The columns of every row: provenance, the parameters (one column per axis of the study
#: schema, named as in the study file), the outcome and metrics, where and when it ran.
SCHEMA = _schema()


def _table(rows: list[dict]) -> pa.Table:
    rows = [dict(r, finished_at=int(r["finished_at"] * 1000)) for r in rows]
    return pa.Table.from_pylist(rows, schema=SCHEMA)


def write_part(out_dir, rows: list[dict]) -> Path | None:
    """Write ``rows`` as one new part file of ``DIR/results`` (``out_dir`` is ``DIR`` or
    ``DIR/results``), atomically; None when there are no rows. A write that fails (a full
    disk) raises :class:`~hierbal_cli.errors.ResultsWriteError` and leaves no file behind (the
    parts written before are as they were)."""
    if not rows:
        return None
    d = Path(out_dir)
    d = d if d.name == RESULTS else d / RESULTS
    buf = io.BytesIO()
    pq.write_table(_table(rows), buf, compression="zstd")
    path = d / f"part-{uuid.uuid4().hex[:16]}.parquet"
    try:
        atomic_write_bytes(path, buf.getvalue())
    except OSError as exc:
        raise ResultsWriteError(str(path), exc.strerror or str(exc), len(rows)) from None
    return path


def check_writable(results_dir: Path) -> None:
    """Refuse (SweepError) a results folder that this process cannot write into."""
    if not results_dir.is_dir() or not os.access(results_dir, os.W_OK | os.X_OK):
        raise SweepError(
            f"cannot write into {results_dir} from {socket.gethostname()}: mount the output "
            "folder at the same path on every worker"
        )


class ResultsWriter:
    """Appends rows to ``DIR/results`` in atomic part files, once per key (for a process that
    makes runs and stores them itself; a sweep's workers write one part per task with
    :func:`write_part`).

    ``done``: the keys already stored (from :func:`stored_keys`); ``batch``/``interval``: a part
    is written when this many rows are buffered or this many seconds passed since the last one.
    """

    def __init__(
        self,
        out_dir: Path | str,
        done: AbstractSet[str] = frozenset(),
        batch: int = 64,
        interval: float = 2.0,
    ):
        self.dir = Path(out_dir) / RESULTS
        self.dir.mkdir(parents=True, exist_ok=True)
        self.keys = set(done)
        self.batch, self.interval = int(batch), float(interval)
        self._rows: list[dict] = []
        self._last = time.monotonic()
        self.written = 0

    def add(self, row: dict) -> bool:
        """Buffer ``row`` (False, and dropped, if its key is stored already); flush when due."""
        if row["key"] in self.keys:
            return False
        self.keys.add(row["key"])
        self._rows.append(row)
        if len(self._rows) >= self.batch or time.monotonic() - self._last >= self.interval:
            self.flush()
        return True

    def flush(self) -> None:
        """Write the buffered rows as one new part file (nothing when empty)."""
        self._last = time.monotonic()
        if not self._rows:
            return
        write_part(self.dir, self._rows)
        self.written += len(self._rows)
        self._rows.clear()


def read_results(out_dir: Path | str) -> pa.Table:
    """Every stored run of ``DIR/results``, one row per key (a task that Dask ran twice, or a
    part copied in twice, wrote some rows twice: the first one is kept); an empty table with
    :data:`SCHEMA` if none. A part file whose columns are not :data:`SCHEMA` (another version's,
    another program's) is refused, naming it."""
    d = Path(out_dir) / RESULTS
    parts = sorted(d.glob("part-*.parquet")) if d.is_dir() else []
    if not parts:
        return SCHEMA.empty_table()
    for part in parts:
        try:
            schema = pq.read_schema(part)
        except (pa.ArrowInvalid, OSError) as exc:
            raise SweepError(
                f"cannot read the results part {part} ({exc}): remove the damaged part file"
            ) from None
        if not schema.remove_metadata().equals(SCHEMA):
            raise SweepError(
                f"{part} is not a part of this hierbal's results (its columns differ): move it "
                "out of the folder"
            )
    try:
        table = pads.dataset([str(p) for p in parts], format="parquet", schema=SCHEMA).to_table()
    except (pa.ArrowInvalid, OSError) as exc:
        raise SweepError(
            f"cannot read the results in {d} ({exc}): remove the damaged part file"
        ) from None
    _, first = np.unique(
        np.asarray(table.column("key").to_pylist(), dtype=object), return_index=True
    )
    if len(first) == table.num_rows:
        return table
    return table.take(pa.array(np.sort(first)))


def stored_keys(out_dir: Path) -> set[str]:
    """The keys of the stored rows."""
    return set(read_results(out_dir).column("key").to_pylist())


def as_columns(table: pa.Table) -> dict[str, np.ndarray]:
    """The table as NumPy columns (strings as object arrays, NaN for missing numbers)."""
    out = {}
    for name in table.column_names:
        col = table.column(name)
        if pa.types.is_string(col.type):
            out[name] = np.array(col.to_pylist(), dtype=object)
        elif pa.types.is_timestamp(col.type):
            out[name] = np.array(col.cast(pa.int64()).to_pylist(), dtype=float) / 1000.0
        else:
            out[name] = np.array([math.nan if v is None else v for v in col.to_pylist()])
    return out


def clear_partial(out_dir: Path) -> None:
    """Remove the temporary files that a killed writer may have left in ``DIR/results``."""
    d = Path(out_dir) / RESULTS
    for f in d.glob(".part-*") if d.is_dir() else ():
        try:
            os.unlink(f)
        except OSError:
            pass
