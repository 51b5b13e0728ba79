"""A session whose terminal hangs up (SIGHUP: a dropped ssh connection, a closed terminal window)
stops as on Ctrl-C: the trial in flight is closed as an aborted attempt (its log and its Rerun
recording say so), the session's end is recorded with the signal, and the process exits 130 even
though its terminal is gone. Under `nohup` the session goes on."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import uuid
from pathlib import Path

import pytest

from ilsa.exceptions import DataError
from study.logs.mcap_log import read_trial
from tests.study.test_commands import init_teleop_study, invoke

ROOT = Path(__file__).resolve().parents[2]
CLI = [sys.executable, "-c", "from study.cli import main; main()"]

# Run in tmux as the terminal's own process, as a login shell would be: the session is its child on
# the same terminal. When the terminal hangs up the kernel signals this process (the session
# leader), which passes SIGHUP on to its job as a shell does, then records the job's exit code.
WRAPPER = textwrap.dedent("""
    import json, os, signal, subprocess, sys
    rc_file, cmd = sys.argv[1], json.loads(sys.argv[2])
    child = subprocess.Popen(cmd, cwd={root!r})
    signal.signal(signal.SIGHUP, lambda *_: child.send_signal(signal.SIGHUP))
    rc = child.wait()
    with open(rc_file + ".tmp", "w") as f:
        f.write(str(rc))
    os.replace(rc_file + ".tmp", rc_file)
""")


def _wait_for(cond, timeout: float, what: str) -> None:
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.1)


def _keyboard_session_in_tmux(tmp: Path, d: Path, pid: str) -> tuple[str, Path]:
    """`ilsa-study session D --participant PID --operator keyboard` as the job of a tmux terminal's
    shell (`WRAPPER`): the tmux session's name, and the file its exit code is written to."""
    wrapper = tmp / "wrapper.py"
    wrapper.write_text(WRAPPER.format(root=str(ROOT)))
    rc_file = tmp / "rc"
    cmd = [*CLI, "session", str(d), "--participant", pid, "--operator", "keyboard"]
    tmux = f"ilsa-hup-{uuid.uuid4().hex[:8]}"
    subprocess.run(["tmux", "new-session", "-d", "-s", tmux, "-x", "200", "-y", "30",
                    f"{sys.executable} {wrapper} {rc_file} '{json.dumps(cmd)}'"], check=True)
    return tmux, rc_file


def _hung_up_exit(d: Path, pid: str, rc_file: Path) -> dict:
    """After the tmux terminal was killed: the session exited 130, as for Ctrl-C (its last message
    went to a terminal that was gone and did not fail the exit), and its last audit event records
    its end. The input fails (EIO or end of file) at the hang-up, often before the SIGHUP arrives:
    either stops it. Returns that event."""
    _wait_for(rc_file.exists, 60, "the session's exit")
    assert rc_file.read_text() == "130"
    end = _events(d)[-1]
    assert end["type"] == "session_end" and end["data"] in (
        {"participant": pid, "status": "interrupted", "cause": "SIGHUP"},
        {"participant": pid, "status": "interrupted", "cause": "terminal hung up"})
    return end


def _pane(tmux: str) -> str:
    return subprocess.run(["tmux", "capture-pane", "-p", "-t", tmux], capture_output=True, text=True).stdout


def _events(d: Path) -> list[dict]:
    return [json.loads(line) for line in (d / "audit.jsonl").read_text().splitlines()]


def _rrd_texts(rrd: Path) -> list[str]:
    from rerun.chunk import RrdReader

    texts: list[str] = []
    for chunk in RrdReader(rrd).store().stream():
        if str(chunk.entity_path) == "/events":
            cols = chunk.to_record_batch().to_pydict()
            [key] = [k for k in cols if k.endswith("TextLog:text")]
            texts += [str(v[0]) for v in cols[key]]
    return texts


@pytest.mark.skipif(shutil.which("tmux") is None, reason="tmux is not installed")
@pytest.mark.timeout(180)
def test_a_keyboard_session_whose_terminal_hangs_up_closes_its_trial_and_records_its_end(tmp_path):
    d = init_teleop_study(tmp_path, timeout=60.0, rerun=True)
    pid = invoke("enroll", d).output.strip().splitlines()[-1]
    tmux, rc_file = _keyboard_session_in_tmux(tmp_path, d, pid)
    trial1 = d / "participants" / pid / "trials" / "teleop" / "cereal" / "trial1.mcap"
    try:
        _wait_for(lambda: "Enter = start" in _pane(tmux), 60, "the first trial's prompt")
        subprocess.run(["tmux", "send-keys", "-t", tmux, "Enter"], check=True)
        _wait_for(lambda: trial1.exists() and trial1.stat().st_size > 5_000, 60, "the first trial's log")
        time.sleep(0.5)
    finally:
        subprocess.run(["tmux", "kill-session", "-t", tmux], capture_output=True)  # the terminal hangs up
    end = _hung_up_exit(d, pid, rc_file)
    log = read_trial(trial1)  # closed, not cut: every step the trial ran is readable
    assert log.aborted and log.summary is None and len(log.steps) > 0
    said = {"SIGHUP": "trial aborted: KeyboardInterrupt (SIGHUP)",
            "terminal hung up": "trial aborted: TerminalHungUp (terminal hung up)"}[end["data"]["cause"]]
    assert said in [t for _, t in log.events]
    assert said in _rrd_texts(trial1.with_suffix(".rrd"))  # the recording ends with it too
    st = json.loads((d / "participants" / pid / "state.json").read_text())
    assert st["status"] == "in_progress" and all(not b["completed"] for b in st["blocks"])
    assert invoke("verify", d).exit_code == 0


def _paced_session(d: Path, pid: str, tmp: Path, **popen) -> tuple[subprocess.Popen, Path]:
    """A simulated session at 5x real time, its output to files (not a terminal)."""
    out, err = open(tmp / "out.txt", "w"), open(tmp / "err.txt", "w")
    proc = subprocess.Popen([*CLI, "session", str(d), "--participant", pid, "--operator", "sim", "--pace", "5"],
                            cwd=ROOT, stdout=out, stderr=err, stdin=subprocess.DEVNULL, **popen)
    out.close()
    err.close()
    return proc, d / "participants" / pid / "trials" / "teleop" / "cereal" / "trial1.mcap"


@pytest.mark.timeout(180)
def test_sighup_to_a_session_writing_to_files_keeps_its_message_there(tmp_path):
    # a session whose output goes to files (`> session.log 2>&1`) is stopped by SIGHUP all the same,
    # and its files still get the last message: only a terminal is detached
    d = init_teleop_study(tmp_path, timeout=60.0)
    pid = invoke("enroll", d).output.strip().splitlines()[-1]
    proc, trial1 = _paced_session(d, pid, tmp_path)
    _wait_for(lambda: trial1.exists() and trial1.stat().st_size > 5_000 or proc.poll() is not None, 120,
              "the first trial's log")
    proc.send_signal(signal.SIGHUP)
    assert proc.wait(timeout=60) == 130
    err = (tmp_path / "err.txt").read_text()
    last = err.strip().splitlines()[-1]  # after the progress lines
    assert last.startswith("interrupted: session of ") and last.endswith("--resume`") and "Traceback" not in err
    assert _events(d)[-1]["data"]["cause"] == "SIGHUP"
    assert read_trial(trial1).aborted


@pytest.mark.timeout(180)
def test_under_nohup_a_hangup_does_not_stop_the_session(tmp_path):
    d = init_teleop_study(tmp_path, timeout=60.0)
    pid = invoke("enroll", d).output.strip().splitlines()[-1]
    proc, trial1 = _paced_session(d, pid, tmp_path,
                                  preexec_fn=lambda: signal.signal(signal.SIGHUP, signal.SIG_IGN))  # as nohup does
    try:
        _wait_for(lambda: trial1.exists() and trial1.stat().st_size > 5_000 or proc.poll() is not None, 120,
                  "the first trial's log")
        proc.send_signal(signal.SIGHUP)
        time.sleep(1.0)
        assert proc.poll() is None  # still running
        assert [e["type"] for e in _events(d)][-1] == "trial_start"
    finally:
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=60)
    assert rc == 130 and _events(d)[-1]["data"]["cause"] == "SIGTERM"


def test_the_first_signal_is_the_one_recorded():
    from study import session as S

    S._interrupted, S._interrupt_cause, S._raised = False, None, False
    try:
        with pytest.raises(KeyboardInterrupt):
            S._raise_interrupt(signal.SIGTERM, None)
        S._raise_interrupt(signal.SIGINT, None)  # latched, not raised again
        assert S._interrupted_end("P") == {"participant": "P", "status": "interrupted", "cause": "SIGTERM"}
    finally:
        S._interrupted, S._interrupt_cause, S._raised = False, None, False
    assert S._interrupted_end("P") == {"participant": "P", "status": "interrupted"}  # a stop without a signal
    assert signal.SIGHUP in S.interrupt_signals()
    old = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        assert signal.SIGHUP not in S.interrupt_signals() and signal.SIGTERM in S.interrupt_signals()
    finally:
        signal.signal(signal.SIGHUP, old)


def test_a_keyboard_whose_terminal_closes_mid_trial_raises_terminal_hung_up():
    import io
    import pty

    from ilsa.exceptions import TerminalHungUp
    from ilsa.operators import KeyboardOperator

    class _Task:
        name, phase_names = "cereal", ()

    m, s = pty.openpty()
    op = KeyboardOperator(fd=s, out=io.StringIO(), realtime=False, status=False)
    try:
        op.reset(_Task(), None, "teleop", 0.05)
        os.write(m, b"w")
        time.sleep(0.05)
        assert op.act(None, None, None).translation[0] == 1.0  # a key still moves it
        os.close(m)  # the terminal's other end goes: a dropped ssh connection
        with pytest.raises(TerminalHungUp, match="the keyboard's terminal"):
            for _ in range(3):
                op.act(None, None, None)
    finally:
        try:
            op.close()
        except Exception:  # noqa: BLE001 - restoring a terminal that is gone may fail
            pass
        os.close(s)


def parallel_simulate_under_way(tmp: Path, participants: int) -> tuple[Path, subprocess.Popen, list[int]]:
    """`simulate --jobs 2` of a new teleoperation study, in its own process group, once two of its
    sessions are writing trials: (study, the process, its child processes)."""
    from tests.study.test_pretraining import children_of
    from tests.study.test_resume import _wait_for as _wait_for_proc

    d = init_teleop_study(tmp, timeout=30.0)
    proc = subprocess.Popen([*CLI, "simulate", str(d), "--participants", str(participants), "--jobs", "2"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True,
                            start_new_session=True)
    _wait_for_proc(lambda: sum(p.stat().st_size > 5_000 for p in d.glob("participants/*/trials/**/*.mcap")) >= 2,
                   120, proc)
    return d, proc, children_of(proc.pid)


@pytest.mark.timeout(300)
@pytest.mark.parametrize("to_group", [False, True], ids=["parent", "process-group"])
def test_a_hangup_stops_a_parallel_simulate_and_each_session_records_it(tmp_path, to_group):
    # `simulate --jobs 2` over ssh: the dropped connection's SIGHUP reaches the parent (`kill -HUP`)
    # or, relayed by the shell, the whole job (the parent and its session processes), and the parent
    # passes it on as well: each session stops once, closes its trial and records SIGHUP
    from study.logs.mcap_log import iter_trial_logs
    from tests.study.test_pretraining import all_gone

    d, proc, kids = parallel_simulate_under_way(tmp_path, participants=2)
    if to_group:
        os.killpg(proc.pid, signal.SIGHUP)
    else:
        proc.send_signal(signal.SIGHUP)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "Traceback" not in err, err
    assert err.strip().splitlines()[-1].startswith("interrupted: ") and "--participants 0" in err, err
    assert all_gone(kids, within_s=30)
    ends = [e["data"] for e in _events(d) if e["type"] == "session_end"]
    assert len(ends) == 2 and all(e == {**e, "status": "interrupted", "cause": "SIGHUP"} for e in ends), ends
    unfinished = []
    for p in iter_trial_logs(d):
        try:
            log = read_trial(p, recover=True)
        except DataError as e:  # the signal came as the file was made: no step was in it yet
            assert "before its first complete chunk" in str(e)
            unfinished.append(p.parts[-5])
            continue
        assert log.summary is not None or log.aborted
        if log.aborted:
            unfinished.append(log.metadata["participant"])
    assert len(unfinished) == len(set(unfinished))  # at most the one in flight in each session


def test_an_input_device_that_fails_mid_trial_keeps_the_trial_and_says_how_to_go_on(tmp_path, monkeypatch, capsys):
    # a gamepad unplugged mid-trial (OperatorError from its act): one line with --resume, exit 1,
    # the trial kept as an aborted attempt, the session's end recorded with the cause; --resume reruns it
    from ilsa.exceptions import OperatorError
    from study import session as S
    from tests.study.test_bad_input_review20 import run_main

    d = init_teleop_study(tmp_path, timeout=20.0)
    pid = invoke("enroll", d).output.strip().splitlines()[-1]
    real = S.make_operator

    class Unplugged:
        def __init__(self, inner):
            self.inner, self.steps = inner, 0

        def __getattr__(self, name):
            return getattr(self.inner, name)

        def act(self, *a, **kw):
            self.steps += 1
            if self.steps > 30:
                raise OperatorError("the gamepad (Fake Pad, index 0) was disconnected; reconnect it")
            return self.inner.act(*a, **kw)

    monkeypatch.setattr(S, "make_operator", lambda kind, seed: Unplugged(real(kind, seed)))
    code, err = run_main(monkeypatch, capsys, "session", d, "--participant", pid, "--operator", "sim")
    last = err.strip().splitlines()[-1]
    assert code == 1 and "Traceback" not in err
    assert last == ("error: the gamepad (Fake Pad, index 0) was disconnected; reconnect it; the trial in flight "
                    f"is kept as an aborted attempt; continue with `ilsa-study session {d} --participant {pid} --resume`")
    end = _events(d)[-1]
    assert end["type"] == "session_end" and end["data"]["cause"].startswith("operator failed: the gamepad")
    trial1 = d / "participants" / pid / "trials" / "teleop" / "cereal" / "trial1.mcap"
    assert read_trial(trial1, recover=True).aborted
    monkeypatch.setattr(S, "make_operator", real)
    code, err = run_main(monkeypatch, capsys, "session", d, "--participant", pid, "--resume")
    assert code == 0, err


def test_a_signal_as_the_trial_log_is_created_leaves_a_closed_aborted_log_not_a_stub(tmp_path, monkeypatch, capsys):
    # the interrupts are held while the file is made and let go where the trial's clean-up closes it;
    # before, a SIGTERM there left a 45-byte file that no reader could open
    from study import session as S
    from tests.study.test_bad_input_review20 import run_main

    d = init_teleop_study(tmp_path, timeout=20.0)
    pid = invoke("enroll", d).output.strip().splitlines()[-1]

    class SignalledAsMade(S.TrialLogger):
        def __init__(self, *a, **kw):
            os.kill(os.getpid(), signal.SIGTERM)  # arrives as the log is being made
            time.sleep(0.02)  # the handler has run (in the main thread, whichever thread got the signal)
            super().__init__(*a, **kw)

    monkeypatch.setattr(S, "TrialLogger", SignalledAsMade)
    code, err = run_main(monkeypatch, capsys, "session", d, "--participant", pid, "--operator", "sim")
    assert code == 130 and "Traceback" not in err, err
    log = read_trial(d / "participants" / pid / "trials" / "teleop" / "cereal" / "trial1.mcap")
    assert log.aborted and log.steps == [] and log.metadata["participant"] == pid
    assert [text for _, text in log.events][-1] == "trial aborted: KeyboardInterrupt (SIGTERM)"
    assert _events(d)[-1]["data"]["cause"] == "SIGTERM"
    assert signal.getsignal(signal.SIGTERM) is not S._raise_interrupt  # the handlers are given back
    assert S._deferred == 0


def test_a_second_signal_is_latched_not_raised_and_a_deferred_one_waits_for_the_check():
    from study import session as S

    S._interrupted, S._interrupt_cause, S._raised = False, None, False
    try:
        with S._interrupts_deferred():
            S._raise_interrupt(signal.SIGTERM, None)  # latched only
        assert S._interrupted and S._interrupt_cause == "SIGTERM"
        with pytest.raises(KeyboardInterrupt):
            S._check_interrupt()  # the stop is raised here
        S._raise_interrupt(signal.SIGINT, None)  # a second signal: the stop's clean-up is not cut short
        assert S._interrupt_cause == "SIGTERM"
        S._interrupted, S._interrupt_cause, S._raised = False, None, False
        with pytest.raises(KeyboardInterrupt):
            S._raise_interrupt(signal.SIGINT, None)  # the first, outside a deferred block: raised
        S._raise_interrupt(signal.SIGTERM, None)  # the next: latched only
        assert S._interrupt_cause == "SIGINT"
    finally:
        S._interrupted, S._interrupt_cause, S._raised = False, None, False


def test_end_of_input_at_the_prompt_of_a_hung_up_terminal_is_a_hang_up_not_no_input(monkeypatch):
    # the prompt's input() sees end of file before the SIGHUP comes; writing the newline then fails
    # with EIO. Before, that OSError escaped the session and its end was never recorded
    import builtins

    from ilsa.exceptions import TerminalHungUp
    from study import session as S

    def eof(_text):
        raise EOFError

    def eio(*a, **kw):
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(builtins, "input", eof)
    monkeypatch.setattr(builtins, "print", eio)
    monkeypatch.setattr(S, "_terminal_outputs", ())
    S._interrupted, S._interrupt_cause, S._hung_up = False, None, False
    try:
        with pytest.raises(TerminalHungUp):
            S._input_prompt("> ")
        assert S._interrupt_cause == "terminal hung up" and S._hung_up
    finally:
        S._interrupted, S._interrupt_cause, S._hung_up = False, None, False
    monkeypatch.setattr(builtins, "print", lambda *a, **kw: None)  # Ctrl-D on a live terminal: as before
    with pytest.raises(S.SessionInterrupted) as e:
        S._input_prompt("> ")
    assert e.value.exit_code == 2 and "no terminal input" in str(e.value)


@pytest.mark.skipif(shutil.which("tmux") is None, reason="tmux is not installed")
@pytest.mark.timeout(180)
def test_a_hang_up_at_the_coordinators_prompt_records_the_sessions_end(tmp_path):
    # the prompt's input() sees end of file, often before the SIGHUP; its newline to the dead
    # terminal failed with EIO, that OSError escaped, and the session's end was never recorded
    d = init_teleop_study(tmp_path, timeout=60.0)
    pid = invoke("enroll", d).output.strip().splitlines()[-1]
    tmux, rc_file = _keyboard_session_in_tmux(tmp_path, d, pid)
    try:
        _wait_for(lambda: "Enter = start" in _pane(tmux), 60, "the first trial's prompt")
    finally:
        subprocess.run(["tmux", "kill-session", "-t", tmux], capture_output=True)  # the terminal hangs up
    _hung_up_exit(d, pid, rc_file)
    assert not list(d.glob("participants/*/trials/**/*.mcap"))  # no trial had started
    assert invoke("verify", d).exit_code == 0


def test_a_signal_as_a_finished_trial_is_written_keeps_the_trial_then_stops(tmp_path, monkeypatch, capsys):
    # a SIGTERM while the finished trial's log is written, hashed and audited cut that work: the
    # trial's steps and summary were lost and it ran again. Now it is latched until the trial is safe
    from study import session as S
    from tests.study.test_bad_input_review20 import run_main

    d = init_teleop_study(tmp_path, timeout=20.0)
    pid = invoke("enroll", d).output.strip().splitlines()[-1]
    real_finish = S.TrialLogger.finish

    def finish(self, summary):
        S._raise_interrupt(signal.SIGTERM, None)  # as the signal handler runs mid-finish
        return real_finish(self, summary)

    monkeypatch.setattr(S.TrialLogger, "finish", finish)
    code, err = run_main(monkeypatch, capsys, "session", d, "--participant", pid, "--operator", "sim")
    assert code == 130 and "Traceback" not in err, err
    trial1 = d / "participants" / pid / "trials" / "teleop" / "cereal" / "trial1.mcap"
    log = read_trial(trial1)
    assert log.summary is not None and not log.aborted and len(log.steps) > 0
    st = json.loads((d / "participants" / pid / "state.json").read_text())
    assert st["blocks"][0]["completed"] == [1]  # counted: --resume goes on with trial 2
    types_ = [e["type"] for e in _events(d)]
    assert types_[-2:] == ["trial_end", "session_end"] and _events(d)[-1]["data"]["cause"] == "SIGTERM"


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGHUP], ids=["SIGINT", "SIGHUP"])
def test_a_signal_as_a_simulated_session_completes_starts_no_next_one(tmp_path, monkeypatch, sig):
    # `simulate --jobs 1` runs the sessions one after another in this process: a Ctrl-C or hang-up
    # that came as one completed was latched there, and the next session cleared the latch and ran on
    from study import session as S
    from study import simulate as sim

    d = init_teleop_study(tmp_path, timeout=20.0)
    real_close = S._close_session
    calls = []
    monkeypatch.setattr(S, "detach_from_terminal", lambda fds: None)  # pytest's own terminal stays

    def close(robots, operator):
        if not calls:
            S._raise_interrupt(sig, None)  # deferred there: latched
        calls.append(1)
        return real_close(robots, operator)

    monkeypatch.setattr(S, "_close_session", close)
    with pytest.raises(S.SessionInterrupted) as e:
        sim.simulate_study(d, 2, jobs=1)
    assert str(e.value).startswith("1 of 2 sessions did not finish") and len(calls) == 1
    ends = [ev["data"] for ev in _events(d) if ev["type"] == "session_end"]
    assert [x["status"] for x in ends] == ["completed"]  # the first completed; the second never started


def test_a_pool_worker_that_saw_a_stop_refuses_the_session_handed_to_it_in_advance(tmp_path, monkeypatch):
    # ProcessPoolExecutor hands each worker a session in advance, which cancel_futures cannot
    # cancel: after a stop it was run to its end while the shut-down waited for it
    from study import simulate as sim

    monkeypatch.setattr(sim, "_stopped_here", True)
    with pytest.raises(sim.SessionInterrupted, match="session of PXXXXXX not started: a stop came before it"):
        sim._run_one(str(tmp_path), "PXXXXXX", False, None)
