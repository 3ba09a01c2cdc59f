"""The ``hierbal`` command: one Click group, one module per subcommand (rasterio's ``rio`` style).

Commands stay thin: they parse options, resolve paths and call the library. Any
:class:`~hierbal_cli.errors.HierbalError` becomes a one-line ``Error: ...`` and exit code 2.
``-v`` shows what the library does (codegen steps and rebuild decisions, library checks, QP
relaxations and recoveries, plant contact violations), ``-vv`` more; ``-q`` silences progress bars
and summaries. A subcommand's module is imported only when that subcommand runs, so that
``hierbal --help`` starts without the numerics.
"""

from __future__ import annotations

import importlib
import logging
import signal
import sys

import click

from .. import __version__
from ..errors import HierbalError
from .signals import (
    COMMAND,
    Interrupted,
    install_handlers,
    interrupted_message,
    new_command,
    outputs_written,
)

#: subcommand -> module of hierbal_cli.cli defining ``command``
COMMANDS = {
    "codegen": "codegen",
    "simulate": "simulate",
    "experiments": "experiments",
    "analyze": "analyze",
    "bench": "bench",
    "sweep": "sweep",
}


def one_line(message: str) -> str:
    """``message`` as one printable line: control characters of user text (a newline or an escape
    in a file name) are shown escaped, as Python writes them."""
    return "".join(ch if ch.isprintable() else repr(ch)[1:-1] for ch in message)


class _Group(click.Group):
    """Loads a subcommand's module when it is asked for; turns HierbalError into ``Error:``."""

    def list_commands(self, ctx):  # noqa: ARG002 (Click's signature)
        return list(COMMANDS)

    def get_command(self, ctx, name):  # noqa: ARG002 (Click's signature)
        if name not in COMMANDS:
            return None
        COMMAND.append(name)
        return importlib.import_module(f"{__package__}.{COMMANDS[name]}").command

    def main(self, *args, **kwargs):
        """Click's main, with its usage errors (bad option values, unknown options or commands) as
        one ``Error:`` line too, naming the help to read, exit code 2."""
        kwargs["standalone_mode"] = False
        try:
            rv = super().main(*args, **kwargs)
        except click.UsageError as exc:
            if (
                type(exc).__name__ == "NoArgsIsHelpError"
            ):  # plain `hierbal`: the help, as Click shows it
                click.echo(exc.ctx.get_help(), err=True)
                sys.exit(exc.exit_code)
            where = exc.ctx.command_path if exc.ctx is not None else "hierbal"
            message = one_line(" ".join(exc.format_message().split()).rstrip("."))
            click.echo(f"Error: {message} (see `{where} --help`)", err=True)
            sys.exit(exc.exit_code)
        except click.ClickException as exc:
            click.echo(f"Error: {one_line(exc.format_message())}", err=True)
            sys.exit(exc.exit_code)
        except click.Abort:
            click.echo("Error: aborted: no output was written", err=True)
            sys.exit(1)
        sys.exit(rv if isinstance(rv, int) else 0)

    def invoke(self, ctx):
        install_handlers()  # again: CliRunner and python -m enter here
        new_command()
        try:
            return super().invoke(ctx)
        except HierbalError as exc:
            click.echo(f"Error: {one_line(str(exc))}", err=True)
            ctx.exit(exc.exit_code)
        except OSError as exc:  # writing the summary to a full disk or a closed pipe, a staged file to a full disk
            where = f" {exc.filename}" if exc.filename else ""
            done = (
                "the outputs were written before it"
                if outputs_written()
                else "no output was written"
            )
            click.echo(
                one_line(f"Error: cannot write{where}: {exc.strerror or exc}: {done}"), err=True
            )
            ctx.exit(2)
        except (KeyboardInterrupt, Interrupted) as exc:
            signum = exc.signum if isinstance(exc, Interrupted) else signal.SIGINT
            click.echo(interrupted_message(signum), err=True)
            ctx.exit(128 + signum)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="hierbal")
@click.option("-v", "--verbose", count=True, help="Show what the library does (repeat for more).")
@click.option("-q", "--quiet", count=True, help="No progress bars or summaries.")
@click.pass_context
def cli(ctx, verbose: int, quiet: int):
    """Hierarchical whole-body balancing (Henze, Dietrich, Ott, RA-L 2016)."""
    level = max(logging.DEBUG, logging.WARNING - 10 * verbose + 10 * quiet)
    logging.basicConfig(
        level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr
    )
    ctx.ensure_object(dict)
    ctx.obj["quiet"] = quiet > 0


def main():  # the console script is hierbal_cli.cli.entry:main; this one is for python -m
    """The CLI for ``python -m hierbal_cli.cli.main``."""
    cli(obj={})


if __name__ == "__main__":  # python -m hierbal_cli.cli.main
    main()
