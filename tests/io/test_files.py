"""Outputs all or nothing (:class:`OutputPlan`): what is refused before a run, what a commit does,
what an error or a signal leaves behind (nothing)."""

from __future__ import annotations

import io
import os
import signal
import subprocess
import sys

import pytest

from hierbal_cli.errors import OutputError
from hierbal_cli.io.files import OutputPlan, write_bytes, write_json


def _plan(*items, inputs=(), protected=()):
    plan = OutputPlan(inputs=inputs, protected=protected)
    targets = [plan.add(p, opt, sfx, stdout_ok=True) for p, opt, sfx in items]
    return plan, targets


def _names(folder) -> list[str]:
    return sorted(os.listdir(folder))


def test_the_same_file_twice_is_refused_also_through_a_symlink_or_dotdot(tmp_path):
    a = tmp_path / "a.json"
    (tmp_path / "sub").mkdir()
    os.symlink(a, tmp_path / "link.json")
    for other in (a, tmp_path / "link.json", tmp_path / "sub" / ".." / "a.json"):
        plan, _ = _plan((a, "--json", (".json",)), (other, "--report", (".json",)))
        with pytest.raises(OutputError, match="also the file of --json"):
            plan.check()
    assert _names(tmp_path) == ["link.json", "sub"]


def test_inputs_and_protected_folders_are_refused(tmp_path):
    toml = tmp_path / "robot.toml"
    toml.write_text("x")
    os.symlink(toml, tmp_path / "alias.json")
    plan, _ = _plan((tmp_path / "alias.json", "--json", (".json",)), inputs=[toml])
    with pytest.raises(OutputError, match="is an input of this command"):
        plan.check()
    gen = tmp_path / "generated"
    gen.mkdir()
    plan, _ = _plan((gen / "x.json", "--json", (".json",)), protected=[gen])
    with pytest.raises(OutputError, match="generated files"):
        plan.check()
    assert toml.read_text() == "x" and _names(gen) == []


@pytest.mark.parametrize(
    "name,suffixes",
    [
        ("plot.txt", (".png",)),
        ("rec.txt", (".rrd",)),
        ("a.csv.gz", (".csv",)),
        ("noext", (".json",)),
    ],
)
def test_other_suffixes_are_refused_at_once(tmp_path, name, suffixes):
    with pytest.raises(OutputError, match="use a file name ending in"):
        OutputPlan().add(tmp_path / name, "--out", suffixes)


def test_not_regular_files_and_missing_or_unwritable_folders_are_refused(tmp_path):
    (tmp_path / "d.json").mkdir()
    os.mkfifo(tmp_path / "f.json")
    cases = [
        (tmp_path / "d.json", "is a folder"),
        (tmp_path / "f.json", "not a regular file"),
        (tmp_path / "missing" / "x.json", "does not exist"),
        ("/proc/hierbal.json", "cannot write in /proc"),
        ("/sys/hierbal.json", "cannot write in /sys"),
    ]
    for path, words in cases:
        plan, _ = _plan((path, "--json", (".json",)))
        with pytest.raises(OutputError, match=words):
            plan.check()
    if os.geteuid() != 0:  # root writes anywhere
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o555)
        plan, _ = _plan((ro / "x.json", "--json", (".json",)))
        with pytest.raises(OutputError, match="cannot write in"):
            plan.check()
    assert not (tmp_path / "missing").exists()


def test_commit_replaces_whole_files_keeps_symlinks_and_uses_the_umask(tmp_path):
    target = tmp_path / "real.json"
    target.write_text("old")
    os.symlink(target, tmp_path / "link.json")
    reader = open(target)  # a reader of the old file keeps reading the old file
    plan, (t,) = _plan((tmp_path / "link.json", "--json", (".json",)))
    plan.check()
    with plan.staged() as stage:
        write_json(stage.path(t), {"new": 1})
        stage.commit()
    assert os.path.islink(tmp_path / "link.json")
    assert target.read_text().strip().startswith("{") and reader.read() == "old"
    reader.close()
    umask = os.umask(0)
    os.umask(umask)
    assert os.stat(target).st_mode & 0o777 == 0o666 & ~umask
    assert _names(tmp_path) == ["link.json", "real.json"]


def test_an_error_inside_the_stage_writes_nothing(tmp_path):
    (tmp_path / "a.json").write_text("kept")
    plan, (a, b) = _plan(
        (tmp_path / "a.json", "--json", (".json",)), (tmp_path / "b.csv", "--ts", (".csv",))
    )
    plan.check()
    with pytest.raises(RuntimeError), plan.staged() as stage:
        write_json(stage.path(a), {"x": 1})
        write_bytes(stage.path(b), b"1,2\n")
        raise RuntimeError("the second writer failed")
    assert _names(tmp_path) == ["a.json"] and (tmp_path / "a.json").read_text() == "kept"


def test_standard_output_is_written_at_the_commit_only(tmp_path, monkeypatch):
    out = io.BytesIO()
    monkeypatch.setattr(sys, "stdout", io.TextIOWrapper(out))
    plan, (t,) = _plan(("-", "--json", (".json",)))
    plan.check()
    with pytest.raises(RuntimeError), plan.staged() as stage:
        write_json(stage.path(t), {"x": 1})
        raise RuntimeError
    assert out.getvalue() == b""
    with plan.staged() as stage:
        write_json(stage.path(t), {"x": 1})
        stage.commit()
    assert b'"x": 1' in out.getvalue()
    with pytest.raises(OutputError, match="taken by another option"):
        _plan(("-", "--json", (".json",)), ("-", "--rrd", (".rrd",)))


def test_a_signal_during_the_commit_waits_for_the_whole_set(tmp_path, monkeypatch):
    """SIGTERM arriving between two renames is delivered after the last one: all files or none."""
    plan, ts = _plan(*[(tmp_path / f"{k}.json", f"--o{k}", (".json",)) for k in range(3)])
    plan.check()
    caught = []
    old = signal.signal(signal.SIGTERM, lambda s, f: caught.append(len(_names(tmp_path))))
    real_replace = os.replace

    def replace_then_signal(a, b):
        real_replace(a, b)
        os.kill(os.getpid(), signal.SIGTERM)

    try:
        with plan.staged() as stage:
            for t in ts:
                write_json(stage.path(t), {})
            monkeypatch.setattr(os, "replace", replace_then_signal)
            stage.commit()
    finally:
        signal.signal(signal.SIGTERM, old)
    assert caught == [3]  # the handler ran once, after the three renames
    assert _names(tmp_path) == ["0.json", "1.json", "2.json"]


def test_folder_outputs_create_the_folder_at_the_commit_only(tmp_path):
    out = tmp_path / "a" / "b"
    plan = OutputPlan()
    ts = plan.add_folder(out, "--out", ["x.png", "report.md"])
    plan.check()
    with pytest.raises(RuntimeError), plan.staged() as stage:
        for t in ts:
            write_bytes(stage.path(t), b"x")
        raise RuntimeError
    assert _names(tmp_path) == []
    with plan.staged() as stage:
        for t in ts:
            write_bytes(stage.path(t), b"x")
        stage.commit()
    assert _names(out) == ["report.md", "x.png"] and _names(tmp_path) == ["a"]
    (tmp_path / "file").write_text("")
    with pytest.raises(OutputError, match="not a folder"):
        OutputPlan().add_folder(tmp_path / "file", "--out", ["x.png"])


def test_staged_files_of_killed_runs_are_removed_by_the_next_check(tmp_path):
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True
    )
    dead_pid = int(dead.stdout)
    stale = tmp_path / f".a.json.hierbal-{dead_pid}-abc123.tmp"
    live = tmp_path / f".a.json.hierbal-{os.getpid()}-def456.tmp"
    other = tmp_path / ".a.json.tmp"  # not ours: kept
    for p in (stale, live, other):
        p.write_text("")
    plan, _ = _plan((tmp_path / "a.json", "--json", (".json",)))
    plan.check()
    assert sorted(_names(tmp_path)) == sorted([live.name, other.name])


@pytest.mark.parametrize(
    "name, words",
    [
        ("", "an empty path"),
        ("out.json/", "ends in a folder"),
        ("n" * 200 + ".json", "too long"),
        ("d" * 256 + "/x.json", "too long"),
    ],
)
def test_paths_that_cannot_work_are_refused_when_planned(tmp_path, monkeypatch, name, words):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(OutputError, match=words):
        _plan((name, "--json", (".json",)))
    assert _names(tmp_path) == []


def test_a_symlink_loop_and_a_deleted_current_folder_are_refused(tmp_path, monkeypatch):
    os.symlink(tmp_path / "b.json", tmp_path / "a.json")
    os.symlink(tmp_path / "a.json", tmp_path / "b.json")
    with pytest.raises(OutputError, match="a loop of symlinks"):
        _plan((tmp_path / "a.json", "--json", (".json",)))
    gone = tmp_path / "gone"
    gone.mkdir()
    monkeypatch.chdir(gone)
    gone.rmdir()
    with pytest.raises(OutputError, match="current folder no longer exists"):
        _plan(("x.json", "--json", (".json",)))


def test_a_failing_standard_output_puts_no_file_in_place(tmp_path, monkeypatch):
    class Full(io.BytesIO):
        def write(self, data):
            raise OSError(28, "No space left on device")

    monkeypatch.setattr(sys, "stdout", io.TextIOWrapper(Full()))
    plan, (j, f) = _plan(
        ("-", "--json", (".json",)), (tmp_path / "a.csv", "--timeseries", (".csv",))
    )
    plan.check()
    with pytest.raises(
        OutputError, match=r"cannot write to standard output \(No space left on device\)"
    ):
        with plan.staged() as stage:
            write_json(stage.path(j), {"a": 1})
            write_bytes(stage.path(f), b"x\n")
            stage.commit()
    assert _names(tmp_path) == []
