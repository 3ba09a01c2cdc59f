"""The ``hierbal`` console script: signals handled from the first instant to the last.

The handlers of :mod:`.signals` are installed before the numerics are imported, so a signal during
start-up is one ``Error:`` line too. Once the command has returned, everything it writes has been
written and closed; the process then ends with :func:`os._exit`, so that a signal during the
interpreter's teardown (Rerun's threads take a few hundred ms to stop) cannot kill it with a
signal's status after a successful run.
"""

from __future__ import annotations

import os
import signal
import sys

from .signals import Interrupted, install_handlers, interrupted_message


def _interrupted(exc: BaseException) -> int:
    signum = exc.signum if isinstance(exc, Interrupted) else signal.SIGINT
    print(interrupted_message(signum), file=sys.stderr)
    return 128 + signum


def _exit(code: int) -> None:
    for sig in (
        signal.SIGINT,
        signal.SIGTERM,
        signal.SIGHUP,
    ):  # the command is over: let nothing cut the exit
        signal.signal(sig, signal.SIG_IGN)
    for stream in (sys.stdout, sys.stderr):
        if stream is None:  # started with the stream closed: nothing was asked of it
            continue
        try:
            stream.flush()
        except (
            OSError,
            ValueError,
            AttributeError,
        ):  # a full disk, a closed pipe, no stream at all
            code = code or 2
    os._exit(code)


install_handlers()
try:
    from .main import cli
except (KeyboardInterrupt, Interrupted) as _exc:  # a signal while the numerics load
    _exit(_interrupted(_exc))


def main() -> None:
    """The ``hierbal`` console script: the CLI with the signal handlers and exit codes."""
    install_handlers()
    try:
        cli(obj={})
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        if not isinstance(exc.code, (int, type(None))):
            print(exc.code, file=sys.stderr)
    except (KeyboardInterrupt, Interrupted) as exc:
        code = _interrupted(exc)
    _exit(code)


if __name__ == "__main__":  # python -m hierbal_cli.cli.entry
    main()
