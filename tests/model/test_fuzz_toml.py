"""Seeded fuzzing of the model TOML through the CLI.

Every generated input is a mutation of ``models/talos.toml`` that must be refused: a value of the
wrong type, out of its range, NaN or infinite, a required key deleted, an unknown key or section
added, a bad encoding, a model name that is not a C identifier, a value in range that the robot
rules out (two tasks or a contact and a task on one frame, the world as a frame or a locked
joint, a
URDF path that is only the tail of the wheel's file). For each, ``hierbal codegen`` or
``hierbal simulate -e com-step --duration 0.01`` must exit 2 with exactly one stderr line starting
with ``Error:``, no traceback, and create no file and no folder (the working folder, the per-user
cache and the build root point into a temporary folder; the project's ``generated/`` and
``build/`` are compared before and after). Most inputs run in-process (CliRunner), a few in
subprocesses.

The value types of the mutations come from the schema itself, so a key added to the schema is
fuzzed without touching this file.
"""

from __future__ import annotations

import copy
import hashlib
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
import tomllib
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from toml_text import emit

from hierbal_cli.base.paths import project_root
from hierbal_cli.cli.main import cli
from hierbal_cli.errors import ModelError
from hierbal_cli.model import SCHEMA, is_identifier, load_model, models_dir
from hierbal_cli.model.spec import (
    REQUIRED,
    Boolean,
    Identifier,
    Interval,
    Levels,
    Names,
    Number,
    NumberList,
    Numbers,
    NumberTable,
    PerJoint,
    Permutation,
    Table,
    TableArray,
    TableMap,
    Text,
)

TALOS_TEXT = (models_dir() / "talos.toml").read_text()
TALOS = tomllib.loads(TALOS_TEXT)
#: distinct inputs run by the in-process fuzz test (read by test_fuzz_counted)
SEEN: set[str] = set()
#: generated examples of the in-process fuzz test (~15 ms each)
FUZZ_EXAMPLES = 800
#: a file to which each example's label and error line are appended ($HIERBAL_FUZZ_LOG), for reading
LOG = os.environ.get("HIERBAL_FUZZ_LOG")


# --------------------------------------------------------------------------- the document's leaves


def _schema_type(path: tuple):
    """The schema type at ``path`` (an int indexes an array of tables, a name a table of tables)."""
    t = SCHEMA
    for p in path:
        if isinstance(t, Table):
            t = t.keys[p].type
        elif isinstance(t, (TableArray, TableMap)):
            t = t.table
        else:
            t = t.item  # NumberTable: its entries
    return t


def _leaves(d: dict, path: tuple = ()) -> list[tuple[tuple, object]]:
    out = []
    for k, v in d.items():
        t = _schema_type(path + (k,))
        if isinstance(v, dict) and isinstance(t, (Table, NumberTable, TableMap)):
            out += _leaves(v, path + (k,))
        elif isinstance(v, list) and isinstance(t, TableArray):
            for i, x in enumerate(v):
                out += _leaves(x, path + (k, i))
        else:
            out.append((path + (k,), t))
    return out


LEAVES = _leaves(TALOS)
NUMERIC = [
    (p, t)
    for p, t in LEAVES
    if isinstance(t, (Number, Numbers, Interval, PerJoint, NumberList))
    and not isinstance(p[-1], int)
]
#: every table, the root first (an array of tables itself is not one, its entries are)
TABLES = sorted(
    {
        p[:i]
        for p, _ in LEAVES
        for i in range(len(p))
        if not isinstance(_schema_type(p[:i]), TableArray)
    },
    key=lambda p: (len(p), [str(x) for x in p]),
)


def _required(table: Table, doc: dict, path: tuple = ()) -> list[tuple]:
    out = []
    for k, key in table.keys.items():
        if key.default is REQUIRED:
            out.append(path + (k,))
        if isinstance(key.type, Table) and key.default is REQUIRED:
            out += _required(key.type, doc[k], path + (k,))
        if isinstance(key.type, TableArray) and k in doc:
            for i, x in enumerate(doc[k]):
                out += _required(key.type.table, x, path + (k, i))
        if isinstance(key.type, TableMap) and k in doc:
            for name, x in doc[k].items():
                out += _required(key.type.table, x, path + (k, name))
    return out


REQUIRED_KEYS = _required(SCHEMA, TALOS) + [("urdf", "package"), ("urdf", "path")]


def _set(doc: dict, path: tuple[str, ...], value) -> dict:
    doc = copy.deepcopy(doc)
    d = doc
    for p in path[:-1]:
        d = d[p]
    if value is _DELETE:
        del d[path[-1]]
    else:
        d[path[-1]] = value
    return doc


_DELETE = object()


# --------------------------------------------------------------------------- mutations

_chars = st.characters(blacklist_categories=("Cs",))  # no lone surrogates: they are not text
_text = st.text(_chars, max_size=8)
_bools = st.booleans()
_tables = st.dictionaries(
    st.from_regex(r"[a-z]{1,6}", fullmatch=True), st.integers(0, 9), min_size=1, max_size=2
)
_finite = st.floats(-10, 10, allow_nan=False)
_non_finite = st.sampled_from([math.nan, math.inf, -math.inf])


def _outside(n: Number):
    """Finite numbers outside the range of ``n``."""
    return st.one_of(
        st.floats(min_value=n.hi, exclude_min=True, allow_infinity=False),
        st.floats(max_value=n.lo, exclude_max=not n.lo_open, allow_infinity=False),
    )


def _wrong_type(t):
    """Values of a type the schema type ``t`` refuses."""
    if isinstance(t, (Text, Identifier)):
        return st.one_of(_finite, _bools, st.lists(_text, max_size=2), _tables, st.just(""))
    if isinstance(t, (Names, Permutation)):
        bad_lists = st.lists(_finite, min_size=1, max_size=3)
        if isinstance(t, Names) and t.n:
            bad_lists = st.one_of(
                bad_lists, st.lists(st.just("left_sole_link"), min_size=0, max_size=1)
            )
        return st.one_of(_finite, _text, _tables, bad_lists)
    if isinstance(t, Number):
        return st.one_of(_text, _bools, st.lists(_finite, min_size=1, max_size=3), _tables)
    if isinstance(
        t, PerJoint
    ):  # a list one value per joint (3 per axis for a task), a table joint names
        return st.one_of(
            _text,
            _bools,
            st.lists(st.floats(0.1, 1.0), min_size=4, max_size=5),
            st.lists(st.floats(0.1, 1.0), min_size=2, max_size=2),
            _tables,
            st.just([]),
            st.just(["x"]),
        )
    if isinstance(t, Boolean):
        return st.one_of(_finite, _text, _tables, st.lists(_bools, min_size=1, max_size=2))
    if isinstance(t, Levels):
        return st.one_of(
            _finite,
            _text,
            _tables,
            st.just([]),
            st.just([[]]),
            st.lists(_finite, min_size=1, max_size=2),
        )
    if isinstance(t, NumberList):  # a length other than the contact's 6 (or one)
        return st.one_of(
            _text,
            _bools,
            _tables,
            st.just([]),
            st.lists(_text, min_size=1, max_size=2),
            st.lists(st.floats(0.01, 1.0), min_size=2, max_size=5),
        )
    n = t.n if isinstance(t, Numbers) else 2
    return st.one_of(
        _text,
        _bools,
        _tables,
        st.lists(_finite, min_size=n + 1, max_size=n + 2),
        st.lists(_text, min_size=n, max_size=n),
        st.just([]),
    )


@st.composite
def wrong_type(draw):
    path, t = draw(st.sampled_from(LEAVES))
    v = draw(_wrong_type(t))
    return f"wrong type {'.'.join(map(str, path))} = {v!r}", emit(_set(TALOS, path, v)).encode()


@st.composite
def non_finite_or_out_of_range(draw):
    path, t = draw(st.sampled_from(NUMERIC))
    item = t if isinstance(t, Number) else t.item
    bad = draw(st.one_of(_non_finite, _outside(item)))
    old = TALOS
    for p in path:
        old = old[p]
    if isinstance(old, list):  # one element of a vector
        v = list(old)
        v[draw(st.integers(0, len(v) - 1))] = bad
    else:
        v = bad
    return f"bad number {'.'.join(map(str, path))} = {v!r}", emit(_set(TALOS, path, v)).encode()


@st.composite
def infeasible(draw):
    """Values in their schema range that the robot or the other values rule out."""
    case = draw(
        st.sampled_from(
            [
                "f_min",
                "px",
                "weights",
                "weights_q",
                "stance",
                "per_joint",
                "locked",
                "same_frame",
                "universe",
                "root_locked",
                "urdf_tail",
            ]
        )
    )
    frames = [
        "left_sole_link",
        "right_sole_link",
        "gripper_left_base_link",
        "gripper_right_base_link",
        "base_link",
    ]
    changes = {
        "f_min": (("contacts", 0, "f_min"), draw(st.floats(836.0, 1e5))),
        "px": (("contacts", 0, "cop_x"), [0.10, -0.08]),
        "weights": (
            ("hierarchies", "hro", "relax_weights"),
            draw(st.permutations([1e4, 1e6, 1e8]).filter(lambda w: list(w) != [1e4, 1e6, 1e8])),
        ),
        "weights_q": (
            ("hierarchies", "hro", "relax_weights"),
            [draw(st.floats(1e-3, 1.0)), 1e6, 1e8],
        ),
        "stance": (("stance", "joints", "leg_left_4_joint"), draw(st.floats(2.7, 6.2))),
        "per_joint": (("tasks", 2, "K"), {"no_such_joint": 1.0, "*": 10.0}),
        "locked": (("joints", "locked"), ["gripper_left_joint", "no_such_joint"]),
        "same_frame": (("tasks", 1, "frames"), [draw(st.sampled_from(frames[:4]))]),
        "universe": (("tasks", 1, "frames"), ["universe"]),
        "root_locked": (("joints", "locked"), [draw(st.sampled_from(["root_joint", "universe"]))]),
        "urdf_tail": (
            ("urdf", "path"),
            "robots/talos_data/robots/talos_reduced.urdf"[draw(st.integers(1, 40)) :],
        ),
    }
    path, v = changes[case]
    return f"infeasible {case} = {v!r}", emit(_set(TALOS, path, v)).encode()


@st.composite
def missing_key(draw):
    path = draw(st.sampled_from(REQUIRED_KEYS))
    return f"missing {'.'.join(map(str, path))}", emit(_set(TALOS, path, _DELETE)).encode()


@st.composite
def unknown_key(draw):
    table = draw(st.sampled_from(TABLES))
    d = TALOS
    for p in table:
        d = d[p]
    valid = set(d) | (
        set(_schema_type(table).keys) if isinstance(_schema_type(table), Table) else set()
    )
    names = st.one_of(
        st.from_regex(r"[a-z_]{1,12}", fullmatch=True), st.text(_chars, min_size=1, max_size=10)
    )
    name = draw(names.filter(lambda k: k not in valid))
    value = {"x": 1} if not table else draw(st.floats(0.1, 1.0))
    return f"unknown key {'.'.join(map(str, table + (name,)))}", emit(
        _set(TALOS, table + (name,), value)
    ).encode()


@st.composite
def bad_encoding(draw):
    case = draw(st.sampled_from(["utf16", "latin1", "byte", "nul", "truncated"]))
    if case == "utf16":
        return "utf-16", TALOS_TEXT.encode(draw(st.sampled_from(["utf-16", "utf-16-le", "utf-32"])))
    if case == "latin1":
        return "latin-1", TALOS_TEXT.replace("Talos,", "Talos é,").encode("latin-1")
    if case == "byte":
        raw = TALOS_TEXT.encode()
        i = draw(st.integers(0, len(raw)))
        return "invalid byte", raw[:i] + draw(
            st.sampled_from([b"\xff", b"\xc0", b"\x80", b"\xfe\xfe"])
        ) + raw[i:]
    if case == "nul":
        return "nul", TALOS_TEXT.replace('name = "talos"', 'name = "ta\x00los"').encode()
    i = TALOS_TEXT.index('name = "talos"') + draw(st.integers(8, 12))
    return "truncated", TALOS_TEXT[:i].encode()


_names = st.one_of(
    st.text(_chars, max_size=80).filter(lambda s: not is_identifier(s)),
    st.from_regex(r"[a-z]{1,8} [a-z]{1,8}", fullmatch=True),
    st.from_regex(r"\.\./[a-z]{1,8}", fullmatch=True),
    st.from_regex(r"[0-9][a-z_]{0,8}", fullmatch=True),
    st.text(st.sampled_from("aé_ü"), min_size=1, max_size=8).filter(lambda s: not is_identifier(s)),
    st.integers(65, 300).map(lambda n: "a" * n),
)


@st.composite
def bad_name(draw):
    name = draw(_names)
    return f"name {name!r}", emit(_set(TALOS, ("model", "name"), name)).encode()


CASES = st.one_of(
    wrong_type(),
    non_finite_or_out_of_range(),
    infeasible(),
    missing_key(),
    unknown_key(),
    bad_encoding(),
    bad_name(),
)


# --------------------------------------------------------------------------- the checks


def _tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


def _project_state() -> tuple[set[str], ...]:
    root = project_root()
    return tuple(
        {p.name for p in (root / d).iterdir()} if (root / d).is_dir() else set()
        for d in ("generated", "build")
    )


def _command(which: str, toml: str) -> list[str]:
    if which == "codegen":
        return ["codegen", "--model", toml]
    return ["simulate", "--model", toml, "-e", "com-step", "--duration", "0.01"]


def check_refused(label: str, exit_code: int, stdout: str, stderr: str) -> None:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert exit_code == 2, f"{label}: exit {exit_code}, stderr {stderr!r}"
    assert "Traceback" not in stderr + stdout, f"{label}: traceback\n{stderr}"
    assert len(lines) == 1 and lines[0].startswith("Error: "), f"{label}: stderr {stderr!r}"


def test_the_writer_round_trips():
    assert tomllib.loads(emit(TALOS)) == TALOS


@pytest.fixture
def workdir(tmp_path, monkeypatch):
    """An empty working folder for the whole fuzz run (every example checks it stays empty)."""
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    return tmp_path


@settings(
    max_examples=FUZZ_EXAMPLES,
    derandomize=True,
    database=None,
    deadline=None,
    print_blob=False,
    suppress_health_check=[
        HealthCheck.too_slow,
        HealthCheck.filter_too_much,
        HealthCheck.function_scoped_fixture,
    ],
)
@given(case=CASES, which=st.sampled_from(["codegen", "simulate"]))
def test_every_bad_toml_gives_one_error_line_and_writes_nothing(workdir, case, which):
    label, data = case
    SEEN.add(hashlib.sha256(data).hexdigest())
    project = _project_state()
    before = _tree(workdir)
    with tempfile.TemporaryDirectory(dir=workdir) as tmp:
        tmp = Path(tmp)
        toml = tmp / "bad.toml"
        toml.write_bytes(data)
        env = {"HIERBAL_CACHE": str(tmp / "cache"), "HIERBAL_BUILD_DIR": str(tmp / "build")}
        res = CliRunner().invoke(cli, _command(which, str(toml)), env=env)
        created = _tree(tmp) - {"bad.toml"}
        assert res.exception is None or isinstance(res.exception, SystemExit), (
            f"{label}: {type(res.exception).__name__}: {res.exception}"
        )
        check_refused(label, res.exit_code, res.stdout, res.stderr)
        assert not created, f"{label}: created {sorted(created)}"
        with pytest.raises(ModelError):  # refused by the model stage, not by anything later
            load_model(toml)
    assert _tree(workdir) == before, f"{label}: created {sorted(_tree(workdir) - before)}"
    assert _project_state() == project, f"{label}: the project's generated/ or build/ changed"
    if LOG:
        with open(LOG, "a") as fh:
            fh.write(f"{which}\t{label[:60]!r}\t{res.stderr.strip()}\n")


def test_fuzz_counted():
    """The in-process fuzz test ran on enough distinct inputs (when it ran in this session)."""
    if not SEEN:
        pytest.skip("the fuzz test did not run in this session")
    if LOG:
        with open(LOG, "a") as fh:
            fh.write(f"distinct\t{len(SEEN)}\n")
    assert len(SEEN) >= 450, f"only {len(SEEN)} distinct inputs"


@pytest.mark.parametrize(
    "label, data",
    [
        ("com_step = nan", TALOS_TEXT.replace("com_step = 0.05", "com_step = nan").encode()),
        ("latin-1", TALOS_TEXT.replace("Talos,", "Talos é,").encode("latin-1")),
        ("name ../evil", TALOS_TEXT.replace('name = "talos"', 'name = "../evil"').encode()),
        ("armature list", TALOS_TEXT.replace("armature = 0.1", "armature = [0.1, 0.2]").encode()),
    ],
)
def test_subprocess_gives_one_error_line_and_writes_nothing(tmp_path, label, data):
    toml = tmp_path / "bad.toml"
    toml.write_bytes(data)
    work = tmp_path / "work"
    work.mkdir()
    env = {
        "PATH": "/usr/bin:/bin",
        "HOME": str(tmp_path / "home"),
        "HIERBAL_CACHE": str(tmp_path / "cache"),
        "HIERBAL_BUILD_DIR": str(tmp_path / "build"),
        "MPLCONFIGDIR": str(tmp_path / "mpl"),
    }
    before, project = _tree(tmp_path), _project_state()
    which = "simulate" if "nan" in label else "codegen"
    res = subprocess.run(
        [
            sys.executable,
            "-c",
            "from hierbal_cli.cli.main import main; main()",
            *_command(which, str(toml)),
        ],
        cwd=work,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    check_refused(label, res.returncode, res.stdout, res.stderr)
    assert _tree(tmp_path) == before, f"{label}: created {sorted(_tree(tmp_path) - before)}"
    assert _project_state() == project
