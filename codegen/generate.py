"""Code generation: symbolic model → CasADi C sources + headers + manifest in ``generated/<model>/``.

Three steps that each run alone (acados style): :func:`generate` writes the sources,
:func:`hierbal_codegen.build.build` compiles them with CMake, :mod:`hierbal_cli.runtime` loads the library.

Generated files (all but ``hb_model.h`` prefixed with the model name):

* ``<m>_mass_matrix.c`` … one CasADi function per file (CasADi's standard generated-C API);
* ``<m>_api.c``: the CasADi-API wrappers of the hierarchy functions of the C++ core
  (``<m>_projectors_<variant>``, ``<m>_lambda_<variant>``, ``<m>_hierarchy_<variant>``);
* ``<m>_hierbal.h``: the public C API of the library — dimensions, the status, variant,
  input-refusal and parameter-refusal codes as enums, the buffer layouts, the parameter ranges,
  the constants of the contract (:mod:`hierbal_cli.base.contract`) and every exported function. A C user
  includes only this header;
* ``<m>_params.h``: the model's values: nominal stance ``q0``, mass, the default run-time
  parameters (gains, contact model, torque limits, soft-constraint weights, from the TOML), the
  largest ``f_min`` (the weight per sole), the joints ``F_bal`` cannot reach, the joint names, the
  formulation hash and the mark of a live context derived from it;
* ``<m>_hierbal.hpp``: a header-only C++17 wrapper of the C API (:func:`hierbal_codegen.cpp_wrapper.cpp_header_text`);
* ``hb_model.h``: the same names without the model prefix, for the model-agnostic core
  (``csrc/``), plus the null-space basis partition;
* ``manifest.json``: everything above for the Python runtime (which never re-declares it), the
  hashes, and every function with its input/output shapes.

Hashes: ``model_hash`` is the model's own (:meth:`RobotModel.content_hash`: URDF bytes, parsed
formulation values and parameters); ``source_hash`` covers hierbal's codegen and core sources,
the CMake file and the CasADi version; ``hash`` combines both. The library returns ``hash`` from
``<m>_hb_hash()``; the runtime compares the manifest with the model's content hash and with the
library, and never hashes sources itself (staleness against the sources is decided here, at
codegen).

Unchanged inputs give byte-identical files (no time stamps are written).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import casadi as ca
import numpy as np

from hierbal_cli.base import contract
from hierbal_cli.base.files import write_if_changed as _write_if_changed
from hierbal_cli.base.paths import project_root
from hierbal_cli.base.stamp import MAX_MANIFEST_BYTES, JsonFileError, read_json_file

from .c_headers import (
    FunctionSpec,
    api_text,
    core_header_text,
    params_header_text,
    public_header_text,
)
from .cpp_wrapper import cpp_header_text
from .model_values import basis_partition, params_vector, parents, passive_joints
from .symbolic import SymbolicModel

CODEGEN_DIR = Path(__file__).resolve().parent
MANIFEST = "manifest.json"
MANIFEST_VERSION = contract.MANIFEST_VERSION

#: Hierarchy variants exposed through the CasADi API (HRO has no projectors of its own).


# =========================================================================== hashes


def source_hash(root: Path | None = None) -> str:
    """SHA-256 of hierbal's own sources that the library is built from: the generator, the contract
    (``csrc/*``, not its examples), the CMake file, and the CasADi version (the generator)."""
    root = Path(root) if root else project_root()
    h = hashlib.sha256()
    files = [(f"codegen/{p.name}", p) for p in sorted(CODEGEN_DIR.glob("*.py"))]
    files.append(("hierbal_cli/base/contract.py", Path(contract.__file__)))  # what the headers emit
    csrc = root / "csrc"  # the core's sources (csrc/examples holds the C programs, not the library)
    files += [(f"csrc/{p.name}", p) for p in sorted(csrc.glob("*")) if p.is_file()]
    files.append(("CMakeLists.txt", root / "CMakeLists.txt"))
    for label, f in files:
        h.update(label.encode())
        h.update(Path(f).read_bytes())
    h.update(ca.__version__.encode())  # type: ignore[attr-defined]  # CasADi's stub omits it
    return h.hexdigest()


def combined_hash(model_hash: str, src_hash: str) -> str:
    """The formulation hash: SHA-256 of the model's content hash and the source hash."""
    return hashlib.sha256(f"{model_hash}:{src_hash}".encode()).hexdigest()


def formulation_hash(robot, root: Path | None = None) -> str:
    """The hash a library of ``robot`` built from today's sources carries."""
    return combined_hash(robot.content_hash(), source_hash(root))


# =========================================================================== functions


def stacked_terms(sym: SymbolicModel, robot):
    """The frames' placements and the stacked Jacobians in the structure's order (the rows of
    :func:`hierbal_codegen.model_values.stacked_jacobians`): ``p (3 × frames)``,
    ``R (3 × 3 frames)``, ``J_bal`` (contact rows × nv), ``J_t`` (task rows × nv)."""
    st, fid = robot.structure, robot.frame_ids
    places = [sym.frame_placement(fid[k]) for k in st.frame_keys]
    p_frames = ca.horzcat(*[p for p, _ in places])
    R_frames = ca.horzcat(*[R for _, R in places])
    J = {k: sym.frame_jacobian(fid[k]) for k in st.frame_keys}
    _, J_com = sym.com()
    J_bal = ca.vertcat(*[J[c.name] if c.dim == 6 else J[c.name][0:3, :] for c in st.contacts])
    rows = []
    for t in st.tasks:
        if t.type == "frame6d":
            rows += [J[k] for k in t.keys]
        elif t.type == "position3d":
            rows += [J[k][0:3, :] for k in t.keys]
        elif t.type == "orientation3d":
            rows += [J[k][3:6, :] for k in t.keys]
        elif t.type == "com_frame":
            rows += [J_com, J[t.keys[0]][3:6, :]]
    J_t = ca.vertcat(*rows) if rows else ca.SX(0, sym.nv)
    return p_frames, R_frames, J_bal, J_t


def casadi_functions(robot) -> tuple[list[ca.Function], list[FunctionSpec]]:
    """The CasADi functions of one model, prefixed ``<model>_``."""
    m = robot.model
    st = robot.structure
    sym = SymbolicModel(m, np.asarray(m.armature))
    q, v = sym.q, sym.v
    prefix = robot.name + "_"

    M = sym.mass_matrix()
    g = sym.gravity()
    x_com, J_com = sym.com()
    p_frames, R_frames, J_bal, J_t = stacked_terms(sym, robot)
    nfr = len(st.frames)

    defs = [
        ("mass_matrix", [("q", q)], [("M", M)], "joint-space inertia M(q), armature included"),
        ("gravity", [("q", q)], [("g", g)], "generalized gravity g(q)"),
        (
            "nonlinear_effects",
            [("q", q), ("v", v)],
            [("h", sym.nonlinear_effects())],
            "h(q, v) = C(q, v) v + g(q)",
        ),
        (
            "frames",
            [("q", q)],
            [("p", p_frames), ("R", R_frames)],
            f"world placements of {', '.join(st.frame_keys)} (p: 3x{nfr}, R: 3x{3 * nfr} side by side)",
        ),
        (
            "com",
            [("q", q)],
            [("x_com", x_com), ("J_com", J_com)],
            "centre of mass and its Jacobian",
        ),
        (
            "task_jacobians",
            [("q", q)],
            [("J_bal", J_bal), ("J_t", J_t)],
            "the contacts' and the tasks' stacked Jacobians (LOCAL_WORLD_ALIGNED, structure order)",
        ),
        (
            "model_terms",
            [("q", q)],
            [
                ("M", M),
                ("g", g),
                ("p", p_frames),
                ("R", R_frames),
                ("x_com", x_com),
                ("J_bal", J_bal),
                ("J_t", J_t),
            ],
            "every term of the controller core in one call (shared subexpressions)",
        ),
    ]
    funcs, specs = [], []
    for name, ins, outs, doc in defs:
        f = ca.Function(
            prefix + name,
            [e for _, e in ins],
            [e for _, e in outs],
            [n for n, _ in ins],
            [n for n, _ in outs],
        )
        funcs.append(f)
        specs.append(
            FunctionSpec(
                name, [(n, e.shape) for n, e in ins], [(n, e.shape) for n, e in outs], "casadi", doc
            )
        )
    nv, nq = m.nv, m.nq
    for h in st.hierarchies:
        if not h.projected:
            continue
        var = h.c_name
        Ns = [(f"N{k + 2}", (nv, nv)) for k in range(len(h.levels))]
        specs.append(
            FunctionSpec(
                f"projectors_{var}",
                [("q", (nq, 1))],
                Ns,
                "core",
                f"dynamically consistent projectors N_2..N_{len(h.levels) + 1} of eq. (3), {h.name}",
            )
        )
        specs.append(
            FunctionSpec(
                f"lambda_{var}",
                [("q", (nq, 1))],
                [("Lambda", (nv, nv))],
                "core",
                f"decoupled inertia Lambda = Jbar^-T M Jbar^-1 of eq. (8), {h.name}",
            )
        )
        specs.append(
            FunctionSpec(
                f"hierarchy_{var}",
                [("q", (nq, 1))],
                [*Ns, ("Z", (nv, nv)), ("Jbar", (nv, nv)), ("Lambda", (nv, nv))],
                "core",
                f"N_2..N_{len(h.levels) + 1}, stacked Z_i (eq. 22), stacked Jbar (eqs. 23-24), "
                f"Lambda; {h.name}",
            )
        )
    return funcs, specs


# =========================================================================== the manifest


def manifest_dict(
    robot,
    specs,
    hash_: str,
    model_hash: str,
    src_hash: str,
    basis: list[tuple[list[int], list[int], float]],
    sources: dict[str, str],
) -> dict:
    """The contents of ``manifest.json``: the model, the hashes, the contract and the functions."""
    return {
        "manifest_version": MANIFEST_VERSION,
        "library_version": contract.version_string(),
        "model": robot.name,
        "hash": hash_,
        "model_hash": model_hash,
        "source_hash": src_hash,
        "casadi_version": ca.__version__,  # type: ignore[attr-defined]  # CasADi's stub omits it
        "casadi_int_size": 8,
        "nq": robot.nq,
        "nv": robot.nv,
        "library": f"libhierbal_{robot.name}.so",
        "structure": contract.manifest_structure(robot.structure, robot.nv),
        "joint_names": robot.joint_names,
        "mass": robot.mass,
        "q0": [float(x) for x in robot.q0],
        "params_default": params_vector(robot),
        "passive_joints": passive_joints(robot),
        "parents": parents(robot),
        "basis_partition": {
            h.name: {"pivots": piv, "free": free, "cond_at_stance": round(cond, 6)}
            for h, (piv, free, cond) in zip(robot.structure.hierarchies, basis)
        },
        "contract": contract.manifest_contract(),
        "layouts": {lay.name: lay.as_dict() for lay in contract.layouts(robot.structure, robot.nv)},
        "functions": [
            {
                "name": f"{robot.name}_{s.name}",
                "kind": s.kind,
                "doc": s.doc,
                "inputs": [{"name": nm, "shape": list(sh)} for nm, sh in s.inputs],
                "outputs": [{"name": nm, "shape": list(sh)} for nm, sh in s.outputs],
            }
            for s in specs
        ],
        "sources": sources,  # file name -> SHA-256 of its bytes (the manifest itself not included)
    }


def generate(robot, out_dir: Path, root: Path | None = None) -> dict:
    """Write the generated sources of ``robot`` into ``out_dir``; returns the manifest dict.

    Files whose content did not change are not touched (so a warm build recompiles nothing).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    funcs, specs = casadi_functions(robot)
    model_hash = robot.content_hash()
    src_hash = source_hash(root)
    hash_ = combined_hash(model_hash, src_hash)
    texts: dict[str, str] = {}
    for f in funcs:
        fname = f"{f.name()}.c"
        cg = ca.CodeGenerator(fname, {"with_header": False})
        cg.add(f)
        texts[fname] = cg.dump()
    terms = next(f for f in funcs if f.name().endswith("_model_terms"))
    basis = [basis_partition(robot, h) for h in robot.structure.hierarchies]
    name = robot.name
    texts[f"{name}_hierbal.h"] = public_header_text(robot, funcs, specs, basis)
    texts[f"{name}_params.h"] = params_header_text(robot, hash_)
    texts["hb_model.h"] = core_header_text(robot, terms.sz_w(), terms.sz_iw(), hash_, basis)
    texts[f"{name}_api.c"] = api_text(robot, specs)
    texts[f"{name}_hierbal.hpp"] = cpp_header_text(robot)
    digests = {
        fname: hashlib.sha256(text.encode()).hexdigest() for fname, text in sorted(texts.items())
    }
    manifest = manifest_dict(robot, specs, hash_, model_hash, src_hash, basis, digests)
    texts[MANIFEST] = json.dumps(manifest, indent=2, sort_keys=True) + "\n"
    stale = {p.name for p in out_dir.iterdir() if p.is_file()} - set(texts)
    for fname in stale:
        if fname.endswith((".c", ".h", ".hpp", ".json")):
            (out_dir / fname).unlink()
    for fname, text in texts.items():
        _write_if_changed(out_dir / fname, text)
    return manifest


def read_manifest(out_dir: Path) -> dict | None:
    """The manifest in ``out_dir``, or None if it is missing or not a readable JSON object."""
    p = Path(out_dir) / MANIFEST
    try:
        data = read_json_file(p, MAX_MANIFEST_BYTES)
    except JsonFileError:
        return None
    return data if isinstance(data, dict) else None


def sources_intact(out_dir: Path, manifest: dict) -> bool:
    """Every generated file the manifest lists is present with the digest it recorded, and no
    other source lies beside them."""
    sources = manifest.get("sources")
    if not isinstance(sources, dict) or not sources:
        return False
    out_dir = Path(out_dir)
    present = {
        p.name for p in out_dir.iterdir() if p.is_file() and p.suffix in (".c", ".h", ".hpp")
    }
    if present != set(sources):
        return False
    for fname, digest in sources.items():
        try:
            if hashlib.sha256((out_dir / fname).read_bytes()).hexdigest() != digest:
                return False
        except OSError:
            return False
    return True
