"""Seeded fuzzing of every option of every command.

The options are read from the commands themselves (their Click types), so an option added later is
fuzzed too: numbers outside their range, NaN and infinities, text where a number goes, unknown
choices, model names that are not models, viewer URLs that are not URLs or where nothing listens,
and for every output path the hostile kinds (another suffix, a folder, a FIFO, a missing folder,
``/proc`` and ``/sys``, the model's own TOML, a file in the model's generated sources, ``-`` where
standard output is not possible). Each must exit 2 with exactly one stderr line starting with
``Error:``, write nothing on standard output, create no file or folder anywhere (the working
folder, the cache, the project's ``generated/``, ``build/`` and ``models/``).
"""

from __future__ import annotations

import math
import os
import socket
from pathlib import Path

import click
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hierbal_cli.base.paths import project_root
from hierbal_cli.cli.main import COMMANDS, cli
from hierbal_cli.cli.options import FiniteFloat
from hierbal_cli.model import known_models

#: generated command lines (~0.1 s each: most are refused before the model is loaded)
EXAMPLES = 400
#: what each command needs besides the fuzzed option, to be quick if the option were accepted
BASE = {
    "codegen": [],
    "simulate": ["-e", "com-step", "--duration", "0.01"],
    "experiments": ["--out", "{tmp}/out", "-e", "com-step", "--duration-scale", "0.01"],
    "analyze": ["--samples", "0", "--no-closed-loop"],
    "bench": ["--calls", "100", "--no-build", "--no-controller", "--no-sim"],
    "sweep": ["{study}", "--out", "{tmp}/sweep"],
}
#: output options and the suffixes they take
OUTPUTS = {
    "--json": ".json",
    "--timeseries": ".csv",
    "--rrd": ".rrd",
    "--plot": ".png",
    "--out": "",
}
SEEN: list[tuple[str, str, str]] = []


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _options():
    ctx = click.Context(cli)
    out = []
    for name in COMMANDS:
        cmd = cli.get_command(ctx, name)
        for p in cmd.params:
            if isinstance(p, click.Option) and not p.is_flag:
                out.append((name, p))
    return out


def _number_text(x: float) -> str:
    return repr(x) if math.isfinite(x) else str(x)


def _bad_values(param: click.Option, opt: str):
    """Hostile values of one option, from its type; ``{tmp}``, ``{toml}``, ``{gen}`` are filled
    in per example."""
    t = param.type
    junk = st.sampled_from(["", " ", "abc", "1,5", "0x1p3x", "--", "nan%", "1e", "ä", "1_0x"])
    if isinstance(t, FiniteFloat):
        outside = st.floats(allow_nan=False).filter(lambda x: not t.lo <= x <= t.hi)
        return st.one_of(
            outside.map(_number_text),
            st.sampled_from(
                ["nan", "inf", "-inf", "1e999", "NaN", "\u0663", " 1", "1_0", "\uff11", "1 "]
            ),
            junk,
        )
    if isinstance(t, click.IntRange):
        lo = -(2**70) if t.min is None else t.min
        hi = 2**70 if t.max is None else t.max
        outside = (
            st.one_of(st.integers(max_value=lo - 1), st.integers(min_value=hi + 1))
            if t.max is not None
            else st.integers(max_value=lo - 1)
        )
        return st.one_of(
            outside.map(str),
            st.sampled_from(["1.5", "1e20", "nan", "inf", "0x10", "\u0663", "1_0", "\uff14", " 4"]),
            junk,
        )
    if isinstance(t, click.Choice):
        return st.one_of(st.text(max_size=12).filter(lambda s: s not in t.choices), junk)
    if opt == "--model":
        return st.one_of(
            st.text(max_size=20).filter(
                lambda s: (
                    s not in known_models()
                    and not s.endswith(".toml")
                    and s.strip() not in ("", "-")
                )
            ),
            st.sampled_from(
                [
                    "../talos",
                    "talos ",
                    "TALOS",
                    "{tmp}/nothing.toml",
                    "{tmp}",
                    "{tmp}/dir.toml",
                    "/proc/self/status.toml",
                    "x" * 300,
                ]
            ),
        )
    if opt == "--connect":
        return st.one_of(
            st.sampled_from(
                [
                    "http://127.0.0.1:9876/proxy",
                    "rerun+http://127.0.0.1/nope",
                    "rerun+http:///proxy",
                    "rerun+http://127.0.0.1:{port}/proxy",
                    "abc",
                    "http://[::1",
                    "rerun+http://127.0.0.1:99999/proxy",
                    "rerun+http://127.0.0.1:abc/proxy",
                    "rerun+http://" + "a" * 70 + ".com:1/proxy",
                ]
            ),
            st.text(max_size=12).filter(lambda s: "://" not in s),
        )
    if opt == "--push":
        return st.sampled_from(
            [
                "abc",
                "",
                "base_link,1,2",
                "base_link,nan,0,0,1,0.1",
                "base_link,inf,0,0,1,0.1",
                "no_such_frame,100,0,0,1,0.1",
                "base_link,1e12,0,0,1,0.1",
                "base_link,1,0,0,-1,0.1",
                "base_link,1,0,0,1,0",
                "base_link,1,0,0,1,1e9",
                "base_link,1,0,0,1,0.1,7",
                "universe,100,0,0,1,0.1",
                "base_link,１,0,0,1,0.1",
                "base_link, 1 ,0,0,1,0.1x",
            ]
        )
    if opt == "--scheduler":
        return st.sampled_from(
            ["abc", "tcp://127.0.0.1:{port}", "tcp://", "inproc://x", "tcp://256.0.0.1:1"]
        )
    if opt == "--scheduler-file":
        return st.sampled_from(
            [
                "{tmp}/afile",
                "{tmp}/fifo.json",
                "{tmp}/d.dir.json",
                "{tmp}/missing.json",
                "{tmp}/loop",
                "/proc/hierbal-scheduler.json",
                "",
                "{toml_as_json}",
            ]
        )
    if opt == "--build-dir":
        return st.sampled_from(
            [
                "{tmp}/afile",
                "/proc/hierbal-build",
                "/sys/hierbal-build",
                "",
                "~nouser-x/b",
                "{tmp}/loop/b",
                "{gen}/b",
                "{tmp}/" + "n" * 300,
            ]
        )
    if opt in OUTPUTS:
        sfx = OUTPUTS[opt]
        kinds = [
            "{tmp}/d.dir" + sfx,
            "{tmp}/fifo" + sfx,
            "{tmp}/missing/x" + sfx,
            "/proc/hierbal" + sfx,
            "/sys/hierbal" + sfx,
            "{gen}/x" + sfx,
            "",
            "{tmp}/loop" + sfx,
            "{tmp}/" + "n" * 200 + sfx,
        ]
        if opt == "--out":
            kinds = [
                "{tmp}/afile",
                "/proc/hierbal",
                "/sys/hierbal",
                "{gen}/out",
                "{tmp}/afile/out",
                "",
                "{tmp}/loop",
            ]
        else:
            kinds += ["{tmp}/x.txt", "{tmp}/x" + sfx + ".txt", "{tmp}/noext", "{tmp}/x" + sfx + "/"]
            if opt == "--json":
                kinds += ["{toml_as_json}"]
            else:
                kinds += ["-"]
        return st.sampled_from(kinds)
    if type(t).__name__ == "HierarchyName":  # any name parses; the model checks it once loaded
        names = ("int-over-com", "com-over-int", "hro", "int_over_com", "com_over_int")
        return st.one_of(
            st.sampled_from(
                [
                    "upside-down",
                    "sideways",
                    "custom",
                    "INT-OVER-COM",
                    "Int-over-com",
                    "int over com",
                    "int-over-com ",
                    "hro\n",
                    "hro;x",
                    "-hro",
                    "h\u00e4ro",
                    "\u00e9",
                    "x" * 40,
                    "1hro",
                    "",
                ]
            ),
            st.text(max_size=12).filter(lambda s: s not in names),
        )
    raise AssertionError(f"no hostile values for {opt} ({type(t).__name__}): add them here")


def _cases():
    cases = []
    for name, p in _options():
        opt = max(p.opts, key=len)
        cases.append(st.tuples(st.just(name), st.just(opt), _bad_values(p, opt)))
    return st.one_of(cases)


def _tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")} if root.exists() else set()


def _project_state():
    root = project_root()
    return tuple(_tree(root / d) for d in ("generated", "build", "models"))


@pytest.fixture
def work(tmp_path, monkeypatch):
    tmp = tmp_path / "w"
    tmp.mkdir()
    (tmp / "d.dir.json").mkdir()
    for sfx in (".json", ".csv", ".rrd", ".png"):
        if not (tmp / f"d.dir{sfx}").exists():
            (tmp / f"d.dir{sfx}").mkdir()
        os.mkfifo(tmp / f"fifo{sfx}")
    (tmp / "dir.toml").mkdir()
    (tmp / "afile").write_text("")
    os.symlink(tmp / "loop2", tmp / "loop")  # a loop of symlinks, for every kind of path
    os.symlink(tmp / "loop", tmp / "loop2")
    for sfx in (".json", ".csv", ".rrd", ".png"):
        os.symlink(tmp / f"loop2{sfx}", tmp / f"loop{sfx}")
        os.symlink(tmp / f"loop{sfx}", tmp / f"loop2{sfx}")
    # The model TOML as an output: a copy named .json would not be the TOML; a symlink is.
    os.symlink(project_root() / "models" / "talos.toml", tmp / "talos_toml.json")
    monkeypatch.chdir(tmp)
    return tmp


def test_every_bad_option_value_gives_one_error_line_and_writes_nothing(work, tmp_path):
    before = _project_state()
    env = {
        "HIERBAL_CACHE": str(tmp_path / "cache"),
        "HIERBAL_BUILD_DIR": None,
        "MPLCONFIGDIR": str(tmp_path / "mpl"),
    }
    gen = project_root() / "generated" / "talos"
    port = _closed_port()
    made = _tree(work)

    @settings(
        max_examples=EXAMPLES,
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    )
    @given(_cases())
    def run(case):
        name, opt, value = case
        value = (
            value.replace("{tmp}", str(work))
            .replace("{gen}", str(gen))
            .replace("{port}", str(port))
            .replace("{toml_as_json}", str(work / "talos_toml.json"))
        )
        base = [
            a.replace("{tmp}", str(work)).replace(
                "{study}", str(project_root() / "studies" / "push_recovery.toml")
            )
            for a in BASE[name]
        ]
        args = [name, *base, opt, value]
        res = CliRunner().invoke(cli, args, env=env)
        label = " ".join(args)
        assert res.exit_code == 2, (label, res.exit_code, res.output, res.exception)
        lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("Error: "), (label, res.stderr)
        assert "Traceback" not in res.stderr and res.stdout == "", (label, res.stdout)
        assert _tree(work) == made, (label, _tree(work) - made)
        SEEN.append((name, opt, value))

    run()
    assert _project_state() == before
    assert not (tmp_path / "cache").exists()
    options = {(n, max(p.opts, key=len)) for n, p in _options()}
    assert {(n, o) for n, o, _ in SEEN} == options, options - {(n, o) for n, o, _ in SEEN}
