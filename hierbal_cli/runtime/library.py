"""ctypes runtime of the generated library (no CasADi, no hashing of sources).

:class:`GeneratedLibrary` loads ``libhierbal_<model>.so`` after checking, before any call into it:

1. the manifest (``generated/<model>/manifest.json``) is readable and complete;
2. it is for this model: same name, ``nq``/``nv`` and :meth:`RobotModel.content_hash` (the URDF
   bytes and the parsed TOML values; computed here, cheap);
3. the library file is the one the build stamp recorded (its SHA-256: a truncated, zeroed or
   replaced file is refused before ``dlopen``), built from this manifest's hash;
4. once loaded, the library itself reports the same hash (``<m>_hb_hash()``), dimensions,
   ``casadi_int`` width and buffer sizes as the manifest.

Each refusal names the command that rebuilds the library. Staleness against hierbal's own
sources is decided by ``hierbal codegen`` (which has them), not here: a deployed library plus its
manifest loads without the codegen sources or CasADi.

``argtypes``/``restype`` are declared for every symbol and the call buffers are allocated once;
every output is returned as a fresh (Fortran-ordered) array, the caller's to keep. Everything the
contract defines (layouts, status codes, variants, constants, default parameters) is read from the
manifest.

**Threads.** One :class:`GeneratedLibrary` may be shared between threads: each function's call
buffers (and the context of :meth:`GeneratedLibrary.hierarchy` and
:meth:`GeneratedLibrary.references_at`) are guarded by a lock held from filling the inputs to
copying the outputs out, so a call never returns another thread's answer. ctypes releases the GIL
during the C call, so calls of different functions run in parallel; calls of one function run
one at a time.

**Bad input.** Every entry point that takes ``q`` checks it as the embedded step does
(:class:`~.checks.ConfigurationCheck`: finite, within the contract's ranges, a base quaternion that is
neither zero nor further than ``quat_norm_tol`` from unit norm, normalised otherwise) and refuses it
with a :class:`ControllerError` naming the reason; ``v`` must be finite.
"""

from __future__ import annotations

import ctypes
import logging
import threading
from pathlib import Path

import numpy as np

from hierbal_cli.base.files import reading_folders

from ..arguments import file_problem, instance, path_like, robot_model, shown
from ..errors import ControllerError, LibraryError
from ..model.resources import Workspace, workspace
from .checks import ConfigurationCheck, as_float, checked
from .contexts import CoreWorkspace, StepContext
from .manifest import (
    STAMP,
    Contract,
    check_manifest_values,
    cpu_signature,
    file_sha256,
    load_manifest,
    read_stamp,
)

log = logging.getLogger(__name__)
_DP = ctypes.POINTER(ctypes.c_double)
_CASADI_INT = ctypes.c_longlong


def _ptr(a: np.ndarray):
    return a.ctypes.data_as(_DP)


class CasadiFunction:
    """A function of the CasADi generated-C API, called through ctypes with fixed buffers (guarded
    by a lock: one call at a time) and returning fresh arrays."""

    # The API's functions <name>_n_in, ... as ctypes objects, set by __init__ (setattr over the
    # suffixes); _NamedFuncPointer is typeshed's name for their type (no run-time name).
    _c_n_in: ctypes._NamedFuncPointer
    _c_n_out: ctypes._NamedFuncPointer
    _c_sparsity_in: ctypes._NamedFuncPointer
    _c_sparsity_out: ctypes._NamedFuncPointer
    _c_work: ctypes._NamedFuncPointer

    def __init__(self, lib: ctypes.CDLL, name: str):
        self.name = name
        self._lock = threading.Lock()
        try:
            self._f = getattr(lib, name)
            syms = {
                s: getattr(lib, name + s)
                for s in ("_n_in", "_n_out", "_sparsity_in", "_sparsity_out", "_work")
            }
        except AttributeError:
            raise LibraryError(
                f"symbol {name} missing from the library: rebuild with `hierbal codegen`"
            ) from None
        for suffix, restype, argtypes in (
            ("_n_in", _CASADI_INT, []),
            ("_n_out", _CASADI_INT, []),
            ("_sparsity_in", ctypes.POINTER(_CASADI_INT), [_CASADI_INT]),
            ("_sparsity_out", ctypes.POINTER(_CASADI_INT), [_CASADI_INT]),
            ("_work", ctypes.c_int, [ctypes.POINTER(_CASADI_INT)] * 4),
        ):
            fn = syms[suffix]
            fn.restype, fn.argtypes = restype, argtypes
            setattr(self, "_c" + suffix, fn)
        self._f.restype = ctypes.c_int
        self._f.argtypes = [
            ctypes.POINTER(_DP),
            ctypes.POINTER(_DP),
            ctypes.POINTER(_CASADI_INT),
            _DP,
            ctypes.c_int,
        ]
        n_in, n_out = int(self._c_n_in()), int(self._c_n_out())
        self.in_shapes = [
            self._dense_shape(self._c_sparsity_in(i), f"input {i}") for i in range(n_in)
        ]
        self.out_shapes = [
            self._dense_shape(self._c_sparsity_out(i), f"output {i}") for i in range(n_out)
        ]
        sz = [_CASADI_INT() for _ in range(4)]
        self._c_work(*[ctypes.byref(s) for s in sz])
        self._iw = np.zeros(max(1, sz[2].value), dtype=np.int64)
        self._w = np.zeros(max(1, sz[3].value))
        self._in = [np.zeros(s, order="F") for s in self.in_shapes]
        self._out = [np.zeros(s, order="F") for s in self.out_shapes]
        self._in_flat = [b.reshape(-1, order="F") for b in self._in]  # views, column-major
        self._arg = (_DP * max(1, n_in))(*[_ptr(a) for a in self._in])
        self._res = (_DP * max(1, n_out))(*[_ptr(a) for a in self._out])
        self._iw_p = self._iw.ctypes.data_as(ctypes.POINTER(_CASADI_INT))
        self._w_p = _ptr(self._w)

    @staticmethod
    def _dense_shape(sp, what: str) -> tuple[int, int]:
        nrow, ncol = int(sp[0]), int(sp[1])
        dense = int(sp[2]) == 1 and ncol > 0 or (nrow * ncol == 0)
        if not dense:
            # compressed column storage: dense iff colind[-1] == nrow*ncol
            if int(sp[2 + ncol]) != nrow * ncol:
                raise LibraryError(f"{what} is sparse; hierbal only calls dense functions")
        return nrow, ncol

    def __call__(self, *inputs) -> list[np.ndarray]:
        """The outputs at ``inputs`` (each the size of its input), as new arrays."""
        if len(inputs) != len(self._in):
            raise ControllerError(f"{self.name} takes {len(self._in)} inputs, got {len(inputs)}")
        xs = []
        for buf, x in zip(self._in, inputs):
            x = as_float(x, f"{self.name} input")
            if x.size != buf.size:
                raise ControllerError(
                    f"{self.name}: input of size {x.size}, expected shape {buf.shape}"
                )
            xs.append(x.reshape(-1, order="F"))
        return self.call_flat(*xs)

    def call_flat(self, *xs: np.ndarray) -> list[np.ndarray]:
        """The call itself, on inputs already checked: float64 vectors of the inputs' sizes."""
        with self._lock:  # the buffers are this function's: filled, called and copied as one
            for buf, x in zip(self._in_flat, xs):
                buf[:] = x
            st = self._f(self._arg, self._res, self._iw_p, self._w_p, 0)
            out = [o.copy(order="F") for o in self._out]
        if st != 0:
            raise LibraryError(f"{self.name} returned error code {st}")
        return out


class GeneratedLibrary:
    """The compiled model of one robot: generated CasADi functions plus the C++ core and step.

    Parameters
    ----------
    robot : hierbal_cli.model.RobotModel
    gen_dir : folder with ``manifest.json`` (default: the model's workspace, see
        :func:`hierbal_cli.model.resources.workspace`)
    lib_path : the shared library (default: ``libhierbal_<model>.so`` of the workspace's build)
    ws : a :class:`~hierbal_cli.model.resources.Workspace` (default ``workspace(robot)``)

    Everything is checked before the library's first call (see the module docstring); a
    refusal is a :class:`LibraryError` naming the command that rebuilds the library.
    """

    def __init__(
        self,
        robot,
        gen_dir: Path | str | None = None,
        lib_path: Path | str | None = None,
        ws: Workspace | None = None,
    ):
        self.robot = robot_model(robot, LibraryError)
        gen_dir = None if gen_dir is None else path_like(gen_dir, "gen_dir", LibraryError)
        lib_path = None if lib_path is None else path_like(lib_path, "lib_path", LibraryError)
        if ws is not None:
            instance(ws, Workspace, "ws", LibraryError, "use hierbal_cli.model.workspace(robot)")
        ws = ws if ws is not None else workspace(robot)
        self.gen_dir = Path(gen_dir) if gen_dir else ws.generated
        self.lib_path = Path(lib_path) if lib_path else ws.library
        self._fix = f"run `hierbal codegen --model {robot.config.rebuild_arg}`"
        with reading_folders((self.gen_dir, "generated-sources"), (self.lib_path.parent, "build")):
            self.manifest = self._checked_manifest()  # a codegen in progress is waited for
            self._check_file()
            try:
                self._lib = ctypes.CDLL(str(self.lib_path))
            except OSError as exc:
                raise LibraryError(
                    f"cannot load {self.lib_path} ({str(exc).splitlines()[0]}): {self._fix}"
                ) from None
        self._check_loaded()
        self._bind()
        log.info(
            "loaded %s (hash %s; manifest, stamp, digest and the library's own hash agree)",
            self.lib_path,
            self.manifest["hash"][:12],
        )
        m = self.manifest
        self.contract = Contract(m)
        self._configuration = ConfigurationCheck(self.contract, robot.nq)
        self.layouts = m["layouts"]
        self.out_size = self.layouts["core"]["size"]
        self.params_default = np.array(m["params_default"], dtype=float)
        self.passive_joints = np.flatnonzero(np.array(m["passive_joints"], dtype=bool))
        self._ctx = self._alloc()
        if not self._ctx:
            raise LibraryError("the library could not allocate its workspace")
        self.functions = {}
        for f in m["functions"]:
            self.functions[f["name"][len(robot.name) + 1 :]] = CasadiFunction(self._lib, f["name"])
        nv = robot.nv
        self._lock = threading.Lock()  # self._ctx, self._q and the hierarchy's outputs
        self._q = np.zeros(robot.nq)
        n_levels = max(len(h.levels) for h in self.contract.structure.hierarchies)
        self._hier_names = (*(f"N{k + 2}" for k in range(n_levels)), "Z", "Jbar", "Lambda")
        self._hier_out = {k: np.zeros((nv, nv), order="F") for k in self._hier_names}
        self._p_q = _ptr(self._q)
        self._p_hier = {k: _ptr(a) for k, a in self._hier_out.items()}

    # -------------------------------------------------------------- checks before the first call

    def _checked_manifest(self) -> dict:
        """The manifest, read and checked against the model (name, dimensions, content hash)."""
        robot, name, fix = self.robot, self.robot.name, self._fix
        mpath = self.gen_dir / "manifest.json"
        manifest = load_manifest(mpath, fix)
        if manifest["model"] != name:
            raise LibraryError(f"{mpath} is for model {manifest['model']!r}, not {name!r}: {fix}")
        if (manifest["nq"], manifest["nv"]) != (robot.nq, robot.nv):
            raise LibraryError(
                f"library for {name!r} was built for nq={manifest['nq']}, nv={manifest['nv']} but "
                f"the model has nq={robot.nq}, nv={robot.nv}: {fix}"
            )
        if manifest["model_hash"] != robot.content_hash():
            raise LibraryError(
                f"generated code for {name!r} is stale (the URDF or the model TOML changed since it was "
                f"generated): {fix}"
            )
        check_manifest_values(manifest, robot, mpath, fix)
        return manifest

    def _check_file(self) -> None:
        """The library file is the one its build stamp describes, built from this manifest (its
        SHA-256 is in the stamp too)."""
        fix = self._fix
        problem = file_problem(self.lib_path)
        if problem == "does not exist":
            raise LibraryError(f"library {self.lib_path} not built: {fix}")
        if problem:
            raise LibraryError(f"library {self.lib_path} {problem}: remove it, then {fix}")
        stamp = read_stamp(self.lib_path.parent / STAMP)
        if stamp is None:
            raise LibraryError(
                f"the build stamp beside {self.lib_path} is missing or corrupt: {fix}"
            )
        if stamp["hash"] != self.manifest["hash"]:
            raise LibraryError(f"library {self.lib_path} was built from other sources: {fix}")
        if stamp["sha256"] != file_sha256(self.lib_path):
            raise LibraryError(
                f"library {self.lib_path} is corrupt or was replaced since it was built: {fix}"
            )
        if stamp.get("library") != self.lib_path.name:
            raise LibraryError(
                f"the build stamp beside {self.lib_path} describes another file: {fix}"
            )
        if stamp["native"] and stamp["cpu"] != cpu_signature():
            raise LibraryError(
                f"library {self.lib_path} was built with --native for another CPU: {fix} on this "
                "machine"
            )
        mpath = self.gen_dir / "manifest.json"
        if stamp.get("manifest_sha256") != file_sha256(
            mpath
        ):  # every deeper field is then codegen's own
            raise LibraryError(f"{mpath} was changed since the library was built from it: {fix}")

    def _sym(self, suffix: str, restype, argtypes):
        try:
            f = getattr(self._lib, f"{self.robot.name}_{suffix}")
        except AttributeError:
            raise LibraryError(
                f"library {self.lib_path} lacks {self.robot.name}_{suffix}: {self._fix}"
            ) from None
        f.restype, f.argtypes = restype, argtypes
        return f

    def _check_loaded(self) -> None:
        """The loaded library reports the manifest's casadi_int width, dimensions, hash and sizes."""
        robot, m, fix, sym = self.robot, self.manifest, self._fix, self._sym
        mpath = self.gen_dir / "manifest.json"
        if (
            sym("hb_casadi_int_size", ctypes.c_int, [])() != ctypes.sizeof(_CASADI_INT)
            or m["casadi_int_size"] != 8
        ):
            raise LibraryError(f"library {self.lib_path} uses another casadi_int width: {fix}")
        if (sym("hb_nq", ctypes.c_int, [])(), sym("hb_nv", ctypes.c_int, [])()) != (
            robot.nq,
            robot.nv,
        ):
            raise LibraryError(f"library {self.lib_path} was compiled for other dimensions: {fix}")
        lib_hash = sym("hb_hash", ctypes.c_char_p, [])()
        if lib_hash is None or lib_hash.decode("ascii", "replace") != m["hash"]:
            raise LibraryError(f"library {self.lib_path} does not match {mpath}: {fix}")
        size_f = sym("hb_layout_size", ctypes.c_int, [ctypes.c_int])
        for i, lay in enumerate(("ref", "params", "core", "step")):
            if size_f(i) != m["layouts"][lay]["size"]:
                raise LibraryError(f"{mpath} disagrees with the library on the {lay} buffer: {fix}")

    def _bind(self) -> None:
        """Declare the argument and result types of the hierbal API (CasADi functions: their own)."""
        sym, vp = self._sym, ctypes.c_void_p
        self._alloc = sym("hb_alloc", vp, [])
        self._free = sym("hb_free", None, [vp])
        self._set_variant = sym("hb_set_variant", ctypes.c_int, [vp, ctypes.c_int])
        self._set_params = sym("hb_set_params", ctypes.c_int, [vp, vp])
        self._check_params = sym(
            "hb_check_params", ctypes.c_int, [vp, ctypes.POINTER(ctypes.c_int)]
        )
        self._reset = sym("hb_reset", None, [vp])
        self._step = sym("hb_step", ctypes.c_int, [vp] * 5)
        self._hier = sym(
            "hb_hierarchy", ctypes.c_int, [vp, _DP, ctypes.c_int, ctypes.POINTER(_DP)] + [_DP] * 3
        )
        self._core = sym(
            "hb_controller_core",
            ctypes.c_int,
            [vp] * 5 + [ctypes.c_int, vp, ctypes.POINTER(ctypes.c_int)],
        )
        self._refs_at = sym("hb_references_at", ctypes.c_int, [vp, _DP, _DP])

    def __del__(self):
        ctx = getattr(self, "_ctx", None)
        if ctx:
            self._free(ctx)
            self._ctx = None

    # -------------------------------------------------------------- the contract

    def variant_index(self, variant: str) -> int:
        """The library's index of the hierarchy called ``variant`` (``int-over-com`` or its C
        spelling ``int_over_com``)."""
        return self.hierarchy_of(variant).index

    def hierarchy_of(self, variant: str):
        """The declared hierarchy called ``variant`` (see :meth:`variant_index`)."""
        st = self.contract.structure
        try:
            return st.hierarchy(variant) if isinstance(variant, str) else st.hierarchy("")
        except KeyError:
            raise ControllerError(
                f"unknown hierarchy {shown(variant)}: this model declares {', '.join(st.hierarchy_names)}"
            ) from None

    def core_status_message(self, st: int) -> str:
        msgs = self.contract.core_messages
        return msgs[st] if 0 <= st < len(msgs) else f"core error {st}"

    # -------------------------------------------------------------- model terms (CasADi API)

    def _q_of(self, q) -> np.ndarray:
        return self._configuration(q)

    def _v_of(self, v) -> np.ndarray:
        v = checked(v, (self.robot.nv,), "v")
        if not np.isfinite(v).all():
            reason = self.contract.bad_input_messages[self.contract.bad_input.index("v_nonfinite")]
            raise ControllerError(f"v refused: {reason} (give a finite v)")
        return v

    def mass_matrix(self, q) -> np.ndarray:
        """M(q) (nv, nv) of eq. (1), armature included (a new array)."""
        return self.functions["mass_matrix"].call_flat(self._q_of(q))[0]

    def gravity(self, q) -> np.ndarray:
        """g(q) (nv,) of eq. (1) (a new array)."""
        return self.functions["gravity"].call_flat(self._q_of(q))[0].reshape(-1)

    def nonlinear_effects(self, q, v) -> np.ndarray:
        """h(q, v) (nv,) of eq. (1): Coriolis, centrifugal and gravity terms (a new array)."""
        return (
            self.functions["nonlinear_effects"]
            .call_flat(self._q_of(q), self._v_of(v))[0]
            .reshape(-1)
        )

    def frames(self, q) -> tuple[np.ndarray, np.ndarray]:
        """World positions (3, frames) and rotations (3, 3 frames) of the operational frames, in
        the structure's order (contacts', then tasks'; new arrays)."""
        p, R = self.functions["frames"].call_flat(self._q_of(q))
        return p, R

    def com(self, q) -> tuple[np.ndarray, np.ndarray]:
        """The CoM (3,) and its Jacobian (3, nv) (new arrays)."""
        x, J = self.functions["com"].call_flat(self._q_of(q))
        return x.reshape(-1), J

    def task_jacobians(self, q):
        """(J_bal (contact rows, nv), J_t (task rows, nv)) of eqs. (2), (10), LOCAL_WORLD_ALIGNED,
        in the structure's order (new arrays)."""
        return tuple(self.functions["task_jacobians"].call_flat(self._q_of(q)))

    # -------------------------------------------------------------- hierarchy (C++ core)

    def hierarchy(self, q, variant: str = "int-over-com", which=None) -> dict[str, np.ndarray]:
        """Explicit ``N_2..N_r`` (eq. 3, one per level below the contacts), stacked ``Z``
        (eq. 22), stacked ``Jbar`` (eqs. 23–24) and ``Lambda = Jbar⁻ᵀ M Jbar⁻¹`` (eq. 8) of a
        projected hierarchy; ``which`` a list of those names (default: all).

        Returns a dict of new (nv, nv) arrays. A ``q`` the step would refuse raises
        :class:`LibraryError` (the library's own check).
        """
        h = self.hierarchy_of(variant)
        if not h.projected:
            raise ControllerError(
                f"{h.name} is not projected (Sec. II-F): it has no hierarchy of projectors"
            )
        names = (*(f"N{k + 2}" for k in range(len(h.levels))), "Z", "Jbar", "Lambda")
        if which is None:
            which = names
        if (
            isinstance(which, str)
            or not isinstance(which, (tuple, list))
            or not set(which) <= set(names)
        ):
            raise ControllerError(f"which must be a list of {', '.join(names)}, got {shown(which)}")
        q = checked(q, self._q.shape, "q")
        null = _DP()  # a NULL entry: that output is not computed
        N = (_DP * len(h.levels))(*(self._p_hier[k] if k in which else null for k in names[:-3]))
        rest = [self._p_hier[k] if k in which else None for k in ("Z", "Jbar", "Lambda")]
        with self._lock:
            self._q[:] = q
            st = self._hier(self._ctx, self._p_q, h.index, N, *rest)
            out = {k: self._hier_out[k].copy(order="F") for k in which}
        if st != 0:
            raise LibraryError(self.core_status_message(st))
        return out

    def references_at(self, q) -> np.ndarray:
        """The reference buffer (layout ``ref``) of the pose at ``q`` with zero velocities."""
        q = checked(q, self._q.shape, "q")
        ref = np.zeros(self.layouts["ref"]["size"])
        with self._lock:
            self._q[:] = q
            st = self._refs_at(self._ctx, self._p_q, _ptr(ref))
        if st != 0:
            raise ControllerError(f"q refused: {self.contract.bad_input_messages[st]}")
        return ref

    def check_params(self, params) -> tuple[int, str | None]:
        """The library's own verdict on a params vector (``<m>_hb_check_params``): (0 or the code
        of the contract's ``params_refusals``, the field refused or None). The Python check of the
        same (:func:`hierbal_cli.runtime.params.params_refusal`) gives the same answer."""
        p = np.ascontiguousarray(checked(params, (self.layouts["params"]["size"],), "params"))
        field = ctypes.c_int(-1)
        code = int(self._check_params(p.ctypes.data, ctypes.byref(field)))
        names = [f.name for f in self.contract.param_fields]
        return code, names[field.value] if 0 <= field.value < len(names) else None

    def workspace(self) -> CoreWorkspace:
        """A private workspace (C context and buffers) for the controller core: one per
        :class:`~hierbal_cli.control.Controller`, so that controllers sharing this library
        never see each other's outputs. Not locked itself: its owner (the controller) serialises
        the calls."""
        return CoreWorkspace(self)

    def step_context(self, variant: str, params: np.ndarray | None = None) -> StepContext:
        """A context of the whole embedded step (``<m>_hb_step``) for one hierarchy."""
        return StepContext(self, variant, params)
