"""The trial runner, against test doubles (a kinematic point robot, a straight-line policy and an
arbiter following the paper's rule) so it is tested on its own; closed-loop tests with the MuJoCo
robot and the learned policy are in tests/test_trial_sim.py."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ilsa.exceptions import ConfigError, UnknownNameError
from ilsa.operators import ParticipantProfile, SimulatedParticipant, UserInput
from ilsa.records import Executed, StepRecord
from ilsa.state import POS_STEP, ROT_STEP, USER_SPEED
from ilsa.tasks import get_task
from ilsa.trial import run_trial, summarize
from tests.operators.fakes import KinematicRobot, OraclePolicy, PaperArbiter


class Scripted:
    """Plays back a list of UserInput, then quits (or idles if `then_quit` is False)."""

    kind = "scripted"

    def __init__(self, inputs: list[UserInput], then_quit: bool = True) -> None:
        self.inputs, self.then_quit = list(inputs), then_quit
        self.seen: list = []

    def reset(self, task, layout, condition, control_dt, rng=None) -> None:
        self.k = 0

    def act(self, obs, events, last):
        self.seen.append(last)
        self.k += 1
        if self.k <= len(self.inputs):
            return self.inputs[self.k - 1]
        return UserInput(quit=self.then_quit)

    def close(self) -> None:
        pass


@pytest.fixture
def cereal():
    task = get_task("cereal")
    return task, task.sample_layouts(7, 1)[0]


def test_teleop_executes_the_stick_at_the_user_speed_and_quitting_aborts(cereal):
    task, layout = cereal
    robot = KinematicRobot(task)
    ui = UserInput(translation=np.array([0.5, 0.0, -1.0]))
    res = run_trial(robot, task, layout, "teleop", Scripted([ui] * 10))
    moved = res.records[-1].ee_pos  # pose before the last step
    start = np.asarray(layout.start_pos)
    step = USER_SPEED * np.array([0.5, 0, -1.0]) * POS_STEP  # the released code's user speed
    np.testing.assert_allclose(robot.pos - start, 10 * step, atol=1e-12)
    np.testing.assert_allclose(np.asarray(moved) - start, 9 * step, atol=1e-12)
    assert [r.executed for r in res.records] == [Executed.USER] * 10
    assert res.summary.aborted and not res.summary.success and res.summary.steps == 10
    assert res.summary.overrides == 0  # teleoperation is never an override
    assert all(math.isnan(r.cosine) for r in res.records) and res.records[0].a_f == [0.0] * 6


def test_rotation_mode_in_shared_autonomy_bypasses_the_policy(cereal):
    task, layout = cereal
    robot, arb = KinematicRobot(task), PaperArbiter()
    rot = UserInput(rotation=np.array([-1.0, 0.0, 0.0]), rotation_mode=True)
    res = run_trial(robot, task, layout, "ilsa", Scripted([rot] * 5), policy=OraclePolicy(), arbiter=arb)
    for c in robot.commands:
        np.testing.assert_allclose(c.delta_pos, 0.0)
        np.testing.assert_allclose(c.delta_rpy, [-ROT_STEP, 0, 0])
    assert all(r.executed is Executed.USER and r.rotation_mode for r in res.records)
    assert res.summary.overrides == 0 and res.summary.robot_steps == 0
    assert arb.resets == 2  # at the trial start and on entering rotation mode


def test_agreement_executes_a_f_and_disagreement_pauses_then_overrides(cereal):
    task, layout = cereal
    robot = KinematicRobot(task)
    toward = np.asarray(task.phases(layout)[0].target_pos) - np.asarray(layout.start_pos)
    agree = UserInput(translation=toward / np.abs(toward).max())
    away = UserInput(translation=-agree.translation)
    res = run_trial(robot, task, layout, "static", Scripted([agree] * 3 + [away] * 14 + [UserInput()] * 2),
                    policy=OraclePolicy(), arbiter=PaperArbiter(pause_steps=10))
    ex = [r.executed for r in res.records]
    assert ex == [Executed.ROBOT] * 3 + [Executed.PAUSED] * 10 + [Executed.USER] * 4 + [Executed.IDLE] * 2
    # the robot step: a_f (a unit-norm kinematic step) exactly
    np.testing.assert_allclose(np.linalg.norm(robot.commands[0].delta_pos), POS_STEP, rtol=1e-6)
    np.testing.assert_allclose(robot.commands[13].delta_pos, away.translation * POS_STEP)
    s = res.summary
    assert (s.pauses, s.overrides, s.pause_steps, s.override_steps, s.robot_steps) == (1, 1, 10, 4, 3)
    assert res.records[0].cosine == pytest.approx(1.0, abs=1e-6)


def test_the_gripper_command_flips_on_each_toggle(cereal):
    task, layout = cereal
    robot = KinematicRobot(task)
    t = UserInput(gripper_toggle=True)
    run_trial(robot, task, layout, "teleop", Scripted([t, UserInput(), t, t]))
    assert [c.gripper for c in robot.commands] == [1.0, 1.0, 0.0, 1.0]


def test_a_trial_times_out_in_simulated_time_as_a_failure(cereal):
    task, layout = cereal
    res = run_trial(KinematicRobot(task), task, layout, "teleop", Scripted([], then_quit=False), max_time_s=2.0)
    s = res.summary
    assert s.timed_out and not s.success and not s.aborted
    assert s.completion_time_s == 2.0 and s.steps == 40


def test_on_step_sees_every_record_with_the_next_observation(cereal):
    task, layout = cereal
    seen = []
    ui = UserInput(translation=np.array([1.0, 0, 0]))
    res = run_trial(KinematicRobot(task), task, layout, "teleop", Scripted([ui] * 4),
                    on_step=lambda rec, obs, ev: seen.append((rec, obs.time_s)))
    assert [r for r, _ in seen] == res.records
    assert [t for _, t in seen] == pytest.approx([0.05, 0.10, 0.15, 0.20])
    assert [r.t for r in res.records] == pytest.approx([0.0, 0.05, 0.10, 0.15])


def test_bad_arguments_are_rejected_with_a_clear_message(cereal):
    task, layout = cereal
    robot, op = KinematicRobot(task), Scripted([])
    with pytest.raises(ConfigError, match="condition 'ilsa' needs a policy"):
        run_trial(robot, task, layout, "ilsa", op)
    with pytest.raises(ConfigError, match="max_time_s must be a positive number of seconds, got -1"):
        run_trial(robot, task, layout, "teleop", op, max_time_s=-1)
    with pytest.raises(UnknownNameError, match="valid: teleop, ilsa, static"):
        run_trial(robot, task, layout, "auto", op)
    pill = get_task("pill").sample_layouts(0, 1)[0]
    with pytest.raises(ConfigError, match="layout is for task 'pill' but the task is 'cereal'"):
        run_trial(robot, task, pill, "teleop", op)


def _rec(executed: Executed, rot: bool = False, contacts=()) -> StepRecord:
    z = [0.0] * 6
    return StepRecord(t=0, state=[], user_action=[0, 0, 0], a_m=z, a_f=z, cosine=0.0, executed=executed,
                      executed_action=z, gripper=0.0, rotation_mode=rot, phase=0, ee_pos=[0, 0, 0],
                      ee_rpy=[0, 0, 0], contacts=list(contacts))


def test_summary_counts_episodes_not_steps_and_direct_rotation_is_no_override():
    R, P, U, I = Executed.ROBOT, Executed.PAUSED, Executed.USER, Executed.IDLE
    seq = [_rec(R), _rec(P), _rec(P), _rec(U), _rec(U), _rec(R, contacts=["shelf_board"]), _rec(P),
           _rec(U), _rec(U, rot=True), _rec(I), _rec(U)]
    s = summarize(seq, new_contacts=1, completion_time_s=12.5, success=True)
    # by hand: pauses at 1-2 and 6 -> 2 episodes; overrides at 3-4, 7, 10 (8 is rotation) -> 3
    assert (s.pauses, s.overrides, s.pause_steps, s.override_steps, s.robot_steps) == (2, 3, 3, 4, 2)
    assert (s.contacts, s.contact_steps, s.steps, s.completion_time_s) == (1, 1, 11, 12.5)
    t = summarize(seq, 0, 1.0, False, uses_policy=False)
    assert t.overrides == 0 and t.override_steps == 0


@pytest.mark.parametrize("task_name", ["cereal", "pill"])
@pytest.mark.parametrize("condition", ["teleop", "ilsa", "static"])
def test_the_simulated_participant_completes_each_task_with_the_point_robot(task_name, condition):
    task = get_task(task_name)
    for k, layout in enumerate(task.sample_layouts(11, 3)):
        prof = ParticipantProfile.sample(np.random.default_rng(k))
        op = SimulatedParticipant(prof, np.random.default_rng(100 + k))
        res = run_trial(KinematicRobot(task), task, layout, condition, op, policy=OraclePolicy(),
                        arbiter=PaperArbiter(), seed=k, max_time_s=120.0)
        assert res.summary.success, (task_name, condition, k, res.summary)
        assert res.operator_kind == "simulated"


def test_a_seeded_trial_repeats_exactly_and_another_seed_differs():
    task = get_task("pill")
    layout = task.sample_layouts(3, 1)[0]

    def once(seed: int):
        op = SimulatedParticipant(ParticipantProfile(), np.random.default_rng(0))
        return run_trial(KinematicRobot(task), task, layout, "static", op, policy=OraclePolicy(),
                         arbiter=PaperArbiter(), seed=seed)

    a, b, c = once(5), once(5), once(6)
    dump = lambda res: json.dumps([r.to_dict() for r in res.records])  # noqa: E731 (NaN-safe equality)
    assert dump(a) == dump(b)
    assert a.summary == b.summary
    assert [r.user_action for r in a.records] != [r.user_action for r in c.records]


# ---------------------------------------------------------------- closed loop with the simulator
# The MuJoCo robot (ilsa.sim), the learned policy (ilsa.policy) and the core's arbitration.

@pytest.fixture(scope="session")
def pretrained(tmp_path_factory):
    """The studies' pretrained (obstacle-unaware) policy per task: the `default` model and recipe
    (3000 steps, about 25 s per task on one thread), trained once per session and cached under tmp.

    A tinier policy (the `test` model, 400 steps) is not good enough for cereal: measured, it timed
    out on 2 of these 3 cereal layouts under shared autonomy (the open hand pressed into the table
    beside the cup), while the `default` policy completed all 80 cereal shared-autonomy trials of
    the simulated user study (docs/results.md)."""
    torch = pytest.importorskip("torch")
    from ilsa.model import get_model_config
    from ilsa.policy import Policy
    from ilsa.training import clone_config, get_train_config, pretrain

    torch.set_num_threads(1)
    cache = tmp_path_factory.mktemp("policies")
    cfg = clone_config(get_train_config("default"), threads=1)
    out = {}
    for name in ("cereal", "pill"):
        model, norm, _ = pretrain(name, get_model_config("default"), seed=0, train_config=cfg)
        torch.save({"model": model, "norm": norm}, cache / f"{name}.pt")
        out[name] = Policy(model, norm)
    return out


def _sim_trial(task_name: str, condition: str, layout, k: int, policy, max_time_s: float = 300.0, seed: int = 0):
    from ilsa.sim import MujocoRobot

    task = get_task(task_name)
    op = SimulatedParticipant(ParticipantProfile.sample(np.random.default_rng(k)), np.random.default_rng(k))
    return run_trial(MujocoRobot(task), task, layout, condition, op, policy=policy, seed=seed, max_time_s=max_time_s)


@pytest.mark.slow
@pytest.mark.timeout(900)
@pytest.mark.parametrize("task_name", ["cereal", "pill"])
@pytest.mark.parametrize("condition", ["teleop", "ilsa", "static"])
def test_the_simulated_participant_completes_each_task_in_each_condition_in_the_simulator(
        task_name, condition, pretrained):
    layouts = get_task(task_name).sample_layouts(2026, 3)
    results = [_sim_trial(task_name, condition, layout, k, pretrained[task_name]).summary
               for k, layout in enumerate(layouts)]
    assert all(s.success and s.completion_time_s < 300.0 for s in results), results


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_premise_the_obstacle_unaware_policy_makes_most_layouts_end_in_contact_or_override(pretrained):
    """The paper's premise: the pretrained policy knows nothing of shelf and drawer, so with a user
    who goes for the goal (around the obstacles) most layouts see an obstacle contact or an override."""
    hit = total = 0
    for task_name in ("cereal", "pill"):
        for k, layout in enumerate(get_task(task_name).sample_layouts(77, 4)):
            s = _sim_trial(task_name, "static", layout, k, pretrained[task_name], max_time_s=120.0).summary
            total += 1
            hit += int(s.contacts > 0 or s.overrides > 0)
    assert hit / total > 0.5, (hit, total)


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_a_seeded_closed_loop_trial_in_the_simulator_repeats_exactly(pretrained):
    layout = get_task("pill").sample_layouts(5, 1)[0]
    runs = [_sim_trial("pill", "ilsa", layout, 1, pretrained["pill"], max_time_s=30.0, seed=9) for _ in range(2)]
    a, b = (json.dumps([r.to_dict() for r in res.records]) for res in runs)
    assert a == b and runs[0].summary == runs[1].summary
