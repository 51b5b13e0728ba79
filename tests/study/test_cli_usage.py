"""The console entry point turns Click/Typer usage errors into one line that names the value."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

CLI = [sys.executable, "-c", "from study.cli import main; main()"]


@pytest.mark.parametrize(("args", "line"), [
    (["analyze", "x", "--out", "y", "--jobs", "0"],
     "error: invalid value '0' for --jobs: Input should be greater than or equal to 1 (see `ilsa-study analyze --help`)"),
    (["init", "x", "--seed=abc"], "error: invalid value 'abc' for --seed: Input should be a valid integer"),
    (["analyze", "x", "--bogus"], "error: No such option: --bogus"),
    (["nosuchcmd"], "error: No such command 'nosuchcmd'."),
    # an empty path (an unset shell variable) is refused, not read as the current directory
    (["analyze", "x", "-o", ""], "error: invalid value '' for -o: an empty path; give a file or folder name"),
    (["analyze", "x", "--out="], "error: invalid value '' for --out: an empty path"),
    (["status", ""], "error: Invalid value for 'directory': an empty path"),
    (["init", "x", "--protocol", ""], "error: invalid value '' for --protocol: an empty path"),
    # an option without its value (the parser's own error, which carries no command context)
    (["analyze", "x", "--out"], "error: Option '--out' requires an argument. (see `ilsa-study analyze --help`)"),
])
def test_a_usage_error_is_one_line_naming_the_value_with_exit_code_2(args, line):
    r = subprocess.run(CLI + args, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert r.stdout == "" and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert r.stderr.startswith(line), r.stderr


def test_help_and_exit_codes_of_commands_pass_through(tmp_path):
    r = subprocess.run(CLI + ["analyze", "--help"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "--out" in r.stdout
    r = subprocess.run(CLI + ["verify", str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stderr.startswith("error: ") and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_every_command_summary_is_one_line_in_the_command_list():
    # the top-level `--help` lists each command's first paragraph as written: a line break inside
    # it shows up as a ragged break in the middle of the list
    from typer.main import get_command

    from study.cli import app

    for name, command in get_command(app).commands.items():
        summary = (command.help or "").strip().split("\n\n")[0]
        assert summary and "\n" not in summary, (name, summary)


def test_a_commands_help_keeps_no_line_break_of_its_docstring():
    # Typer keeps a docstring's line breaks after the first paragraph, which cut the help's
    # sentences at the source's line ends ("... on the same" / "layout sequence ..."); each
    # paragraph is one line, so the help wraps it to the terminal
    from typer.main import get_command

    from study.cli import app

    for name, command in get_command(app).commands.items():
        for para in (command.help or "").split("\n\n"):
            assert para.strip() and "\n" not in para, (name, para)
    r = subprocess.run(CLI + ["ablation", "--help"], capture_output=True, text=True, timeout=120,
                       env={**os.environ, "COLUMNS": "200"})
    assert "in each experiment, on the same layout sequence within an experiment." in r.stdout, r.stdout


def test_version_option_prints_the_installed_version_and_exits_0():
    from study.management import software_version

    r = subprocess.run([sys.executable, "-m", "study.cli", "--version"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == f"ilsa-study {software_version()}", (r.stdout, r.stderr)


def test_a_participant_id_with_a_trailing_newline_is_refused_not_given_a_folder(tmp_path):
    # `--id $'P3KX7QF\n'` (a pasted line): a `$`-anchored pattern let the newline through, and the
    # participant got a second folder that status, sessions and analyze took for another one
    from tests.study.test_commands import init_teleop_study, invoke

    from ilsa.exceptions import StudyError

    d = init_teleop_study(tmp_path)
    with pytest.raises(StudyError, match=r"participant ID 'P3KX7QF\\n' is not of the form P \+ 6 characters"):
        invoke("enroll", d, "--staff", "AB", "--id", "P3KX7QF\n")  # `main` makes it one line, exit 2
    assert not (d / "participants").exists() or not any((d / "participants").iterdir())
    assert invoke("enroll", d, "--staff", "AB", "--id", "P3KX7QF").exit_code == 0
