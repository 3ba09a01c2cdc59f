"""hierbal's exceptions: one typed exception per stage of the pipeline, all under
:class:`HierbalError` (which the CLI turns into one ``Error: ...`` line and exit code 2). Every
message names the problem and the fix.

============================  =======================================================
stage                         exception
============================  =======================================================
model (TOML, URDF, frames)    :class:`ModelError` (:class:`ConfigError`, :class:`UnknownModelError`, :class:`UnknownFrameError`)
codegen (generation, build)   :class:`BuildError`
runtime (the library)         :class:`LibraryError`
control (the controller)      :class:`ControllerError`
QP (wrench distribution)      :class:`QPError`
simulation (plants, runs)     :class:`PlantError`, :class:`SimulationError`, :class:`ExperimentError`
analysis                      :class:`AnalysisError`
outputs (files, recordings)   :class:`OutputError`
sweeps (studies, clusters)    :class:`SweepError` (:class:`ResultsWriteError`)
============================  =======================================================
"""

from __future__ import annotations

from hierbal_cli.base.errors import BuildError, HierbalError

__all__ = [
    "AnalysisError",
    "BuildError",
    "ConfigError",
    "ControllerError",
    "ExperimentError",
    "HierbalError",
    "LibraryError",
    "ModelError",
    "OutputError",
    "PlantError",
    "QPError",
    "ResultsWriteError",
    "SimulationError",
    "SweepError",
    "UnknownFrameError",
    "UnknownModelError",
]


class ModelError(HierbalError):
    """A model name, TOML, URDF or frame that cannot be used."""


class UnknownModelError(ModelError):
    """A model name that is not one of the shipped or given model TOMLs."""

    def __init__(self, name: str, known: list[str]):
        self.name, self.known = name, known
        super().__init__(
            f"unknown model {name!r}: use one of {', '.join(known) or '(none)'} "
            f"or the path of a model TOML"
        )


class UnknownFrameError(ModelError):
    """A frame named in the model TOML that the URDF does not have."""

    def __init__(self, frame: str, key: str, toml: str):
        self.frame, self.key = frame, key
        super().__init__(
            f"frame {frame!r} ({key} in {toml}) is not in the URDF: fix the name or declare it "
            f"under [[frames.custom]]"
        )


class ConfigError(ModelError):
    """A malformed or incomplete model TOML."""


class LibraryError(HierbalError):
    """A generated library or manifest that is missing, stale, corrupt or built for another model."""


class ControllerError(HierbalError):
    """Bad input to the controller that is not a state (wrong shapes or types, unknown hierarchy,
    parameters outside their ranges or inconsistent)."""


class QPError(HierbalError):
    """A wrench-distribution QP that cannot be set up (parameters, backend, settings, problem shapes),
    or a result that is asked to be certified and is not."""


class PlantError(HierbalError):
    """A plant that cannot be built or stepped with the given options or inputs."""


class SimulationError(HierbalError):
    """A closed-loop run that cannot go on (the plant diverged, bad run options)."""


class ExperimentError(HierbalError):
    """An unknown experiment or an experiment option that cannot be used."""


class AnalysisError(HierbalError):
    """An analysis that cannot be run with the given options."""


class OutputError(HierbalError):
    """An output path that cannot be written."""


class SweepError(HierbalError):
    """A study file that cannot be run (unknown axis, empty range, non-finite value), a results
    folder that cannot be used or resumed, or a cluster that cannot run the study."""


class ResultsWriteError(SweepError):
    """A part file of a sweep's results that could not be written (a full disk, the file size
    limit): its ``path``, ``why`` (the system's reason) and the ``rows`` of the task that are lost
    with it. Raised on a worker and sent to the client, which stops the sweep on it."""

    def __init__(self, path: str, why: str, rows: int):
        self.path, self.why, self.rows = str(path), str(why), int(rows)
        super().__init__(self.path, self.why, self.rows)  # the arguments pickle it back

    def __str__(self) -> str:
        lost = (
            "the row of its task is" if self.rows == 1 else f"the {self.rows} rows of its task are"
        )
        return f"cannot write {self.path} ({self.why}): {lost} lost"
