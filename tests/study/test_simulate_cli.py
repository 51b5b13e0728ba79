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


def test_an_interrupted_simulation_names_every_unfinished_session_and_participants_0_finishes_it(tmp_path, monkeypatch):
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
    assert sim.simulate_study(d, 0) == []
    states = participant_states(open_study(d))
    assert len(states) == 3 and all(s["status"] == "completed" for s in states)
