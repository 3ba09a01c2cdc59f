"""The root of hierbal's exceptions, and the code-generation stage's own.

The root lives here, in the lowest layer that every other one imports (codegen holds the
contract), so that codegen needs nothing from :mod:`hierbal_cli`; :mod:`hierbal_cli.errors`
re-exports it with the exceptions of the other stages.
"""

from __future__ import annotations


class HierbalError(Exception):
    """Base class of every error hierbal raises on purpose (the CLI turns it into exit code 2).
    Every message names the problem and the fix, on one line."""

    exit_code = 2


class BuildError(HierbalError):
    """Code generation or the CMake build failed, or a tool it needs is missing."""
