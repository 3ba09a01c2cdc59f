"""Seeded fuzzing of the generated files a run loads: the manifest, the build stamp and the
library itself, truncated, zeroed, bit-flipped, extended, or (the JSON files) with a value replaced
or a key removed anywhere in the document. Each must be refused before the library is loaded, with
a :class:`LibraryError` that gives the command rebuilding it; none may crash the process. A few
go through ``hierbal simulate`` in a subprocess: exit 2, one ``Error:`` line, nothing written."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hierbal_cli.errors import LibraryError
from hierbal_cli.runtime import STAMP, GeneratedLibrary

#: generated examples (each copies the ~1 MB library: ~10 ms)
EXAMPLES = 300
FILES = ("manifest", "stamp", "library")
JSON_VALUES = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**40), 2**40)
    | st.floats(allow_nan=False)
    | st.text(max_size=8),
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=4), inner, max_size=3)
    ),
    max_leaves=6,
)


@pytest.fixture(scope="module")
def pristine(lib, tmp_path_factory):
    """A copy of the generated folder and of the build's library and stamp."""
    root = tmp_path_factory.mktemp("pristine")
    shutil.copy2(lib.gen_dir / "manifest.json", root / "manifest.json")
    shutil.copy2(lib.lib_path, root / lib.lib_path.name)
    shutil.copy2(lib.lib_path.parent / STAMP, root / STAMP)
    return root, lib.lib_path.name


def _paths(lib_name: str) -> dict[str, str]:
    return {
        "manifest": "gen/manifest.json",
        "stamp": f"build/{STAMP}",
        "library": f"build/{lib_name}",
    }


def _json_paths(doc, prefix=()):
    yield prefix
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _json_paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc[:4]):
            yield from _json_paths(v, (*prefix, i))


@st.composite
def corruption(draw, sizes: dict[str, int], docs: dict[str, object]):
    which = draw(st.sampled_from(FILES))
    kinds = ["truncate", "zero", "flip", "append"] + (
        ["value", "delete"] if which != "library" else []
    )
    kind = draw(st.sampled_from(kinds))
    n = sizes[which]
    if kind == "truncate":
        return which, kind, draw(st.integers(0, n - 1))
    if kind in ("zero", "flip"):
        start = draw(st.integers(0, n - 1))
        return which, kind, (start, draw(st.integers(1, min(4096, n - start))))
    if kind == "append":
        return which, kind, draw(st.binary(min_size=1, max_size=64))
    paths = [p for p in _json_paths(docs[which]) if p]
    path = draw(st.sampled_from(paths))
    return which, kind, (path, draw(JSON_VALUES) if kind == "value" else None)


def _corrupt(data: bytes, kind: str, arg) -> bytes:
    if kind == "truncate":
        return data[:arg]
    if kind == "zero":
        a, m = arg
        return data[:a] + bytes(m) + data[a + m :]
    if kind == "flip":
        a, m = arg
        return data[:a] + bytes(b ^ 0xFF for b in data[a : a + m]) + data[a + m :]
    if kind == "append":
        return data + arg
    doc = json.loads(data)
    path, value = arg
    node = doc
    for p in path[:-1]:
        node = node[p]
    if kind == "value":
        node[path[-1]] = value
    else:
        del node[path[-1]]
    return json.dumps(doc).encode()


def _replace(path: Path, data: bytes) -> None:
    """A new file under the old name, as a build or a copy makes one: the library of an earlier
    example may be mapped by this process (the loader keeps it), and writing into that file would
    change the mapped code under it."""
    tmp = path.with_name(path.name + ".new")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _layout(root: Path, pristine_root: Path, lib_name: str) -> dict[str, Path]:
    (root / "gen").mkdir(exist_ok=True)
    (root / "build").mkdir(exist_ok=True)
    paths = {k: root / v for k, v in _paths(lib_name).items()}
    shutil.copy2(pristine_root / "manifest.json", paths["manifest"])
    shutil.copy2(pristine_root / STAMP, paths["stamp"])
    shutil.copy2(pristine_root / lib_name, paths["library"])
    return paths


def _sizes_and_docs(pristine_root: Path, lib_name: str):
    files = {
        "manifest": pristine_root / "manifest.json",
        "stamp": pristine_root / STAMP,
        "library": pristine_root / lib_name,
    }
    sizes = {k: p.stat().st_size for k, p in files.items()}
    docs = {k: json.loads(files[k].read_text()) for k in ("manifest", "stamp")}
    return files, sizes, docs


def _same_document(a: bytes, b: bytes) -> bool:
    """Whether two JSON files hold the same document (a cut final newline changes nothing)."""
    try:
        return json.loads(a) == json.loads(b)
    except ValueError:
        return False


def test_every_corrupt_generated_file_is_refused_before_loading(robot, pristine, tmp_path_factory):
    root, lib_name = pristine
    files, sizes, docs = _sizes_and_docs(root, lib_name)
    seen = []
    work = tmp_path_factory.mktemp("fuzz")
    paths = _layout(work, root, lib_name)

    @settings(
        max_examples=EXAMPLES,
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )
    @given(corruption(sizes, docs))
    def run(case):
        which, kind, arg = case
        original = files[which].read_bytes()
        broken = _corrupt(original, kind, arg)
        if broken == original or (which in docs and _same_document(broken, original)):
            return  # e.g. a value replaced by itself, the final newline cut: not a corruption
        _replace(paths[which], broken)
        try:
            with pytest.raises(LibraryError) as exc:
                GeneratedLibrary(robot, gen_dir=paths["manifest"].parent, lib_path=paths["library"])
            msg = str(exc.value)
            assert "hierbal codegen --model talos" in msg and "\n" not in msg, msg
            seen.append(kind)
        finally:
            _replace(paths[which], original)

    run()
    assert len(seen) > EXAMPLES * 0.8, len(seen)
    assert {"truncate", "zero", "flip", "append", "value", "delete"} <= set(seen)
    GeneratedLibrary(
        robot, gen_dir=paths["manifest"].parent, lib_path=paths["library"]
    )  # restored: loads


@pytest.mark.parametrize(
    "which,kind,arg",
    [
        ("library", "truncate", 300_000),
        ("library", "zero", (5000, 4000)),
        ("stamp", "truncate", 10),
        ("stamp", "append", b"}"),
    ],
)
def test_cli_refuses_corrupt_generated_files_in_one_line(lib, tmp_path, which, kind, arg):
    """Through the CLI, in a process of its own, on a build folder of its own (``--build-dir``:
    the shipped model's build goes to ``<dir>/talos``): exit 2, one ``Error:`` line naming the
    command that rebuilds it, nothing written."""
    bd = tmp_path / "bd"
    shutil.copytree(
        lib.lib_path.parent,
        bd / "talos",
        ignore=shutil.ignore_patterns("CMakeFiles", "*.bin", "*.mjb"),
    )
    target = bd / "talos" / (lib.lib_path.name if which == "library" else STAMP)
    target.write_bytes(_corrupt(target.read_bytes(), kind, arg))
    before = sorted(str(p) for p in tmp_path.rglob("*"))
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "hierbal_cli.cli.entry",
            "simulate",
            "-e",
            "com-step",
            "--duration",
            "0.01",
            "--build-dir",
            str(bd),
            "--json",
            "out.json",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: ") and "hierbal codegen" in lines[0], (
        res.stderr
    )
    assert res.stdout == "" and sorted(str(p) for p in tmp_path.rglob("*")) == before


@pytest.mark.parametrize("which", ["manifest", "stamp"])
@pytest.mark.parametrize("kind", ["fifo", "dev_zero", "huge", "deep", "folder"])
def test_special_files_are_refused_at_once(robot, pristine, tmp_path, which, kind, monkeypatch):
    """A FIFO (would block), ``/dev/zero`` (would never end), a 20 MB sparse file (would fill the
    memory) or JSON nested 200 000 deep (would overflow the parser) in place of the manifest or
    the stamp: refused without reading them whole. Every file the reader opens is recorded with
    the bytes it asked for: a special file is never opened, the deep one is read once, bounded."""
    import builtins

    from hierbal_cli.base import stamp as stamp_module

    opened = []

    def spy_open(file, mode="r", *args, **kwargs):
        fh = builtins.open(file, mode, *args, **kwargs)
        read = fh.read

        def bounded_read(n=-1):
            opened.append((str(file), n))
            return read(n)

        fh.read = bounded_read
        return fh

    root, lib_name = pristine
    paths = _layout(tmp_path, root, lib_name)
    target = paths[which]
    target.unlink()
    if kind == "fifo":
        os.mkfifo(target)
    elif kind == "dev_zero":
        os.symlink("/dev/zero", target)
    elif kind == "huge":
        with open(target, "wb") as fh:
            fh.truncate(20 * 1024 * 1024)
    elif kind == "deep":
        target.write_text("[" * 200_000 + "]" * 200_000)
    else:
        target.mkdir()
    monkeypatch.setattr(stamp_module, "open", spy_open, raising=False)
    with pytest.raises(LibraryError, match="hierbal codegen --model talos"):
        GeneratedLibrary(robot, gen_dir=paths["manifest"].parent, lib_path=paths["library"])
    mine = [n for f, n in opened if f == str(target)]
    if kind == "deep" and which == "manifest":  # within the manifest's size: read once, bounded
        assert mine == [stamp_module.MAX_MANIFEST_BYTES + 1], mine
    else:  # refused by its type or size before it is opened
        assert mine == [], f"{kind}: read {mine}"
    assert all(n >= 0 for _, n in opened), opened  # no read without a bound
