"""The `ilsa-study` command line.

Commands live in `study.commands.*` (one module per area); each parses its options and hands off
to the library. Every `IlsaError` becomes a one-line message on stderr with exit code 2.
"""

from __future__ import annotations

import sys

import typer

from ilsa.exceptions import IlsaError

app = typer.Typer(
    name="ilsa-study",
    help="Run and analyse shared-autonomy user studies with ILSA.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)

# Registration happens on import; keep these imports below `app`.
from study.commands import analysis_cmds, learning, pipeline_cmds, study_cmds  # noqa: E402,F401


def main() -> None:
    """Console-script entry point."""
    try:
        app()
    except IlsaError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        sys.exit(130)
    except OSError as e:  # the file system refused (permissions, a file where a folder belongs): one line
        where = f"{e.filename}: " if e.filename else ""
        print(f"error: {where}{e.strerror or e}", file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":  # `python -m study.cli`: the commands registered on `study.cli.app`
    from study.cli import main as _main

    _main()
