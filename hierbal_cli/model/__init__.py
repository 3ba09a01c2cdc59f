"""The first stage: a model TOML and its URDF → a validated, reduced Pinocchio model.

::

    from hierbal_cli.model import load_model
    robot = load_model("talos")        # or the path of a model TOML
"""

from .resources import (
    Workspace,
    known_models,
    locate_package_data,
    models_dir,
    resolve_toml,
    user_cache_dir,
    workspace,
)
from .robot import RobotModel, load_model
from .schema import (
    SCHEMA,
    CustomFrame,
    ModelConfig,
    parse_config,
)
from .spec import JointValues, is_identifier

__all__ = [
    "SCHEMA",
    "CustomFrame",
    "JointValues",
    "ModelConfig",
    "RobotModel",
    "Workspace",
    "is_identifier",
    "known_models",
    "load_model",
    "locate_package_data",
    "models_dir",
    "parse_config",
    "resolve_toml",
    "user_cache_dir",
    "workspace",
]
