"""Simulation: the plants (Pinocchio rigid contacts, MuJoCo), the paper's experiments and the
closed loop, over the model's structure (its contacts, tasks and hierarchies).

::

    from hierbal_cli.sim import RigidContactPlant, run_simulation, SimOptions
"""

from .closed_loop import (
    MAX_DURATION,
    PLANTS,
    SERIES_KEYS,
    STATUS_CODES,
    SimOptions,
    SimResult,
    make_plant,
    metrics,
    run_simulation,
)
from .experiments import (
    ALL_EXPERIMENTS,
    EXPERIMENTS,
    PAPER_HIERARCHIES,
    STAND,
    Experiment,
    Profile,
    experiment_tasks,
    get_experiment,
)
from .pushes import Push, PushSchedule, parse_push
from .rigid import PlantStep, RigidContactPlant

__all__ = [
    "ALL_EXPERIMENTS",
    "EXPERIMENTS",
    "Experiment",
    "MAX_DURATION",
    "MujocoPlant",
    "PAPER_HIERARCHIES",
    "PLANTS",
    "SERIES_KEYS",
    "PlantStep",
    "Profile",
    "Push",
    "PushSchedule",
    "RigidContactPlant",
    "STAND",
    "STATUS_CODES",
    "SimOptions",
    "SimResult",
    "experiment_tasks",
    "get_experiment",
    "make_plant",
    "metrics",
    "parse_push",
    "run_simulation",
]


def __getattr__(name):  # MujocoPlant imports mujoco: only when asked for
    if name == "MujocoPlant":
        from .mujoco_plant import MujocoPlant

        return MujocoPlant
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
