"""Where hierbal's own resources live: a source checkout, or the installed share folder.

An editable install or a checkout uses the checkout itself (``models/``, ``csrc/``,
``CMakeLists.txt``, ``generated/``). A plain ``pip install .`` copies those resources to
``<prefix>/share/hierbal/``. Decided when asked (no import-time state); where one model's
generated sources and build go is :func:`hierbal_cli.model.resources.workspace`.
"""

from __future__ import annotations

import sys
from pathlib import Path


def project_root() -> Path:
    """The folder holding ``CMakeLists.txt``, ``csrc/``, ``models/`` and ``generated/``."""
    checkout = Path(__file__).resolve().parents[2]  # hierbal_cli/base/paths.py
    if (checkout / "CMakeLists.txt").is_file() and (checkout / "models").is_dir():
        return checkout
    for prefix in (sys.prefix, sys.base_prefix):
        share = Path(prefix) / "share" / "hierbal"
        if (share / "CMakeLists.txt").is_file():
            return share
    return checkout
