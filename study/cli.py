"""The `ilsa-study` command line.

Commands live in `study.commands.*` (one module per area); each parses its options and hands off
to the library. Every error is one line on stderr (`main`): a usage error or an `IlsaError` exits
2, a file-system refusal (`OSError`) 1, a Ctrl-C 130.
"""

from __future__ import annotations

import inspect
import signal
import sys
import threading
from pathlib import Path
from typing import Annotated

import typer

from ilsa.exceptions import IlsaError

app = typer.Typer(
    name="ilsa-study",
    help="Run and analyse shared-autonomy user studies with ILSA.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)


def _print_version(value: bool) -> None:
    if value:
        from study.management import software_version

        typer.echo(f"ilsa-study {software_version()}")
        raise typer.Exit()


@app.callback()
def _options(
    version: Annotated[bool, typer.Option("--version", callback=_print_version, is_eager=True,
                                          help="Print the version and exit.")] = False,
) -> None:
    """Run and analyse shared-autonomy user studies with ILSA."""


def nonempty_path(value: str | Path) -> Path:
    """Typer parser of every path argument and option: an empty string (an unset shell variable,
    `--out "$OUT"`) is refused instead of read as the current directory."""
    if isinstance(value, Path):
        return value
    if value == "":
        raise typer.BadParameter("an empty path; give a file or folder name")
    return Path(value)


_interrupt_said = False  # a command said what its interruption kept (`interrupted`); `main` adds nothing


def interrupted(message: str) -> typer.Exit:
    """The exit of a command stopped by Ctrl-C or SIGTERM: `message` (what was kept, how to go on)
    as one line on stderr, exit code 130. Commands that say nothing get a plain "interrupted" from
    `main` (Typer turns a KeyboardInterrupt into a silent exit 130 before `main` sees it)."""
    global _interrupt_said
    typer.echo(f"interrupted: {message}", err=True)
    _interrupt_said = True
    return typer.Exit(130)


# Registration happens on import; keep these imports below `app`.
from study.commands import analysis_cmds, learning, pipeline_cmds, study_cmds  # noqa: E402,F401


def _flowed(doc: str) -> str:
    """A command's docstring as its --help text: each paragraph on one line. Typer keeps a
    docstring's line breaks inside the paragraphs after the first, which cut the help's sentences
    at the source's line ends; the help's own wrapping then fits them to the terminal."""
    return "\n\n".join(" ".join(line.strip() for line in para.splitlines()) for para in doc.split("\n\n"))


for _command in app.registered_commands:
    if _command.help is None and _command.callback is not None and _command.callback.__doc__:
        _command.help = _flowed(inspect.cleandoc(_command.callback.__doc__))


def _given_value(opts: list[str], argv: list[str]) -> tuple[str, str] | None:
    """(spelling, value) given on the command line for an option spelled any of `opts` (the last wins)."""
    found = None
    for i, tok in enumerate(argv):
        for o in opts:
            if tok == o and i + 1 < len(argv):
                found = (o, argv[i + 1])
            elif tok.startswith(o + "="):
                found = (o, tok[len(o) + 1:])
    return found


def usage_line(e: Exception, argv: list[str]) -> str:
    """A Click/Typer usage error as one line, naming the value given and where to read more."""
    ctx = getattr(e, "ctx", None)
    where = f" (see `{ctx.command_path} --help`)" if ctx is not None else ""
    if ctx is None and argv:  # the parser's own errors (an option without its value) carry no context
        names = getattr(typer.main.get_command(app), "commands", {})
        where = f" (see `ilsa-study {argv[0]} --help`)" if argv[0] in names else ""
    param = getattr(e, "param", None)
    opts = list(getattr(param, "opts", None) or [])
    given = _given_value(opts, argv) if opts and getattr(param, "param_type_name", "") == "option" else None
    if given is not None and hasattr(e, "message"):
        return f"error: invalid value {given[1]!r} for {given[0]}: {e.message}{where}"
    return f"error: {e.format_message()}{where}"  # type: ignore[attr-defined]


def _exit_interrupted() -> None:
    """Exit 130 once the command has stopped on an interrupt. A Ctrl-C pressed again now (the
    terminal sends each to the whole job) is ignored: it would turn the exit into a death by SIGINT
    after the command had said what was kept and how to go on."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    sys.exit(130)


def main() -> None:
    """Console-script entry point: every error is one line on stderr (usage errors and
    `IlsaError` exit 2, file-system refusals 1, an interrupt 130)."""
    global _interrupt_said
    _interrupt_said = False
    try:
        rv = app(prog_name="ilsa-study", standalone_mode=False)
        if rv == 130:
            if not _interrupt_said:  # Typer's exit for a Ctrl-C the command did not report
                print("interrupted", file=sys.stderr)
            _exit_interrupted()
        sys.exit(rv if isinstance(rv, int) else 0)
    except typer.Abort:
        print("interrupted", file=sys.stderr)
        _exit_interrupted()
    except typer.TyperException as e:  # Click's usage errors (bad option, value, missing argument)
        if type(e).__name__ == "NoArgsIsHelpError":  # `ilsa-study` alone: the help, as Typer shows it
            e.show()  # type: ignore[attr-defined]
            sys.exit(2)
        if not hasattr(e, "format_message"):
            raise
        print(usage_line(e, sys.argv[1:]), file=sys.stderr)
        sys.exit(getattr(e, "exit_code", 2))
    except IlsaError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        _exit_interrupted()
    except OSError as e:  # the file system refused (permissions, a file where a folder belongs): one line
        where = f"{e.filename}: " if e.filename else ""
        print(f"error: {where}{e.strerror or e}", file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":  # `python -m study.cli`: the commands registered on `study.cli.app`
    from study.cli import main as _main

    _main()
