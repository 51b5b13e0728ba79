"""What a study coordinator new to the tool meets at the terminal: an interrupted init, a mistyped
participant ID, Ctrl-C at a prompt, a participant's corrections in `audit`."""

from __future__ import annotations

import sys

import pytest

from study import cli
from tests.study.test_commands import teleop_protocol


def run_main(monkeypatch, *args: str) -> int:
    """`ilsa-study ARGS` through the console-script entry point; its exit code."""
    monkeypatch.setattr(sys, "argv", ["ilsa-study", *map(str, args)])
    with pytest.raises(SystemExit) as e:
        cli.main()
    return e.value.code


def test_an_interrupted_init_says_so_in_one_line_and_exits_130(tmp_path, monkeypatch, capsys):
    import study.management

    def interrupted(*a, **k):
        raise KeyboardInterrupt  # Ctrl-C during pretraining (SIGTERM is raised as one too)

    monkeypatch.setattr(study.management, "init_study", interrupted)
    d = tmp_path / "study"
    assert run_main(monkeypatch, "init", d, "--protocol", teleop_protocol(tmp_path)) == 130
    err = capsys.readouterr().err
    assert err.startswith("interrupted: init of ") and "nothing of it was kept" in err and err.count("\n") == 1


@pytest.mark.parametrize("pid", ["PNOPE12", "pcbz6cu", "PI00000"])
def test_a_mistyped_participant_id_is_told_what_an_id_may_hold(tmp_path, monkeypatch, capsys, pid):
    # "PNOPE12" is P + 6 characters: the message said it was not, without naming the O as the fault
    from tests.study.test_commands import init_teleop_study

    d = init_teleop_study(tmp_path)
    capsys.readouterr()
    assert run_main(monkeypatch, "session", d, "--participant", pid) == 2
    err = capsys.readouterr().err
    assert err == (f"error: participant ID {pid!r} is not of the form P + 6 characters, each a digit 0-9 or an "
                   "upper-case letter A-Z other than I and O (e.g. P7K2M9Q)\n")


@pytest.mark.parametrize("ask", ["_input_prompt", "_input_ask"])
def test_ctrl_c_at_a_prompt_ends_its_line_so_the_interrupted_message_stands_alone(monkeypatch, capsys, ask):
    # it read "... q = stop > ^Cinterrupted: session of P... interrupted; ..."
    import builtins

    from study import session

    def ctrl_c(prompt=""):
        print(prompt, end="")
        raise KeyboardInterrupt

    monkeypatch.setattr(builtins, "input", ctrl_c)
    with pytest.raises(KeyboardInterrupt):
        getattr(session, ask)(*(["start > "] if ask == "_input_prompt" else ["feel_in_control", "I felt in control."]))
    assert capsys.readouterr().out.endswith("\n")


def test_audit_of_a_participant_shows_the_corrections_of_its_events(tmp_path):
    # a correction event names the event it corrects, not the participant: `audit --participant P`
    # left out that P's deviation had been corrected, and showed "-" as its participant
    from tests.study.test_commands import init_teleop_study, invoke, runner
    from study.cli import app

    d = init_teleop_study(tmp_path)
    pid = invoke("enroll", d, "--staff", "AB").output.strip().splitlines()[-1]
    seq = int(invoke("deviation", d, "--participant", pid, "--kind", "technical", "--note", "cable").output.split()[-1][:-1])
    assert invoke("correction", d, "--event", seq, "--reason", "it was the participant",
                  "--set", "kind=participant").exit_code == 0
    r = runner.invoke(app, ["audit", str(d), "--participant", pid], env={"COLUMNS": "200"}, catch_exceptions=False)
    rows = [line for line in r.output.splitlines() if "│ correction" in line]
    assert r.exit_code == 0 and len(rows) == 1 and pid in rows[0] and f"corrects_seq={seq}" in rows[0]
    r = runner.invoke(app, ["audit", str(d), "--type", "correction"], env={"COLUMNS": "200"}, catch_exceptions=False)
    assert pid in r.output


def test_a_command_interrupted_without_its_own_message_still_says_interrupted(tmp_path, monkeypatch, capsys):
    # Typer turns the KeyboardInterrupt into a plain exit 130 before `main` sees it: `analyze`
    # stopped by Ctrl-C exited silently
    import analysis

    def ctrl_c(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(analysis, "analyze", ctrl_c)
    d = tmp_path / "study"
    d.mkdir()
    assert run_main(monkeypatch, "analyze", d, "--out", tmp_path / "out") == 130
    assert capsys.readouterr().err == "interrupted\n"
    # a command that said what its interruption kept gets no second line, and the next run starts clean
    import study.management

    monkeypatch.setattr(study.management, "init_study", ctrl_c)
    assert run_main(monkeypatch, "init", tmp_path / "s2", "--protocol", teleop_protocol(tmp_path)) == 130
    assert capsys.readouterr().err.count("\n") == 1
