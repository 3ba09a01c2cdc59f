"""The controller: the model's hierarchies, references, the step and its result, and the NumPy
reference implementation it is tested against.

::

    from hierbal_cli.control import Controller
"""

from .controller import CONTROLLER_BACKENDS, Controller
from .hierarchy import Hierarchy, get_hierarchy
from .references import References
from .result import StepResult

__all__ = [
    "CONTROLLER_BACKENDS",
    "Controller",
    "Hierarchy",
    "References",
    "StepResult",
    "get_hierarchy",
]
