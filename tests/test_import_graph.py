"""The package layout: no import cycle between modules or between the packages, no library module
importing Click, and function-level imports only for the heavy optional dependencies."""

from __future__ import annotations

import ast
import functools
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: import name -> folder of the checkout (the generator in codegen/ installs as hierbal_codegen)
PACKAGES = {"hierbal_codegen": "codegen", "hierbal_cli": "hierbal_cli"}
#: heavy dependencies a caller may not need (the plots, the recordings, the MuJoCo plant, code
#: generation): a function may import them, or a module of ours that imports them, to defer them
HEAVY = {"mujoco", "rerun", "matplotlib", "casadi", "cmake"}


@functools.cache
def _modules() -> dict[str, Path]:
    mods = {}
    for pkg, folder in PACKAGES.items():
        for f in (ROOT / folder).rglob("*.py"):
            name = ".".join((pkg, *f.relative_to(ROOT / folder).with_suffix("").parts))
            mods[name.removesuffix(".__init__")] = f
    return mods


def _targets(mod: str, path: Path, node) -> list[str]:
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    base = mod.split(".") if path.name == "__init__.py" else mod.split(".")[:-1]
    if node.level:
        base = base[: len(base) - (node.level - 1)]
        target = ".".join(base + ([node.module] if node.module else []))
    else:
        target = node.module or ""
    return [target] + [f"{target}.{a.name}" for a in node.names]


@functools.cache
def _graph():
    mods = _modules()
    edges, fn_imports = {}, []
    for m, f in mods.items():
        tree = ast.parse(f.read_text())
        deps = set()
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                for t in _targets(m, f, node):
                    while t and t not in mods:
                        t = t.rpartition(".")[0]
                    if t and t != m and not (t.startswith(m + ".") or m.startswith(t + ".")):
                        deps.add(t)
        for fn in ast.walk(tree):
            if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                for n in ast.walk(fn):
                    if isinstance(n, (ast.Import, ast.ImportFrom)):
                        names = (
                            [a.name for a in n.names]
                            if isinstance(n, ast.Import)
                            else [n.module or ""]
                        )
                        fn_imports.append(
                            (m, fn.name, n.level if isinstance(n, ast.ImportFrom) else 0, names)
                        )
        edges[m] = deps
    return mods, edges, fn_imports


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in edges:
        if v not in index:
            visit(v)
    return out


def test_no_module_cycles():
    _, edges, _ = _graph()
    assert _cycles(edges) == [], "import cycles between modules"


def test_no_package_cycles():
    """Between the layers (hierbal_cli.base, below the generator hierbal_codegen, below the rest
    of hierbal_cli) and between the subpackages of hierbal_cli."""
    _, edges, _ = _graph()

    def unit(m: str, depth: int) -> str:
        if depth == 1 and m.startswith("hierbal_cli.base"):
            return "hierbal_base"  # a layer of its own
        return ".".join(m.split(".")[:depth])

    for depth in (1, 2):
        pk = {}
        for m, ds in edges.items():
            a = unit(m, depth)
            pk.setdefault(a, set())
            for d in ds:
                b = unit(d, depth)
                if a != b and b.count(".") == a.count("."):
                    pk[a].add(b)
        for k in list(pk):
            pk[k] = {b for b in pk[k] if b in pk}
        assert _cycles(pk) == [], f"import cycles between packages at depth {depth}"


def test_layers():
    """hierbal_cli.base is the lowest layer: it imports nothing else of hierbal, and the generator
    imports nothing of the library but it."""
    _, edges, _ = _graph()
    for m, ds in edges.items():
        if m.startswith("hierbal_cli.base"):
            assert all(d.startswith("hierbal_cli.base") for d in ds), (m, ds)
        if m.startswith("hierbal_codegen"):
            bad = {
                d
                for d in ds
                if d.startswith("hierbal_cli") and not d.startswith("hierbal_cli.base")
            }
            assert not bad, f"{m} imports {bad}"


def test_installed_packages_listed():
    """pyproject.toml lists every package (and only those), and nothing generic is installed."""
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib

    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    found = set()
    for pkg, folder in PACKAGES.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            found.add(".".join((pkg, *init.parent.relative_to(ROOT / folder).parts)))
    assert set(cfg["packages"]) == found
    assert all(p.split(".")[0].startswith("hierbal") for p in cfg["packages"])
    assert cfg["package-dir"]["hierbal_codegen"] == "codegen"


def _heavy_modules(mods: dict[str, Path]) -> set[str]:
    """Our modules that import a HEAVY dependency at module level, directly or through another."""
    direct, internal = {}, {}
    for m, f in mods.items():
        tree = ast.parse(f.read_text())
        ext, ours = set(), set()
        for node in tree.body:
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                for t in _targets(m, f, node):
                    ext.add(t.split(".")[0])
                    while t and t not in mods:
                        t = t.rpartition(".")[0]
                    if t and t != m:
                        ours.add(t)
        direct[m], internal[m] = bool(ext & HEAVY), ours
    heavy = {m for m, d in direct.items() if d}
    while True:
        more = {m for m, ds in internal.items() if m not in heavy and ds & heavy}
        if not more:
            return heavy
        heavy |= more


def test_function_level_imports_only_for_heavy_optional_dependencies():
    mods, _, fn_imports = _graph()
    heavy = _heavy_modules(mods)
    bad = []
    for m, fn, level, names in fn_imports:
        for n in names:
            if not level and n.split(".")[0] in HEAVY | {"importlib"}:
                continue
            if level:  # a module of ours: allowed if it (or what it imports) is heavy
                base = m.split(".") if mods[m].name == "__init__.py" else m.split(".")[:-1]
                base = base[: len(base) - (level - 1)]
                target = ".".join(base + ([n] if n else []))
                if target in heavy or any(t in heavy for t in mods if t.startswith(target + ".")):
                    continue
            bad.append((m, fn, n))
    assert bad == [], bad


def test_no_library_module_imports_click():
    _, edges, _ = _graph()
    mods = _modules()
    bad = []
    for m, f in mods.items():
        if m.startswith("hierbal_cli.cli"):
            continue
        tree = ast.parse(f.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Import) and any(
                a.name.split(".")[0] == "click" for a in node.names
            ):
                bad.append(m)
            if isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "click":
                bad.append(m)
    assert bad == [], bad
