"""The Python API shared: a :class:`GeneratedLibrary` and a :class:`Controller` stepped from several
threads at once give every call its own answer (ctypes releases the GIL during the C call, so
without the locks one thread's inputs or outputs would be overwritten by another's); the model
terms return new arrays, never views of a buffer the next call overwrites; they refuse the ``q``
the step refuses (NaN, out of range, a zero or non-unit base quaternion) with a ``HierbalError``
and normalise a nearly unit quaternion as the step does."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from hierbal_cli.errors import ControllerError, HierbalError

N_THREADS = 4


def _run_threads(target, n: int = N_THREADS) -> None:
    """``target(i)`` in ``n`` threads started together; the first exception of any is raised."""
    barrier = threading.Barrier(n)
    errors: list[BaseException] = []

    def run(i):
        try:
            barrier.wait()
            target(i)
        except BaseException as exc:  # re-raised in the main thread
            errors.append(exc)

    threads = [threading.Thread(target=run, args=(i,)) for i in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if errors:
        raise errors[0]


def _terms(lib, q, v):
    """Every model term at (q, v), each as the list of its arrays."""
    p, R = lib.frames(q)
    x, J = lib.com(q)
    return {
        "mass_matrix": [lib.mass_matrix(q)],
        "gravity": [lib.gravity(q)],
        "nonlinear_effects": [lib.nonlinear_effects(q, v)],
        "frames": [p, R],
        "com": [x, J],
        "task_jacobians": list(lib.task_jacobians(q)),
        "hierarchy": list(lib.hierarchy(q, "int-over-com").values()),
    }


def test_model_terms_are_new_arrays(lib, random_states):
    (qa, qb), (va, vb) = random_states[0][:2], random_states[1][:2]
    a = _terms(lib, qa, va)
    kept = {k: [x.copy() for x in xs] for k, xs in a.items()}
    b = _terms(lib, qb, vb)
    for name in a:
        for x, y, x0 in zip(a[name], b[name], kept[name]):
            assert x is not y and not np.shares_memory(x, y), name
            np.testing.assert_array_equal(x, x0, err_msg=f"{name} changed by the next call")
        assert any(not np.array_equal(x, y) for x, y in zip(a[name], b[name])), name
    assert lib.mass_matrix(qa) is not lib.mass_matrix(qa)


def test_the_library_shared_by_threads_gives_each_call_its_own_answer(lib, random_states):
    qs, vs = random_states
    serial = [_terms(lib, q, v) for q, v in zip(qs, vs)]
    rounds = 3

    def worker(i):
        for _ in range(rounds):
            for k in range(i, len(qs), N_THREADS):
                got = _terms(lib, qs[k], vs[k])
                for name, xs in serial[k].items():
                    for x, y in zip(xs, got[name]):
                        np.testing.assert_array_equal(y, x, err_msg=f"{name} of state {k}")

    _run_threads(worker)


@pytest.fixture(scope="module")
def stance_states(robot, lib):
    """Per thread, 150 states around the stance (knees and hips moved differently per thread,
    seeded), with the references held at the stance."""
    rng = np.random.default_rng(7)
    states = []
    for i in range(N_THREADS):
        seq = []
        for k in range(150):
            q = robot.q0.copy()
            q[7:] += 0.02 * (i + 1) * np.sin(0.05 * k + i) + 0.003 * rng.normal(size=robot.n)
            q[2] += 0.002 * i
            seq.append((q, 0.05 * rng.normal(size=robot.nv)))
        states.append(seq)
    return states


def test_a_controller_shared_by_threads_returns_each_step_its_own_answer(robot, lib, stance_states):
    """Each result is that of its own state: the frames and the CoM in it equal the library's at
    that state (they depend on q only), the torque equals a serial run's of the same state to the
    QP's round-off (the warm start differs with the order), the status is the serial run's."""
    from hierbal_cli.control import Controller

    ctrl = Controller(robot, lib=lib)
    refs = ctrl.references_at(robot.q0)
    serial = {}
    for i, seq in enumerate(stance_states):
        ref_ctrl = Controller(robot, lib=lib)
        for k, (q, v) in enumerate(seq):
            r = ref_ctrl.step(q, v, refs)
            serial[i, k] = (r.tau.copy(), r.status)
    statuses = {s for _, s in serial.values()}
    assert "bad_input" not in statuses
    tau_max = ctrl.qp_params.tau_max
    results: dict = {}

    def worker(i):
        for k, (q, v) in enumerate(stance_states[i]):
            results[i, k] = ctrl.step(q, v, refs)

    _run_threads(worker)
    for (i, k), r in results.items():
        q = stance_states[i][k][0]
        p, _ = lib.frames(q)
        np.testing.assert_array_equal(r.p_frames, p, err_msg=f"thread {i} step {k}")
        np.testing.assert_array_equal(r.x_com, lib.com(q)[0], err_msg=f"thread {i} step {k}")
        tau, status = serial[i, k]
        assert r.status == status, (i, k, r.status, r.message)
        assert np.all(np.abs(r.tau - tau) <= 1e-6 * tau_max), (i, k)


def test_gains_and_resets_from_other_threads_never_mix_into_a_step(robot, lib, stance_states):
    """``set_gains`` and ``reset`` between steps of other threads: every step still returns the
    frames of its own state and a finite torque."""
    from hierbal_cli.control import Controller

    ctrl = Controller(robot, lib=lib)
    refs = ctrl.references_at(robot.q0)

    def worker(i):
        for k, (q, v) in enumerate(stance_states[i][:60]):
            if i == 0 and k % 5 == 0:
                ctrl.set_gains({t.name: dict(t.gains) for t in robot.structure.tasks})
            elif i == 1 and k % 7 == 0:
                ctrl.reset()
            else:
                r = ctrl.step(q, v, refs)
                np.testing.assert_array_equal(r.p_frames, lib.frames(q)[0])
                assert np.isfinite(r.tau).all()

    _run_threads(worker)


@pytest.mark.parametrize(
    "how, reason",
    [
        ("nan", "NaN/Inf in the configuration q"),
        ("inf", "NaN/Inf in the configuration q"),
        ("range", "out of range"),
        ("zero_quat", "is zero"),
        ("long_quat", "is not unit"),
        ("huge_quat", "is not unit"),
    ],
)
def test_model_terms_refuse_the_q_the_step_refuses(robot, lib, how, reason):
    q = robot.q0.copy()
    if how == "nan":
        q[9] = np.nan
    elif how == "inf":
        q[0] = np.inf
    elif how == "range":
        q[10] = 1e3
    elif how == "zero_quat":
        q[3:7] = 0.0
    elif how == "long_quat":
        q[3:7] *= 1.01
    else:
        q[3:7] = [3.0, 0.0, 0.0, 0.0]
    v = np.zeros(robot.nv)
    calls = {
        "mass_matrix": lambda: lib.mass_matrix(q),
        "gravity": lambda: lib.gravity(q),
        "nonlinear_effects": lambda: lib.nonlinear_effects(q, v),
        "frames": lambda: lib.frames(q),
        "com": lambda: lib.com(q),
        "task_jacobians": lambda: lib.task_jacobians(q),
    }
    for name, call in calls.items():
        with pytest.raises(ControllerError, match=reason) as info:
            call()
        assert isinstance(info.value, HierbalError)
        assert str(info.value).startswith("q refused: "), name
    with pytest.raises(HierbalError):  # the library's own check, as before
        lib.hierarchy(q)


def test_nonlinear_effects_refuse_a_nonfinite_v(robot, lib):
    v = np.zeros(robot.nv)
    v[4] = np.nan
    with pytest.raises(ControllerError, match="NaN/Inf in the velocity v"):
        lib.nonlinear_effects(robot.q0, v)


def test_a_nearly_unit_quaternion_is_normalised_as_the_step_does(robot, lib, random_states):
    q = random_states[0][3].copy()
    long = q.copy()
    long[3:7] *= 1.0 + 0.5 * lib.contract.constants["quat_norm_tol"]
    before = long.copy()
    unit = long.copy()
    unit[3:7] = long[3:7] / np.linalg.norm(long[3:7])
    np.testing.assert_allclose(lib.mass_matrix(long), lib.mass_matrix(unit), rtol=0, atol=1e-12)
    np.testing.assert_allclose(lib.frames(long)[1], lib.frames(unit)[1], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(long, before)  # the caller's q is not written
