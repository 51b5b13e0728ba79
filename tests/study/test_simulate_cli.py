"""`simulate`: capacity checked before anyone is enrolled, `--participants 0` finishes what a kill
left, and an interruption names every session that did not finish."""

from __future__ import annotations

import pytest

from ilsa.exceptions import ConfigError
from study import simulate as sim
from study.management import open_study, participant_states
from study.session import SessionInterrupted

from .test_commands import init_teleop_study


def test_more_participants_than_slots_is_refused_before_anyone_is_enrolled(tmp_path):
    d = init_teleop_study(tmp_path)  # 6 slots
    with pytest.raises(ConfigError, match="--participants 7: only 6 allocation slots are left"):
        sim.simulate_study(d, 7)
    assert participant_states(open_study(d)) == []


def test_an_interrupted_simulation_names_every_unfinished_session_and_participants_0_finishes_it(tmp_path, monkeypatch,
                                                                                             capsys):
    d = init_teleop_study(tmp_path)
    real, calls = sim._run_one, []

    def second_one_interrupted(root, pid, resume, rerun):
        calls.append(pid)
        if len(calls) == 2:
            raise SessionInterrupted(f"session of {pid} interrupted")
        return real(root, pid, resume, rerun)

    monkeypatch.setattr(sim, "_run_one", second_one_interrupted)
    with pytest.raises(SessionInterrupted, match=r"2 of 3 sessions did not finish \(P\w{6}, P\w{6}\); finish them with "
                                                 r"`ilsa-study simulate .* --participants 0 --jobs 1`"):
        sim.simulate_study(d, 3)
    assert len(calls) == 2  # the third never started
    monkeypatch.setattr(sim, "_run_one", real)
    capsys.readouterr()
    assert sim.simulate_study(d, 0) == []
    assert "finishing the unfinished sessions of: P" in capsys.readouterr().err  # not "0 participants" alone
    states = participant_states(open_study(d))
    assert len(states) == 3 and all(s["status"] == "completed" for s in states)


def test_in_parallel_the_sessions_with_updates_start_first_and_the_data_do_not_depend_on_jobs(tmp_path):
    import json

    from study.management import init_study
    from study.session import pretrain_base_model
    from tests.study.conftest import write_tiny_protocol

    proto = write_tiny_protocol(tmp_path, timeout=3.0, rerun=False)
    runs = {}
    for jobs in (1, 2):
        d = tmp_path / f"jobs{jobs}"
        init_study(d, proto, make_base_model=lambda task, out, p=proto: pretrain_base_model(
            __import__("study.protocol", fromlist=["x"]).load_protocol(p), task, out))
        ids = sim.simulate_study(d, 4, jobs=jobs)
        states = {s["participant"]: s for s in participant_states(open_study(d))}
        costs = sim.session_costs(d, ids)
        events = [json.loads(line) for line in (d / "audit.jsonl").read_text().splitlines()]
        starts = [e["data"]["participant"] for e in events if e["type"] == "session_start"]
        runs[jobs] = (ids, states, starts, d)
        assert set(costs.values()) == {0.0}  # nothing left once done
    ids, states, starts, d = runs[2]
    g1 = {p for p in ids if states[p]["group"] == "G1"}
    assert len(g1) == 2 and set(starts[:2]) == g1  # the two sessions with ILSA updates first
    assert runs[1][2] == runs[1][0]  # one at a time: in enrolment order

    def times(d):
        from analysis.load import load_study

        t = load_study(d).trials
        return sorted(zip(t["participant"], t["condition"], t["trial"], t["completion_time_s"], t["model_hash"].fillna("")))

    assert times(runs[1][3]) == times(runs[2][3])


def test_sigterm_to_a_parallel_simulate_stops_its_sessions_too_and_participants_0_finishes(tmp_path):
    # `kill PID` or `timeout` signals the parent alone: it died at once and left its --jobs session
    # processes running, never ending
    import signal
    import subprocess
    import sys

    from study.logs.mcap_log import iter_trial_logs, read_trial
    from tests.study.test_pretraining import all_gone, children_of
    from tests.study.test_resume import _wait_for

    d = init_teleop_study(tmp_path, timeout=30.0)
    cli = [sys.executable, "-m", "study.cli", "simulate", str(d)]
    proc = subprocess.Popen(cli + ["--participants", "2", "--jobs", "2"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    _wait_for(lambda: any(d.glob("participants/*/trials/**/*.mcap")), 120, proc)  # the sessions have begun
    kids = children_of(proc.pid)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "Traceback" not in err, err
    assert err.strip().splitlines()[-1].startswith("interrupted: ") and "--participants 0" in err, err
    assert all_gone(kids, within_s=30)  # no session process outlives the simulate's
    r = subprocess.run(cli + ["--participants", "0", "--jobs", "2"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    logs = [read_trial(p) for p in iter_trial_logs(d)]
    assert len({log.metadata["participant"] for log in logs}) == 2 and all(log.summary for log in logs)


def test_participants_0_says_it_leaves_a_coordinators_unfinished_session_alone(tmp_path):
    # a participant enrolled with `enroll` is a coordinator's: `simulate` never runs their session,
    # and says so instead of finishing nothing without a word
    from .test_commands import invoke

    d = init_teleop_study(tmp_path)
    r = invoke("enroll", d, "--staff", "AB")
    pid = r.output.strip().splitlines()[-1]
    assert invoke("session", d, "--participant", pid, "--operator", "sim", "--max-trials", "1").exit_code == 0
    r = invoke("simulate", d, "--participants", "0")
    assert r.exit_code == 0, r.output
    assert (f"left out (not enrolled by simulate; finish with `ilsa-study session {d} --participant ID --resume`): "
            f"{pid}") in r.output
    assert next(s for s in participant_states(open_study(d)) if s["participant"] == pid)["status"] == "in_progress"
