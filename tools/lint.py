"""The static checks that CI runs before the tests: ruff (lint and format), mypy, vulture.

    python tools/lint.py          # all four, from the checkout's root; exit 1 if any fails
    python tools/lint.py --fix    # let ruff fix and format first

mypy checks the package ``hierbal_codegen`` from its folder ``codegen/`` through a link in a
temporary folder (the folder's name is not the package's, which mypy cannot map by itself).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
VULTURE = ["hierbal_cli", "codegen", "tests", "tools", "--min-confidence", "60"]


def _run(label: str, cmd: list[str], env: dict | None = None) -> bool:
    print(f"== {label}: {' '.join(cmd)}", flush=True)
    ok = subprocess.run(cmd, cwd=ROOT, env=env, check=False).returncode == 0
    print(f"== {label}: {'ok' if ok else 'FAILED'}", flush=True)
    return ok


def main(argv: list[str]) -> int:
    """Run the checks; the exit code is 1 if any failed."""
    py = sys.executable
    results = []
    if "--fix" in argv:
        _run("ruff fix", [py, "-m", "ruff", "check", "--fix", "."])
        _run("ruff format", [py, "-m", "ruff", "format", "."])
    results.append(_run("ruff check", [py, "-m", "ruff", "check", "."]))
    results.append(_run("ruff format", [py, "-m", "ruff", "format", "--check", "."]))
    with tempfile.TemporaryDirectory() as tmp:
        os.symlink(ROOT / "codegen", Path(tmp) / "hierbal_codegen")
        env = dict(os.environ, MYPYPATH=tmp)
        mypy = [py, "-m", "mypy", "-p", "hierbal_cli", "-p", "hierbal_codegen"]
        results.append(_run("mypy", mypy, env=env))
    results.append(_run("vulture", [py, "-m", "vulture", *VULTURE]))
    return 0 if all(results) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
