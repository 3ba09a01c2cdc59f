"""One set of parameter ranges: the library's ``<m>_hb_check_params`` (behind ``hb_set_params``
and the core), the Python check of the controller and the model TOML's schema refuse the same
values, for the same reason and the same field.

The table of values: each end of every field's range, a little inside and a little outside, NaN
and both infinities, in the first, the last and a seeded random entry of the field, then seeded
random vectors with several entries replaced and the relations of a whole vector (a sole's CoP
min < max, f_min below f_max, the f_min adding up to at most the weight, each hierarchy's
soft-constraint weights increasing along its relax order and above every Q)."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import tomllib

from hierbal_cli.base.contract import CONSTANTS, PARAM_RANGES, params_fields
from hierbal_cli.control import Controller
from hierbal_cli.errors import ConfigError, ControllerError
from hierbal_cli.model import SCHEMA, models_dir, parse_config
from hierbal_cli.model.feasibility import check_feasible
from hierbal_cli.model.spec import walk
from hierbal_cli.runtime.params import params_refusal

SEED = 20261215
TALOS_TEXT = (models_dir() / "talos.toml").read_text()


def _near(x: float) -> float:
    return 1e-9 * max(1.0, abs(x))


def _values(r) -> list[float]:
    """Each end of the range, a little inside and outside, NaN and both infinities."""
    return [
        r.lo - _near(r.lo),
        r.lo,
        r.lo + _near(r.lo),
        r.hi - _near(r.hi),
        r.hi,
        r.hi + _near(r.hi),
        math.nan,
        math.inf,
        -math.inf,
        -1e300,
        1e300,
    ]


def _cases(lib) -> list[tuple[str, int, float]]:
    rng = np.random.default_rng(SEED)
    off = lib.contract.offsets["params"]
    out = []
    for field, r in lib.contract.param_ranges.items():
        _, n = off[field]
        for i in sorted({0, n - 1, int(rng.integers(n))}):
            out += [(field, i, x) for x in _values(r)]
    return out


def _vector(lib, field: str, i: int, x: float) -> np.ndarray:
    p = lib.params_default.copy()
    p[lib.contract.offsets["params"][field][0] + i] = x
    return p


def _python(lib, p) -> tuple[int, str | None]:
    why = params_refusal(lib.contract, p)
    return (0, None) if why is None else (why.code, why.field)


def test_the_contract_ranges_are_the_manifest_s(lib):
    """Python reads the ranges from the manifest: the contract's, field for field in the layout's
    order."""
    off = lib.contract.offsets["params"]
    robot = lib.robot
    assert list(lib.contract.param_ranges) == sorted(off, key=lambda f: off[f][0])
    assert lib.contract.param_ranges == {
        f.name: PARAM_RANGES[f.kind] for f in params_fields(robot.structure, robot.n)
    }
    assert _python(lib, lib.params_default) == lib.check_params(lib.params_default) == (0, None)


def test_c_and_python_refuse_the_same_single_values(lib):
    reasons = lib.contract.params_refusals
    seen = set()
    for field, i, x in _cases(lib):
        p = _vector(lib, field, i, x)
        c, py = lib.check_params(p), _python(lib, p)
        assert c == py, f"{field}[{i}] = {x}: C {c}, Python {py}"
        seen.add(reasons[c[0]])
        r = lib.contract.param_ranges[field]
        if not r.contains(x):  # a value out of its range is always refused for that field
            assert c == (reasons.index("nonfinite" if not math.isfinite(x) else "range"), field), (
                field,
                x,
            )
    assert {"none", "nonfinite", "range", "cop_interval", "f_bounds", "relax_weights"} <= seen, seen


def test_c_and_python_agree_on_random_vectors_and_the_cross_checks(lib):
    """Seeded vectors with one to five entries replaced by values of every field's table, and the
    cross-checks: the same code and field."""
    rng = np.random.default_rng(SEED + 1)
    cases = _cases(lib)
    off = lib.contract.offsets["params"]
    vectors = []
    for _ in range(400):
        p = lib.params_default.copy()
        for k in rng.choice(len(cases), size=int(rng.integers(1, 6)), replace=False):
            field, i, x = cases[k]
            p[off[field][0] + i] = x
        vectors.append(p)
    d = lib.params_default
    o = {k: v[0] for k, v in off.items()}
    fmax = lib.robot.mass * CONSTANTS["gravity"] - d[o["sole_r_f_min"]]  # the largest sole_l f_min
    nt = lib.robot.structure.n_tasks
    for edit in (
        {o["sole_l_cop_x"]: d[o["sole_l_cop_x"] + 1], o["sole_l_cop_x"] + 1: d[o["sole_l_cop_x"]]},
        {o["sole_r_cop_y"] + 1: d[o["sole_r_cop_y"]]},
        {o["sole_l_f_min"]: fmax},
        {o["sole_l_f_min"]: fmax * (1 + 1e-12)},
        {o["sole_l_f_min"]: np.nextafter(fmax, np.inf)},
        {o["sole_r_f_max"]: d[o["sole_r_f_min"]]},
        {
            o["relax_w"] + 1: d[o["relax_w"]]
        },  # int-over-com: com's weight tied with the interaction's
        {o["relax_w"] + nt + 2: 1.0},  # com-over-int: the posture's weight at the largest Q
        {o["relax_w"] + 2 * nt + 2: 1.0 + 1e-12},
        {o["sole_l_Q"] + 3: 1e4},
        {o["sole_l_Q"] + 3: 1e4 - 1e-6},
    ):
        p = d.copy()
        for k, x in edit.items():
            p[k] = x
        vectors.append(p)
    codes = set()
    for p in vectors:
        c, py = lib.check_params(p), _python(lib, p)
        assert c == py, f"C {c}, Python {py}"
        codes.add(c[0])
    assert len(codes) >= 6, codes


def test_the_step_and_the_core_refuse_what_the_checks_refuse(lib):
    """A refused vector: ``StepContext.set_params`` raises naming the field and its range and
    changes nothing, the core answers bad input (reason ``params``) with a zeroed block; an
    accepted one is taken and the core's answer is finite (singular for a cond_min near 1)."""
    ctx, ws = lib.step_context("int-over-com"), lib.workspace()
    q, v = lib.robot.q0, np.zeros(lib.robot.nv)
    ref = lib.references_at(q)
    bad_params = lib.contract.bad_input.index("params")
    core_codes = [c["name"] for c in lib.manifest["contract"]["core_codes"]]
    for field, i, x in _cases(lib)[::3]:
        p = _vector(lib, field, i, x)
        why = params_refusal(lib.contract, p)
        ws.out[:] = np.nan
        st, bad = ws.core_raw(q, v, ref.ctypes.data, p.ctypes.data, 0)
        if why is None:
            ctx.set_params(p)
            assert (
                bad == 0 and st in (0, core_codes.index("singular")) and np.isfinite(ws.out).all()
            ), (field, x)
            continue
        with pytest.raises(ControllerError) as exc:
            ctx.set_params(p)
        msg = str(exc.value)
        assert why.field in msg and "\n" not in msg, msg
        if why.reason in ("nonfinite", "range"):
            assert why.field == field
            assert lib.contract.param_ranges[field].text in msg, msg
        assert st == core_codes.index("bad_input") and bad == bad_params
        assert not ws.out.any(), (field, x)


def test_set_gains_raises_naming_the_value_and_its_range(robot, lib):
    ctrl = Controller(robot, "int-over-com", lib=lib)
    before = ctrl.params.copy()
    ranges = lib.contract.param_ranges
    for gains, field in (
        ({"interaction": {"K": [-1.0, 600, 600]}}, "interaction_K"),
        ({"interaction": {"B": [np.nan, 3, 3]}}, "interaction_B"),
        ({"interaction": {"e_max": 11.0}}, "interaction_e_max"),
        ({"posture": {"K": 2e6}}, "posture_K"),
        ({"posture": {"K": 0.0}}, "posture_K"),
        ({"com": {"L": 1e7}}, "com_L"),
    ):
        with pytest.raises(ControllerError) as exc:
            ctrl.set_gains(gains)
        msg = str(exc.value)
        assert f"{field}[" in msg and ranges[field].text in msg and "\n" not in msg, msg
        np.testing.assert_array_equal(ctrl.params, before)
    with pytest.raises(ControllerError, match="cond_min"):
        Controller(robot, "int-over-com", lib=lib, cond_min=1.5)
    ctrl.set_gains({"interaction": {"K": 1e6}, "posture": {"K": 1e6}})  # the closed end


def _toml_targets(robot) -> list[tuple[str, tuple, int | None, int | None]]:
    """Every params field that comes from the TOML: (field, where it is in the parsed document,
    the entry of its list there (None: one value for all), the params entry it gives (None:
    all)). A hierarchy's weights are in its relax order, the params' row by task: the TOML's third
    int-over-com weight (com) is the params' com entry of row 0."""
    st = robot.structure
    out = []
    for f in params_fields(st, robot.n):
        parts = f.toml.split(".")
        if parts[0] == "tasks":
            out.append((f.name, ("tasks", st.task_index(parts[1]), parts[2]), None, None))
        elif parts[0] == "contacts":
            i = [c.name for c in st.contacts].index(parts[1])
            entry = {"cop_x": 0, "cop_y": 1}.get(parts[2])
            out.append((f.name, ("contacts", i, parts[2]), entry, entry))
        elif parts[0] == "hierarchies":
            out.append(
                (f.name, ("hierarchies", "int-over-com", "relax_weights"), 2, st.task_index("com"))
            )
    return out


def test_the_toml_schema_refuses_the_same_values(lib):
    """The schema of the model TOML (the walk of a parsed document) refuses a value exactly when
    the parameter checks refuse it for its range (for a CoP interval: or for min < max)."""
    reasons = lib.contract.params_refusals
    off = lib.contract.offsets["params"]
    targets = _toml_targets(lib.robot)
    assert {t[0] for t in targets} == {
        f.name for f in params_fields(lib.robot.structure, lib.robot.n) if f.toml
    }
    for field, where, entry, p_entry in targets:
        for x in _values(lib.contract.param_ranges[field]):
            doc = tomllib.loads(TALOS_TEXT)
            table = doc
            for part in where[:-1]:
                table = table[part]
            key = where[-1]
            if entry is None:
                table[key] = x
            else:
                table[key] = list(table[key])
                table[key][entry] = x
            o, n = off[field]
            p = lib.params_default.copy()
            if p_entry is None:
                p[o : o + n] = x
            else:
                p[o + p_entry] = x
            code, _ = lib.check_params(p)
            cop = field.endswith(("_cop_x", "_cop_y"))
            refused = reasons[code] in (
                ("nonfinite", "range", "cop_interval") if cop else ("nonfinite", "range")
            )
            try:
                walk(doc, SCHEMA, Path("talos.toml"))
                toml_refused = False
            except ConfigError as exc:
                toml_refused = True
                assert f"] {key}" in str(exc), str(exc)
            assert toml_refused == refused, (
                f"{field} = {x}: TOML {toml_refused}, params {reasons[code]}"
            )


@pytest.mark.parametrize(
    "line,new",
    [
        ("mu = 0.4\n", "mu = nan\n"),
        ("f_min = 50.0 ", "f_min = inf "),
        ("K = 10.0 ", "K = -inf "),
        ("e_max = 0.15 ", "e_max = 10.000001 "),
    ],
)
def test_the_toml_loader_refuses_nan_inf_and_out_of_range_text(tmp_path, line, new):
    assert line in TALOS_TEXT
    path = tmp_path / "talos.toml"
    path.write_text(TALOS_TEXT.replace(line, new, 1))
    with pytest.raises(ConfigError, match="must be"):
        parse_config(path)


def test_the_toml_loader_and_the_checks_agree_on_the_cross_checks(robot, lib, tmp_path):
    """The f_min against the weight (the loader's feasibility check), and soft-constraint weights
    that are tied or below Q (the schema's hierarchy check)."""
    off = lib.contract.offsets["params"]
    fmax = robot.mass * CONSTANTS["gravity"] - robot.structure.contacts[1].f_min
    cfg = robot.config
    for f_min, refused in ((fmax, False), (np.nextafter(fmax, np.inf), True), (fmax * 1.01, True)):
        p = lib.params_default.copy()
        p[off["sole_l_f_min"][0]] = f_min
        assert (
            (lib.check_params(p)[0] != 0)
            == refused
            == (params_refusal(lib.contract, p) is not None)
        )
        st = cfg.structure
        contacts = (replace(st.contacts[0], f_min=float(f_min)), *st.contacts[1:])
        cfg2 = replace(cfg, structure=replace(st, contacts=contacts))
        if refused:
            with pytest.raises(ConfigError, match="f_min adds up to"):
                check_feasible(robot.model, robot.q0, robot.frame_ids, cfg2)
        else:
            check_feasible(robot.model, robot.q0, robot.frame_ids, cfg2)
    o = off["relax_w"][0]
    for toml_w, params_w in (
        ([1e4, 1e4, 1e8], [1e4, 1e8, 1e4]),
        ([0.5, 1e6, 1e8], [1e6, 1e8, 0.5]),
    ):
        p = lib.params_default.copy()
        p[o : o + 3] = params_w  # row 0 (int-over-com) by task: interaction, com, posture
        assert lib.check_params(p) == (
            lib.contract.params_refusals.index("relax_weights"),
            "relax_w",
        )
        path = tmp_path / "talos.toml"
        path.write_text(
            TALOS_TEXT.replace(
                "relax_weights = [1e4, 1e6, 1e8]",
                f"relax_weights = [{', '.join(repr(w) for w in toml_w)}]",
                1,
            )
        )
        with pytest.raises(ConfigError, match="relax_weights"):
            parse_config(path)


def test_a_context_of_another_model_is_refused(lib):
    """A Romeo context handed to Talos's functions (when Romeo's library is built): refused by its
    mark, never used."""
    from hierbal_cli.errors import LibraryError
    from hierbal_cli.model import load_model, workspace
    from hierbal_cli.runtime import GeneratedLibrary

    romeo = load_model("romeo")
    try:
        other = GeneratedLibrary(romeo, ws=workspace(romeo))
    except LibraryError:
        pytest.skip("romeo's library is not built (hierbal codegen --model romeo)")
    ctx = other._alloc()
    try:
        q, v = lib.robot.q0.copy(), np.zeros(lib.robot.nv)
        ref, out = lib.references_at(q), np.zeros(lib.layouts["step"]["size"])
        status = lib._step(ctx, q.ctypes.data, v.ctypes.data, ref.ctypes.data, out.ctypes.data)
        assert status == lib.contract.status_codes["bad_input"] and not out.any()
        assert lib._set_params(
            ctx, lib.params_default.ctypes.data
        ) == lib.contract.params_refusals.index("null_pointer")
        assert lib._set_variant(ctx, 0) == 1
    finally:
        other._free(ctx)


def _random_accepted(lib, rng) -> np.ndarray:
    """The default params vector with one to four fields drawn across their whole range
    (log-uniform over the decades of a positive range), made to pass the relations."""
    p = lib.params_default.copy()
    off = lib.contract.offsets["params"]
    st = lib.robot.structure
    fields = list(lib.contract.param_ranges)
    drawn = set(rng.choice(fields, size=int(rng.integers(1, 5)), replace=False).tolist())
    for field, r in lib.contract.param_ranges.items():
        if field not in drawn:
            continue
        o, n = off[field]
        if r.lo >= 0 and r.hi > 10 * max(r.lo, 1e-6):
            lo = max(r.lo, 1e-6)
            x = 10 ** rng.uniform(np.log10(lo), np.log10(r.hi), n)
        else:
            x = rng.uniform(r.lo, r.hi, n)
        p[o : o + n] = np.clip(x, np.nextafter(r.lo, np.inf) if r.lo_open else r.lo, r.hi)
    weight = lib.robot.mass * CONSTANTS["gravity"]
    for c in st.contacts:
        for ax in ("cop_x", "cop_y"):
            if f"{c.name}_{ax}" in off:
                o, _ = off[f"{c.name}_{ax}"]
                p[o : o + 2] = np.sort(p[o : o + 2])
                if p[o] == p[o + 1]:  # pragma: no cover - a draw of probability zero
                    p[o + 1] = np.nextafter(p[o], np.inf)
        of, ox = off[f"{c.name}_f_min"][0], off[f"{c.name}_f_max"][0]
        if f"{c.name}_f_min" in drawn or f"{c.name}_f_max" in drawn:
            p[ox] = max(p[ox], 1.0)
            p[of] = rng.uniform(0.0, min(p[ox], weight / st.n_contacts)) * (1 - 1e-9)
    q_max = max(p[off[f"{c.name}_Q"][0] : sum(off[f"{c.name}_Q"])].max() for c in st.contacts)
    o, _ = off["relax_w"]
    if "relax_w" in drawn or any(f"{c.name}_Q" in drawn for c in st.contacts):
        for h in st.hierarchies:
            w = np.sort(q_max * 10 ** rng.uniform(0.1, np.log10(1e12 / q_max), len(h.relax_order)))
            for t, x in zip(h.relax_order, w):
                p[o + h.index * st.n_tasks + st.task_index(t)] = x
    return p


def test_accepted_parameters_never_give_a_nan(lib):
    """Seeded vectors across every field's range that the checks accept: the step's torque and
    its whole output, and the core's block, are finite at the stance and at states moved from it
    (whatever the status)."""
    rng = np.random.default_rng(SEED + 2)
    q0, nv = lib.robot.q0, lib.robot.nv
    ws = lib.workspace()
    statuses = set()
    names = lib.robot.structure.hierarchy_names
    for k in range(80):
        p = _random_accepted(lib, rng)
        assert lib.check_params(p) == (0, None) and params_refusal(lib.contract, p) is None
        ctx = lib.step_context(names[k % len(names)], p)
        ref = lib.references_at(q0)
        for _ in range(3):
            q = q0.copy()
            q[7:] += rng.normal(scale=0.1, size=q.size - 7)
            v = rng.normal(scale=0.5, size=nv)
            st = ctx.step_raw(q, v, ref.ctypes.data)
            statuses.add(lib.contract.statuses[st])
            assert np.isfinite(ctx.out).all(), (k, lib.contract.statuses[st])
            code, bad = ws.core_raw(q, v, ref.ctypes.data, p.ctypes.data, k % len(names))
            assert bad == 0 and np.isfinite(ws.out).all(), (k, code)
    assert len(statuses) >= 3, statuses
