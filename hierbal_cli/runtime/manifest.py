"""The manifest of a generated library and its build stamp: read, checked, and the contract they
carry (layouts, status codes, variants, constants), with no CasADi and nothing of the sources."""

from __future__ import annotations

import json
import math
from pathlib import Path

from hierbal_cli.base import contract as _contract
from hierbal_cli.base.contract import MANIFEST_VERSION
from hierbal_cli.base.stamp import (  # noqa: F401 (re-exported)
    MAX_MANIFEST_BYTES,
    STAMP,
    JsonFileError,
    cpu_signature,
    file_sha256,
    read_json_file,
    read_stamp,
)
from hierbal_cli.base.structure import Structure

from ..errors import LibraryError

#: Keys a usable manifest must have, with their types.
_MANIFEST_KEYS = {
    "manifest_version": int,
    "model": str,
    "hash": str,
    "model_hash": str,
    "nq": int,
    "nv": int,
    "casadi_int_size": int,
    "layouts": dict,
    "contract": dict,
    "functions": list,
    "params_default": list,
    "passive_joints": list,
    "joint_names": list,
    "mass": float,
    "q0": list,
    "structure": dict,
}


def load_manifest(path: Path, fix: str) -> dict:
    """Read and check a manifest; a missing, corrupt or incomplete one raises :class:`LibraryError`."""
    path = Path(path)
    try:
        data = read_json_file(path, MAX_MANIFEST_BYTES)
    except JsonFileError as exc:
        if str(exc) == "missing":
            raise LibraryError(f"no generated code ({path} missing): {fix}") from None
        raise LibraryError(f"{path} is corrupt ({exc}): {fix}") from None
    if not isinstance(data, dict):
        raise LibraryError(f"{path} is corrupt (not a JSON object): {fix}")
    for key, typ in _MANIFEST_KEYS.items():
        val = data.get(key)
        if not isinstance(val, typ) or (typ is int and isinstance(val, bool)):
            if typ is float and isinstance(val, int) and not isinstance(val, bool):
                continue
            raise LibraryError(f"{path} is corrupt or from another hierbal (key {key!r}): {fix}")
    if data["manifest_version"] != MANIFEST_VERSION:
        raise LibraryError(
            f"{path} is from another hierbal (manifest version {data['manifest_version']}): {fix}"
        )
    for name in ("ref", "params", "core", "step"):
        lay = data["layouts"].get(name)
        if not isinstance(lay, dict) or not isinstance(lay.get("size"), int):
            raise LibraryError(f"{path} is corrupt (layout {name!r}): {fix}")
    return data


#: Functions the runtime calls by name (the rest are the analysis functions of each variant).
REQUIRED_FUNCTIONS = (
    "mass_matrix",
    "gravity",
    "nonlinear_effects",
    "frames",
    "com",
    "task_jacobians",
)


def _numbers(val, n: int) -> bool:
    return (
        isinstance(val, list)
        and len(val) == n
        and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
            for x in val
        )
    )


def check_manifest_values(data: dict, robot, path: Path, fix: str) -> None:
    """The manifest's contract, layouts and model values against this hierbal's contract
    (``hierbal_cli/base/contract.py``, imported) and the model: a manifest that passes carries nothing the
    runtime would misread. Called once its hash, dimensions and model hash are known to match."""
    nq, nv, n = robot.nq, robot.nv, robot.n
    st = robot.structure
    expected = {
        "contract": json.loads(json.dumps(_contract.manifest_contract())),
        "layouts": {
            lay.name: json.loads(json.dumps(lay.as_dict())) for lay in _contract.layouts(st, nv)
        },
        "structure": json.loads(json.dumps(_contract.manifest_structure(st, nv))),
    }
    for key, want in expected.items():
        if data[key] != want:
            raise LibraryError(
                f"{path} is from another hierbal ({key} differ from this hierbal's contract): {fix}"
            )
    psize = _contract.params_layout(st, n).size
    bad = [
        k
        for k, ok in (
            ("q0", _numbers(data["q0"], nq)),
            (
                "mass",
                isinstance(data["mass"], (int, float))
                and math.isfinite(data["mass"])
                and data["mass"] > 0,
            ),
            ("params_default", _numbers(data["params_default"], psize)),
            (
                "passive_joints",
                isinstance(data["passive_joints"], list)
                and len(data["passive_joints"]) == n
                and all(type(x) is int and x in (0, 1) for x in data["passive_joints"]),
            ),
            (
                "joint_names",
                isinstance(data["joint_names"], list)
                and len(data["joint_names"]) == n
                and all(isinstance(x, str) for x in data["joint_names"]),
            ),
            (
                "functions",
                all(
                    isinstance(f, dict)
                    and isinstance(f.get("name"), str)
                    and f["name"].startswith(robot.name + "_")
                    for f in data["functions"]
                )
                and set(REQUIRED_FUNCTIONS)
                <= {f["name"][len(robot.name) + 1 :] for f in data["functions"]},
            ),
        )
        if not ok
    ]
    if bad:
        raise LibraryError(f"{path} is corrupt ({', '.join(bad)}): {fix}")


class Contract:
    """The contract of a library as read from its manifest (see ``hierbal_cli/base/contract.py``):
    codes, constants, the model's structure, the params fields with their ranges, the layouts."""

    def __init__(self, manifest: dict):
        c = manifest["contract"]
        self.statuses: tuple[str, ...] = tuple(s["name"] for s in c["statuses"])
        self.status_codes = {s: i for i, s in enumerate(self.statuses)}
        self.bad_input: tuple[str, ...] = tuple(s["name"] for s in c["bad_input"])
        self.bad_input_messages: tuple[str, ...] = tuple(s["message"] for s in c["bad_input"])
        self.core_messages: tuple[str, ...] = tuple(s["message"] for s in c["core_codes"])
        self.qp_statuses: tuple[str, ...] = tuple(c["qp_statuses"])
        self.constants: dict[str, float] = dict(c["constants"])
        self.timing_stages: tuple[str, ...] = tuple(c["timing_stages"])
        #: The model's contacts, tasks and hierarchies.
        self.structure: Structure = Structure.from_dict(manifest["structure"])
        self.tasks: tuple[str, ...] = tuple(t.name for t in self.structure.tasks)
        ranges = {
            k: _contract.ParamRange(
                float(r["lo"]), float(r["hi"]), bool(r["lo_open"]), r["unit"], r["doc"]
            )
            for k, r in c["param_ranges"].items()
        }
        #: The params fields in the layout's order, each with its kind's range.
        self.param_fields: tuple[_contract.ParamField, ...] = tuple(
            _contract.ParamField(f["name"], int(f["size"]), f["kind"], f["toml"], f["doc"])
            for f in manifest["structure"]["params_fields"]
        )
        self.param_ranges: dict[str, _contract.ParamRange] = {
            f.name: ranges[f.kind] for f in self.param_fields
        }
        self.params_refusals: tuple[str, ...] = tuple(s["name"] for s in c["params_refusals"])
        self.params_refusal_messages: tuple[str, ...] = tuple(
            s["message"] for s in c["params_refusals"]
        )
        self.mass: float = float(manifest["mass"])
        self.layouts: dict[str, dict] = manifest["layouts"]
        self.offsets: dict[str, dict[str, tuple[int, int]]] = {
            name: {k: (int(v[0]), int(v[1])) for k, v in lay.items() if k != "size"}
            for name, lay in self.layouts.items()
        }

    def slices(self, layout: str) -> dict[str, slice]:
        return {k: slice(o, o + n) for k, (o, n) in self.offsets[layout].items()}
