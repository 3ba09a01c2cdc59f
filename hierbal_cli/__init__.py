"""hierbal: hierarchical whole-body balancing (Henze, Dietrich, Ott, RA-L 2016).

The pipeline, one subpackage per stage::

    model/     TOML + URDF -> validated, reduced Pinocchio model          load_model
    (codegen/) symbolic model -> generated C, CMake library, manifest     run_codegen
    runtime/   the library through ctypes, checked before any call        GeneratedLibrary
    control/   hierarchy table, references, the controller step           Controller
    qp/        the wrench-distribution QP, one module per backend         WrenchDistributionQP
    sim/       plants, the paper's experiments, the closed loop           RigidContactPlant, run_simulation
    analysis/  the checks of Sec. II                                      analyze
    io/        outputs: time series, plots, recordings, report
    perf/      hierbal bench
    cli/       the hierbal command

The public Python API::

    from hierbal_cli import load_model, Controller, RigidContactPlant
"""

__version__ = "0.2.0"

from .errors import HierbalError  # noqa: F401

_LAZY = {
    "load_model": ("model", "load_model"),
    "Controller": ("control", "Controller"),
    "References": ("control", "References"),
    "RigidContactPlant": ("sim", "RigidContactPlant"),
    "MujocoPlant": ("sim", "MujocoPlant"),
    "GeneratedLibrary": ("runtime", "GeneratedLibrary"),
    "run_simulation": ("sim", "run_simulation"),
    "SimOptions": ("sim", "SimOptions"),
    "analyze": ("analysis", "analyze"),
}


def __getattr__(name):  # lazy, so that `hierbal --version` does not import the numerics
    if name in _LAZY:
        import importlib

        mod, attr = _LAZY[name]
        return getattr(importlib.import_module(f".{mod}", __name__), attr)
    raise AttributeError(f"module 'hierbal_cli' has no attribute {name!r}")
