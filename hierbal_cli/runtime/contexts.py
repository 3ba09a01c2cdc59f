"""The C contexts of one library's users: the controller core alone (the Python QP backends) and
the whole embedded step. Each owns its context and buffers: none is shared."""

from __future__ import annotations

import ctypes

import numpy as np

from ..arguments import shown
from ..errors import ControllerError, LibraryError
from .checks import checked
from .params import params_refusal


class CoreWorkspace:
    """C context and buffers of one user of the controller core (the Python QP backends)."""

    def __init__(self, lib):  # lib: a GeneratedLibrary
        self._lib = lib
        self._core, self._free = lib._core, lib._free
        self._ctx = lib._alloc()
        if not self._ctx:
            raise LibraryError("the core could not allocate its workspace")
        lay = lib.layouts
        self.ref_size, self.params_size = lay["ref"]["size"], lay["params"]["size"]
        self.q = np.zeros(lib.robot.nq)
        self.v = np.zeros(lib.robot.nv)
        self.out = np.zeros(lay["core"]["size"])
        self._bad = ctypes.c_int(0)
        self._p_bad = ctypes.byref(self._bad)
        self._p_q, self._p_v, self._p_out = (
            self.q.ctypes.data,
            self.v.ctypes.data,
            self.out.ctypes.data,
        )

    def __del__(self):
        ctx = getattr(self, "_ctx", None)
        if ctx:
            self._free(ctx)
            self._ctx = None

    def controller_core(self, q, v, ref, params, variant: int) -> tuple[int, np.ndarray]:
        """Checked call: shapes of q, v, ref, params and the variant. Returns (core code, out)."""
        names = self._lib.contract.structure.hierarchy_names
        if variant not in range(len(names)):
            raise ControllerError(
                f"core variant {variant} unknown: "
                + ", ".join(f"{i} {n}" for i, n in enumerate(names))
            )
        ref = np.ascontiguousarray(checked(ref, (self.ref_size,), "ref"))
        params = np.ascontiguousarray(checked(params, (self.params_size,), "params"))
        st, _ = self.core_raw(
            checked(q, self.q.shape, "q"),
            checked(v, self.v.shape, "v"),
            ref.ctypes.data,
            params.ctypes.data,
            variant,
        )
        return st, self.out

    def core_raw(self, q, v, p_ref: int, p_params: int, variant: int) -> tuple[int, int]:
        """The hot path: ``q``, ``v`` already of the right shapes, ``p_ref``/``p_params`` addresses of
        live float64 buffers of the manifest sizes (the caller keeps them alive). Returns (core
        code, bad-input reason); the outputs are in :attr:`out`."""
        self.q[:] = q
        self.v[:] = v
        st = self._core(
            self._ctx, self._p_q, self._p_v, p_ref, p_params, variant, self._p_out, self._p_bad
        )
        return st, self._bad.value


class StepContext:
    """One context of the embedded step: variant, parameters, DAQP workspaces, the held torque.

    :meth:`step_raw` is one ctypes call; the outputs (layout ``step``) are in :attr:`out`.
    """

    def __init__(self, lib, variant: str, params: np.ndarray | None = None):
        self._lib = lib
        self._free = lib._free
        self._step = lib._step
        self._ctx = lib._alloc()
        if not self._ctx:
            raise LibraryError("the library could not allocate a step context")
        if lib._set_variant(self._ctx, lib.variant_index(variant)) != 0:
            raise ControllerError(f"the library refused variant {shown(variant)}")
        self.out = np.zeros(lib.layouts["step"]["size"])
        self.q = np.zeros(lib.robot.nq)
        self.v = np.zeros(lib.robot.nv)
        self._p_q, self._p_v, self._p_out = (
            self.q.ctypes.data,
            self.v.ctypes.data,
            self.out.ctypes.data,
        )
        if params is not None:
            self.set_params(params)

    def __del__(self):
        ctx = getattr(self, "_ctx", None)
        if ctx:
            self._free(ctx)
            self._ctx = None

    def set_params(self, params: np.ndarray) -> None:
        """Hand a params vector to the step; a refused one (:func:`~.params.params_refusal`, the
        library's own checks) raises :class:`ControllerError` naming the value and its range, and
        changes nothing."""
        p = np.ascontiguousarray(checked(params, (self._lib.layouts["params"]["size"],), "params"))
        why = params_refusal(self._lib.contract, p)
        if why is not None:
            raise ControllerError(why.message)
        code = self._lib._set_params(self._ctx, p.ctypes.data)
        if code != 0:  # pragma: no cover - the checks above are the library's
            names = self._lib.contract.params_refusal_messages
            raise ControllerError(
                f"the library refused the parameters ({names[code] if 0 < code < len(names) else code})"
                f": check them with GeneratedLibrary.check_params"
            )

    def reset(self) -> None:
        self._lib._reset(self._ctx)

    def step_raw(self, q, v, p_ref: int) -> int:
        """One step at ``(q, v)`` (shapes checked by the caller) with the live reference buffer at
        address ``p_ref``; returns the status code."""
        self.q[:] = q
        self.v[:] = v
        return self._step(self._ctx, self._p_q, self._p_v, p_ref, self._p_out)
