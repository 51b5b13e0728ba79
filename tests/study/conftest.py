"""Shared fixtures for the study-platform tests: synthetic step records and tiny protocols."""

from __future__ import annotations

import signal
from pathlib import Path

import numpy as np

import pytest

from ilsa.records import Executed, StepRecord, TrialSummary

TINY_USER_STUDY = """
[study]
kind = "user_study"
name = "tiny test study"

[seeds]
study = 5

[tasks]
names = ["cereal"]
trials_per_block = 2
timeout_s = {timeout}

[groups.G1]
conditions = ["ilsa", "teleop"]

[groups.G2]
conditions = ["teleop", "static"]

[allocation]
block_size = 4
slots = 8

[questionnaire]
after_trial = 2

[model]
config = "test"
train_config = "test"

[pretrain]
steps = 5
n_trajectories = 3

[finetune]
epochs = 1

[logging]
rerun = {rerun}
"""


def write_tiny_protocol(tmp: Path, timeout: float = 20.0, rerun: bool = True) -> Path:
    p = tmp / "tiny.toml"
    p.write_text(TINY_USER_STUDY.format(timeout=timeout, rerun=str(rerun).lower()))
    return p


def synth_records(n: int = 120, seed: int = 0) -> list[StepRecord]:
    """`n` StepRecords with random but well-formed content, cycling through every Executed value."""
    rng = np.random.default_rng(seed)
    kinds = [Executed.ROBOT, Executed.PAUSED, Executed.USER, Executed.IDLE]
    out = []
    for i in range(n):
        out.append(StepRecord(
            t=i * 0.05, state=rng.normal(size=23).tolist(), user_action=rng.uniform(-1, 1, 3).tolist(),
            a_m=rng.uniform(-1, 1, 6).tolist(), a_f=rng.uniform(-1, 1, 6).tolist(),
            cosine=float(rng.uniform(-1, 1)) if i % 7 else float("nan"), executed=kinds[(i // 10) % 4],
            executed_action=rng.uniform(-1, 1, 6).tolist(), gripper=float(i > n // 2), rotation_mode=bool(i % 13 == 0),
            phase=min(3, i // 40), ee_pos=rng.normal(size=3).tolist(), ee_rpy=rng.normal(size=3).tolist(),
            contacts=["shelf"] if 20 <= i < 24 else [], joints=rng.normal(size=6).tolist(),
            objects={"cup": rng.normal(size=3).tolist(), "bowl": [0.5, -0.2, 0.3]}))
    return out


def synth_summary(records: list[StepRecord]) -> TrialSummary:
    return TrialSummary(completion_time_s=records[-1].t, success=True, overrides=2, pauses=3, contacts=1,
                        steps=len(records), override_steps=20, pause_steps=30, robot_steps=30, contact_steps=4)


def trial_metadata(**over) -> dict:
    m = {"participant": "PABC123", "group": "G1", "condition": "ilsa", "task": "cereal", "trial": 1,
         "layout": {"task": "cereal", "seed": 3, "start_pos": [0.3, 0.0, 0.35], "objects": {}, "params": {}},
         "seed": 3, "model_hash": "ab" * 32, "software_version": "0.1.0", "variant": "ilsa",
         "study_kind": "user_study", "experiment": None, "operator_kind": "simulated"}
    m.update(over)
    return m


@pytest.fixture
def records() -> list[StepRecord]:
    return synth_records()


@pytest.fixture(autouse=True)
def _fresh_session_signal_state():
    """The session's interrupt latch is module state (a signal handler must not take locks): a test
    that ran or interrupted a session in this process must not leave it set for the next, whose
    prompt would then stop at once."""
    from study import session as S
    from study import simulate as sim

    def reset():
        S._interrupted, S._interrupt_cause, S._raised, S._hung_up = False, None, False, False
        S._deferred, sim._stopped_here = 0, False
        if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:  # `study.cli.main` exited 130 in this process
            signal.signal(signal.SIGINT, signal.default_int_handler)

    reset()
    yield
    reset()
