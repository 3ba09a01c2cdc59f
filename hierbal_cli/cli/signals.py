"""Signal handling of the ``hierbal`` command, shared by its entry point and its Click group.

SIGTERM and SIGHUP raise :class:`Interrupted` (SIGINT raises ``KeyboardInterrupt``), so a signal
unwinds the command like Ctrl-C and its staged outputs are removed on the way out.
"""

from __future__ import annotations

import signal
import sys


class Interrupted(BaseException):
    """SIGTERM or SIGHUP during a command: unwinds like Ctrl-C, so staged outputs are removed."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def on_signal(signum, _frame):
    """The handler of SIGINT, SIGTERM and SIGHUP: raise :class:`Interrupted`."""
    raise Interrupted(signum)


def install_handlers() -> None:
    """A signal ignored by whoever started the command stays ignored (``nohup`` ignores SIGHUP,
    a shell's background job SIGINT)."""
    for sig, handler in (
        (signal.SIGINT, signal.default_int_handler),
        (signal.SIGTERM, on_signal),
        (signal.SIGHUP, on_signal),
    ):
        if signal.getsignal(sig) is not signal.SIG_IGN:
            signal.signal(sig, handler)


#: the subcommand being run (set when its module is loaded)
COMMAND: list[str] = []


def new_command() -> None:
    """Forget the outputs of an earlier command of this process."""
    files = sys.modules.get("hierbal_cli.io.files")
    if files is not None:
        files.forget_outputs_written()


def outputs_written() -> bool:
    """Whether this command has put its outputs in place (without importing the numerics)."""
    files = sys.modules.get("hierbal_cli.io.files")
    return files is not None and files.outputs_written()


def interrupted_message(signum: int) -> str:
    """The ``Error: interrupted by ...`` line for ``signum``, saying what was left."""
    done = outputs_written()
    if COMMAND[-1:] == ["codegen"]:
        what = "the generated sources or the build may be incomplete: the next `hierbal codegen` repairs them"
    elif COMMAND[-1:] == ["sweep"]:
        what = (
            "the runs finished so far are kept in the --out folder's results; run the same "
            "command with --resume to make the rest"
        )
    else:
        what = "the outputs were written before it" if done else "no output was written"
    return f"Error: interrupted by {signal.Signals(signum).name}: {what}"
