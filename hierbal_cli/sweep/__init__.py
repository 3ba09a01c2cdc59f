"""Robustness studies at scale (``hierbal sweep``): a study file → tasks → Dask → Parquet → report.

::

    study.py    the study file: axes (grid, seeded random samples, bisection), validation
    tasks.py    tasks keyed by a hash of their parameters; bisection chains
    runner.py   one task's closed-loop run and its row of metrics (one runner per process)
    execute.py  Dask distributed: a LocalCluster or an existing scheduler, dependent chains
    results.py  the Parquet dataset, written as tasks finish; resume by key
    bound.py    the capture-point bound of standing balance without a step
    report.py   report.md/json, polar plot, heat maps, the worst case as .rrd

::

    from hierbal_cli.sweep import load_study, build_plan, open_client, prepare_output, run_plan
"""

from .bound import StandingBound, standing_bound
from .execute import SweepRun, open_client, output_lock, prepare_output, run_plan
from .report import chain_limits, write_report
from .results import SCHEMA, ResultsWriter, read_results, stored_keys, write_part
from .runner import TaskRunner
from .study import AXES, Study, load_study, parse_study
from .tasks import BisectState, Chain, Plan, Task, build_plan

__all__ = [
    "AXES",
    "BisectState",
    "Chain",
    "Plan",
    "ResultsWriter",
    "SCHEMA",
    "StandingBound",
    "Study",
    "SweepRun",
    "Task",
    "TaskRunner",
    "build_plan",
    "chain_limits",
    "load_study",
    "open_client",
    "output_lock",
    "parse_study",
    "prepare_output",
    "read_results",
    "run_plan",
    "standing_bound",
    "stored_keys",
    "write_part",
    "write_report",
]
