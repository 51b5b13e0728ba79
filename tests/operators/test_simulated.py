from __future__ import annotations

import numpy as np
import pytest

from ilsa.exceptions import ConfigError
from ilsa.operators import DEAD_ZONE, OPERATORS, Experience, ParticipantProfile, SimulatedParticipant, make_operator
from ilsa.operators.base import UserInput, apply_dead_zone
from ilsa.operators.simulated import GRASP_DEPTH
from ilsa.questionnaire import LIKERT_ITEMS
from ilsa.records import Executed, StepRecord
from ilsa.tasks import get_task
from ilsa.trial import run_trial
from tests.operators.fakes import KinematicRobot, OraclePolicy, PaperArbiter


def test_the_operator_registry_holds_sim_keyboard_gamepad():
    assert OPERATORS.names() == ["sim", "keyboard", "gamepad"]
    assert isinstance(make_operator("sim"), SimulatedParticipant)
    with pytest.raises(KeyError, match="unknown operator 'joystick'; valid: sim, keyboard, gamepad"):
        make_operator("joystick")


def test_the_dead_zone_zeroes_small_axes_and_keeps_the_rest():
    a = np.array([0.1, -0.24999, 0.25, -0.9])
    out = apply_dead_zone(a)
    np.testing.assert_array_equal(out, [0.0, 0.0, 0.25, -0.9])
    assert a[0] == 0.1  # the input is not modified


def test_user_input_clips_and_rejects_bad_shapes():
    ui = UserInput(translation=[2.0, -3.0, 0.5])
    np.testing.assert_array_equal(ui.translation, [1.0, -1.0, 0.5])
    with pytest.raises(ConfigError, match="UserInput.translation must have 3 entries, got shape \\(2,\\)"):
        UserInput(translation=[1.0, 0.0])


def test_sampled_profiles_spread_within_their_stated_ranges_and_repeat_from_a_seed():
    profs = [ParticipantProfile.sample(np.random.default_rng(s)) for s in range(200)]
    speed = np.array([p.speed for p in profs])
    react = np.array([p.reaction_s for p in profs])
    assert 0.55 <= speed.min() and speed.max() <= 0.95 and speed.std() > 0.08
    assert 0.15 <= react.min() and react.max() <= 0.40 and abs(np.median(react) - 0.25) < 0.02
    assert all(0.5 <= p.persistence <= 1.0 for p in profs)
    assert ParticipantProfile.sample(np.random.default_rng(3)) == ParticipantProfile.sample(np.random.default_rng(3))


def test_a_bad_profile_value_is_named():
    with pytest.raises(ConfigError, match="ParticipantProfile.speed must be in \\(0, 1\\], got 1.5"):
        ParticipantProfile(speed=1.5)


def _trial(condition: str, task_name: str = "cereal", seed: int = 0, profile: ParticipantProfile | None = None):
    task = get_task(task_name)
    layout = task.sample_layouts(21, 1)[0]
    op = SimulatedParticipant(profile or ParticipantProfile(), np.random.default_rng(seed))
    return run_trial(KinematicRobot(task), task, layout, condition, op, policy=OraclePolicy(),
                     arbiter=PaperArbiter(), seed=seed)


def test_every_stick_value_the_participant_sends_is_zero_or_beyond_the_dead_zone():
    res = _trial("teleop", "pill")
    # the stick as sent (the arm executes translation at USER_SPEED times it), and the rotation stick
    vals = np.abs(np.array([list(r.user_action) + list(r.executed_action[3:]) for r in res.records]))
    assert np.all((vals == 0) | (vals >= DEAD_ZONE))


def test_the_reaction_delay_holds_the_first_inputs_back():
    prof = ParticipantProfile(reaction_s=0.4)  # 8 control steps at 20 Hz
    res = _trial("teleop", profile=prof)
    ex = [r.executed for r in res.records[:9]]
    assert ex[:8] == [Executed.IDLE] * 8 and ex[8] is Executed.USER


def test_pour_is_a_roll_in_rotation_mode_after_a_mode_switch():
    prof = ParticipantProfile(mode_switch_s=1.0)
    res = _trial("teleop", profile=prof)
    assert res.summary.success
    rot = [r for r in res.records if r.rotation_mode]
    assert rot and all(r.phase == 2 for r in rot)
    assert min(r.executed_action[3] for r in rot) < -DEAD_ZONE  # negative roll: tipping the cup
    # the switch costs about mode_switch_s of no input between reaching the pour pose and rolling
    first = next(i for i, r in enumerate(res.records) if r.rotation_mode)
    idle = 0
    for r in reversed(res.records[:first]):
        if r.executed is not Executed.IDLE:
            break
        idle += 1
    assert idle * 0.05 >= 1.0 - 1e-9


def test_shared_autonomy_with_an_obstacle_unaware_policy_produces_overrides():
    res = _trial("static")
    assert res.summary.success and res.summary.overrides >= 1 and res.summary.pauses >= res.summary.overrides


def _pause_endings(res) -> list[Executed]:
    ex = [r.executed for r in res.records]
    return [ex[i + 1] for i in range(len(ex) - 1) if ex[i] is Executed.PAUSED and ex[i + 1] is not Executed.PAUSED]


def test_a_persistent_participant_pushes_through_pauses_and_a_hesitant_one_lets_go_first():
    # judged step by step: counted over whole trials the difference drowned in the trials' chaotic
    # course (one hesitant trial of 81 s made the margin; with a later participant change it took 29 s)
    def after_pauses(persistence: float) -> list[float]:
        step, pos, t = _pill_participant_on_route(persistence=persistence, hesitation_s=0.3)
        pushes = []
        for k in range(12):  # the robot pauses, drives one step, pauses again, ...
            ex = Executed.PAUSED if k % 6 < 5 else Executed.ROBOT
            pushes.append(float(np.linalg.norm(step(t + 0.05 * (k + 1), pos, ex))))
        return pushes

    stubborn, hesitant = after_pauses(1.0), after_pauses(0.0)
    assert min(stubborn) > 0.5  # it pushes through every pause
    assert hesitant[:6] == [0.0] * 6  # the first pause on a segment: it lets go for hesitation_s ...
    assert min(hesitant[6:]) > 0.5  # ... once: through the next pause it pushes


def _exp(**kw) -> Experience:
    base = dict(condition="ilsa", completion_time_s=60.0)
    base.update(kw)
    return Experience(**base)


def test_likert_answers_cover_the_seven_items_in_range_and_repeat_from_a_seed():
    p = SimulatedParticipant(ParticipantProfile(), np.random.default_rng(1))
    a = p.answer_likert(_exp(), np.random.default_rng(9))
    b = p.answer_likert(_exp(), np.random.default_rng(9))
    assert a == b and list(a) == list(LIKERT_ITEMS) and all(1 <= v <= 7 for v in a.values())
    rec = p.likert_record(_exp(), np.random.default_rng(9))
    assert rec["operator_kind"] == "simulated" and rec["answers"] == a


def test_likert_answers_fall_with_pauses_contacts_and_slow_trials():
    p = SimulatedParticipant(ParticipantProfile(), np.random.default_rng(1))
    g = np.random.default_rng(0)
    smooth = np.mean([list(p.answer_likert(_exp(), g).values()) for _ in range(200)], axis=0)
    rough = np.mean([list(p.answer_likert(_exp(paused_share=0.3, hand_share=0.5, contacts=3,
                                                completion_time_s=150), g).values())
                     for _ in range(200)], axis=0)
    assert np.all(rough < smooth - 0.5)


def test_likert_answers_depend_on_the_share_of_time_paused_not_on_how_finely_it_is_cut():
    p = SimulatedParticipant(ParticipantProfile(), np.random.default_rng(1))
    few = p.answer_likert(_exp(paused_share=0.2, pauses=3, overrides=2), np.random.default_rng(4))
    many = p.answer_likert(_exp(paused_share=0.2, pauses=80, overrides=40), np.random.default_rng(4))
    assert few == many
    effort = LIKERT_ITEMS.index("low_mental_effort")
    g = np.random.default_rng(0)
    by_hand = np.mean([list(p.answer_likert(_exp(hand_share=1.0), g).values())[effort] for _ in range(200)])
    assisted = np.mean([list(p.answer_likert(_exp(hand_share=0.1), g).values())[effort] for _ in range(200)])
    assert by_hand < assisted - 1.0  # driving everything by hand takes more effort


def test_experience_is_the_mean_over_trials_and_counts_mode_switches():
    r1, r2 = _trial("teleop", seed=1), _trial("teleop", seed=2)
    e = Experience.from_results("teleop", [r1, r2])
    assert e.completion_time_s == pytest.approx((r1.summary.completion_time_s + r2.summary.completion_time_s) / 2)
    assert e.mode_switches >= 1 and e.success_rate == 1.0
    assert e.hand_share == 1.0 and e.paused_share == 0.0  # teleoperation: everything by hand, never paused


def test_a_hand_pressed_against_an_obstacle_without_moving_pulls_back_against_the_press():
    from ilsa.robot import Observation, StepEvents
    from ilsa.tasks.base import HOME_RPY

    task = get_task("pill")
    layout = task.sample_layouts(21, 1)[0]
    housing = next(o for o in task.obstacles(layout) if o.name == "housing")
    # the tool centre point just above the housing's top, near its -x edge; the robot was told to
    # go +x (into the housing) and did not move
    pos = np.array([housing.center[0] - housing.half[0] + 0.01, housing.center[1],
                    housing.center[2] + housing.half[2] + 0.02])
    op = SimulatedParticipant(ParticipantProfile(reaction_s=0.0, noise=0.0), np.random.default_rng(0))
    op.reset(task, layout, "static", 0.05, rng=np.random.default_rng(0))
    objs = {k: np.asarray(layout.obj(k), float) for k in layout.objects}
    obs = Observation(time_s=5.0, ee_pos=pos, ee_rpy=np.asarray(HOME_RPY, float), gripper=0.0,
                      objects=objs, phase=2)
    last = StepRecord(t=4.95, state=[], user_action=[0.8, 0, 0], a_m=[0.0] * 6, a_f=[0.9, 0, 0, 0, 0, 0],
                      cosine=1.0, executed=Executed.ROBOT, executed_action=[0.9, 0, 0, 0, 0, 0], gripper=0.0,
                      rotation_mode=False, phase=2, ee_pos=list(pos), ee_rpy=list(HOME_RPY), contacts=["housing"])
    ui = op.act(obs, StepEvents(contacts=("housing",), new_contacts=()), last)
    assert ui.translation[0] < 0  # pulls back against the +x press
    assert ui.translation[2] > 0  # and away from the housing's top
    # without the contact (free space) the same stuck step is no reason to back off
    op2 = SimulatedParticipant(ParticipantProfile(reaction_s=0.0, noise=0.0), np.random.default_rng(0))
    op2.reset(task, layout, "static", 0.05, rng=np.random.default_rng(0))
    assert op2._backoff_until < 0
    op2.act(obs, StepEvents(), last)
    assert op2._backoff_until < 0


def test_pulling_a_drawer_the_participant_misjudges_only_how_far_to_pull():
    from ilsa.robot import Observation
    from ilsa.tasks.base import HOME_RPY

    task = get_task("pill")
    layout = task.sample_layouts(21, 1)[0]
    phases = task.phases(layout)
    handle = np.asarray(phases[0].target_pos, float)
    op = SimulatedParticipant(ParticipantProfile(perception=0.12, depth_factor=3.0), np.random.default_rng(0))
    op.reset(task, layout, "static", 0.05, rng=np.random.default_rng(3))
    objs = {k: np.asarray(layout.obj(k), float) for k in layout.objects}
    objs["handle"] = handle
    obs = Observation(time_s=5.0, ee_pos=handle.copy(), ee_rpy=np.asarray(HOME_RPY, float), gripper=1.0,
                      objects=objs, phase=1, grasped="handle")
    op._new_phase(obs)
    slide = np.asarray(phases[1].target_pos, float) - handle
    slide /= np.linalg.norm(slide)
    errs = np.array([op._perceive(handle, np.asarray(phases[1].target_pos, float)) for _ in range(200)])
    across = errs - np.outer(errs @ slide, slide)
    assert np.abs(errs @ slide).max() > 0.005  # it does misjudge the pull ...
    assert np.abs(across).max() < 1e-9  # ... but never aims off the slide (measured: a 5 cm height
    # error had a participant push the held handle down against its slide until the 300 s time-out)


def _steady_participant(task_name: str, layout_seed: int):
    """A participant without reaction delay or stick noise, reset for teleoperation on the first
    layout of `layout_seed`: (participant, task, layout)."""
    task = get_task(task_name)
    layout = task.sample_layouts(layout_seed, 1)[0]
    op = SimulatedParticipant(ParticipantProfile(reaction_s=0.0, noise=0.0), np.random.default_rng(0))
    op.reset(task, layout, "teleop", 0.05, rng=np.random.default_rng(0))
    return op, task, layout


def test_a_slowly_pushed_object_is_noticed_and_gripped():
    from ilsa.robot import Observation, StepEvents
    from ilsa.tasks.base import HOME_RPY

    op, task, layout = _steady_participant("pill", 21)
    bottle0 = np.asarray(layout.obj("bottle"), float)
    gripped_at = None
    for i in range(12):  # the hand creeps 1 mm per 50 ms step and pushes the bottle along (+x)
        bottle = bottle0 + np.array([0.001 * i, 0.0, 0.0])
        objs = {k: np.asarray(layout.obj(k), float) for k in layout.objects}
        objs["bottle"] = bottle
        obs = Observation(time_s=20.0 + 0.05 * i, ee_pos=bottle - np.array([0.01, 0.0, 0.0]),
                          ee_rpy=np.asarray(HOME_RPY, float), gripper=0.0, objects=objs, phase=2,
                          drawer_opening=0.14)
        op.act(obs, StepEvents(), None)
        if op._pending == "grip":
            gripped_at = i
            break
    # seen within about PUSH_WINDOW_S (measured: judged per step, such a push went unnoticed and the
    # bottle was pushed off the housing; the trial timed out at 300 s)
    assert gripped_at is not None and gripped_at <= 7


def test_an_object_pushed_by_the_side_of_a_finger_makes_the_participant_pull_back_not_grip():
    from ilsa.geometry import rpy_to_matrix
    from ilsa.robot import Observation, StepEvents
    from ilsa.tasks.base import HOME_RPY

    task = get_task("cereal")
    layout = task.sample_layouts(21, 1)[0]
    cup0 = np.asarray(layout.obj("cup"), float)
    rot = rpy_to_matrix(np.asarray(HOME_RPY, float))
    # the cup's centre in the tool frame: 4.4 cm ahead, 4.5 cm across (outside the open fingers'
    # 4.25 cm half-span), 1.5 cm below: a finger's outer side pushes it, 6.5 cm from the TCP (the
    # geometry of a measured teleoperation time-out: the push went unnoticed at that distance, the
    # cup toppled and rolled away, and the participant re-tried the grasp for 300 s)
    offset = rot @ np.array([0.044, 0.045, -0.015])
    op = SimulatedParticipant(ParticipantProfile(reaction_s=0.0, noise=0.0), np.random.default_rng(0))
    op.reset(task, layout, "teleop", 0.05, rng=np.random.default_rng(0))
    sticks = []
    for i in range(16):  # the hand moves along the approach axis and the cup goes with it
        cup = cup0 + 0.002 * i * rot[:, 0]
        objs = {k: np.asarray(layout.obj(k), float) for k in layout.objects}
        objs["cup"] = cup
        obs = Observation(time_s=20.0 + 0.05 * i, ee_pos=cup - offset, ee_rpy=np.asarray(HOME_RPY, float),
                          gripper=0.0, objects=objs, phase=0)
        u = op.act(obs, StepEvents(), None)
        assert op._pending != "grip" and not u.gripper_toggle  # it cannot close on it from there
        sticks.append(np.asarray(u.translation, float))
    # it notices the push and pulls the hand back along the approach axis
    assert any(s @ rot[:, 0] < -0.3 for s in sticks)


def test_endpoint_errors_are_elongated_along_the_line_of_sight():
    from ilsa.operators.simulated import EYE
    prof = ParticipantProfile(perception=0.1, depth_factor=2.5)
    op = SimulatedParticipant(prof, np.random.default_rng(0))
    op._trial_rng = np.random.default_rng(4)
    pos, final = np.array([0.3, 0.0, 0.3]), np.array([0.5, -0.1, 0.1])
    errs = np.array([op._perceive(pos, final) for _ in range(4000)])
    sight = (final - EYE) / np.linalg.norm(final - EYE)
    along = errs @ sight
    across = errs - np.outer(along, sight)
    sd = 0.1 * np.linalg.norm(final - pos)
    assert along.std() == pytest.approx(2.5 * sd, rel=0.06)
    assert np.sqrt((across ** 2).sum(1).mean() / 2) == pytest.approx(sd, rel=0.06)  # per axis across


def test_the_participant_slows_down_near_obstacles_steering_law():
    from ilsa.operators.simulated import _clearance
    from ilsa.geometry import Box
    box = Box("shelf", (0.0, 0.0, 0.0), (0.1, 0.1, 0.1))
    assert _clearance(np.array([0.0, 0.0, 0.25]), [box]) == pytest.approx(0.15)
    assert _clearance(np.array([0.0, 0.0, 0.05]), [box]) == 0.0
    assert _clearance(np.zeros(3), []) == float("inf")
    # a whole teleoperated trial: within steer_width of an obstacle the stick never goes beyond
    # speed * clearance / steer_width (or the smallest push that still moves), except backing off
    from ilsa.operators.simulated import BACKOFF_S, MIN_PUSH
    task = get_task("pill")  # the handle is on the drawer's front: the hand works close to it
    layout = task.sample_layouts(21, 1)[0]
    prof = ParticipantProfile(noise=0.0, reaction_s=0.0, steer_width=0.15)
    res = run_trial(KinematicRobot(task), task, layout, "teleop", SimulatedParticipant(prof, np.random.default_rng(0)), seed=0)
    obstacles = task.obstacles(layout, drawer_opening=0.0)  # phase 0 (reach the handle): the drawer is shut
    touched = [r.t for r in res.records if r.contacts]
    checked = 0
    for r in res.records:
        mag = float(np.max(np.abs(r.user_action)))
        c = _clearance(np.asarray(r.ee_pos), obstacles)
        if r.phase != 0 or mag == 0 or r.rotation_mode or c >= prof.steer_width or any(0 <= r.t - t <= BACKOFF_S + 0.1 for t in touched):
            continue
        checked += 1
        assert mag <= max(MIN_PUSH, prof.speed * min(1.0, (c + 0.005) / prof.steer_width)) + 1e-9  # c + one step
    assert checked > 10


def test_corrections_use_one_stick_at_a_time():
    prof = ParticipantProfile(noise=0.0, perception=0.12, depth_factor=3.0, align_tol=0.006)
    res = _trial("teleop", profile=prof, seed=3)
    moving = [np.asarray(r.user_action) for r in res.records if r.executed == Executed.USER and not r.rotation_mode]
    xy_only = sum(1 for u in moving if np.any(u[:2] != 0) and u[2] == 0)
    z_only = sum(1 for u in moving if u[2] != 0 and not np.any(u[:2] != 0))
    assert xy_only > 0 and z_only > 0


def test_on_the_final_approach_the_participant_goes_along_with_a_robot_heading_near_its_belief():
    prof = ParticipantProfile(perception=0.1)
    op = SimulatedParticipant(prof, np.random.default_rng(0))
    final = np.array([0.5, 0.0, 0.1])
    pos = np.array([0.3, 0.0, 0.1])
    rec = StepRecord(t=0.0, state=[], user_action=[1, 0, 0], a_m=[0] * 6, a_f=[1, 0, 0, 0, 0, 0], cosine=1.0,
                     executed=Executed.ROBOT, executed_action=[1, 0, 0, 0, 0, 0], gripper=0.0, rotation_mode=False,
                     phase=0, ee_pos=list(pos - [0.005, 0, 0]), ee_rpy=[0, 0, 0])
    op._aim, op._stick = np.array([0.0, 0.02, 0.0]), "xy"  # believes the target 2 cm to the side
    op._follow_robot(pos, rec, final)  # the robot heads at the true target: within 2 SD (0.02 m * sqrt 3)
    np.testing.assert_allclose(op._aim, [0.0, 0.0, 0.0], atol=1e-12)
    assert op._stick is None
    op._aim = np.array([0.0, 0.15, 0.0])  # far off the robot's line: it keeps its own aim
    op._follow_robot(pos, rec, final)
    np.testing.assert_allclose(op._aim, [0.0, 0.15, 0.0])


def test_pulling_a_drawer_the_participant_aims_the_handle_not_the_fingers():
    from ilsa.robot import Observation, StepEvents
    task = get_task("pill")
    layout = task.sample_layouts(3, 1)[0]
    op = SimulatedParticipant(ParticipantProfile(reaction_s=0.0), np.random.default_rng(0))
    op.reset(task, layout, "teleop", 0.05, rng=np.random.default_rng(0))
    handle = np.asarray(layout.obj("handle"), float) - np.array([0.05, 0.0, 0.0])  # half pulled
    hand = handle + np.array([0.0, 0.01, 0.02])  # held 1 cm to the side and 2 cm above its centre
    objects = {k: np.asarray(v, float) for k, v in layout.objects.items()}
    objects["handle"] = handle
    obs = Observation(time_s=1.0, ee_pos=hand, ee_rpy=np.zeros(3), gripper=1.0, objects=objects, phase=1,
                      grasped="handle", drawer_opening=0.05)
    op.act(obs, StepEvents(), None)
    goal = task.phases(layout)[1].target_pos  # where the handle goes
    np.testing.assert_allclose(op._route[-1], goal + (hand - handle), atol=1e-12)
    np.testing.assert_allclose(op._route[-1][1:], hand[1:], atol=1e-12)  # along the slide only


def _exact_pill_participant(reaction_s: float, condition: str = "teleop", **profile):
    """A noiseless participant with perfect perception (align_tol 8.3 mm; other profile fields from
    `profile`), reset for `condition` on pill layout 3: (participant, layout, the layout's object
    positions)."""
    task = get_task("pill")
    layout = task.sample_layouts(3, 1)[0]
    op = SimulatedParticipant(ParticipantProfile(reaction_s=reaction_s, noise=0.0, perception=0.0, align_tol=0.0083,
                                                 **profile), np.random.default_rng(0))
    op.reset(task, layout, condition, 0.05, rng=np.random.default_rng(0))
    return op, layout, {k: np.asarray(v, float) for k, v in layout.objects.items()}


def _pill_stepper(op, objects, moved=(0.0,) * 6):
    """step(t, pos, executed, prev=pos) -> the stick `op` sends with the hand at `pos` in the pill
    task's phase 2 (drawer open), the previous step having executed `executed` (the action `moved`)
    with the hand at `prev`."""
    from ilsa.robot import Observation, StepEvents

    def step(t, pos, executed, prev=None):
        last = StepRecord(t=t - 0.05, state=[], user_action=[0, 0, 1], a_m=[0] * 6, a_f=[1, 0, 0, 0, 0, 0],
                          cosine=0.0, executed=executed, executed_action=list(moved), gripper=0.0,
                          rotation_mode=False, phase=2, ee_pos=list(pos if prev is None else prev), ee_rpy=[0, 0, 0])
        obs = Observation(time_s=t, ee_pos=pos, ee_rpy=np.zeros(3), gripper=0.0, objects=objects, phase=2,
                          drawer_opening=0.14)
        return op.act(obs, StepEvents(), last).translation

    return step


def test_one_stick_corrections_converge_when_each_axis_group_alone_is_within_tolerance():
    # measured dead-lock: 6.3 mm off in x-y and 6.6 mm in z, tolerance 8.3 mm, 9.1 mm in all: each
    # one-stick correction "arrived" at once (its own axes within 8.3 mm) and nothing ever moved
    from ilsa.robot import Observation, StepEvents
    op, layout, objects = _exact_pill_participant(reaction_s=0.0)
    bottle = np.asarray(layout.obj("bottle"), float)
    hand = bottle + np.array([0.0163, 0.0004, 0.0066])  # the grasp target is 1 cm past the centre

    def obs(t):
        return Observation(time_s=t, ee_pos=hand, ee_rpy=np.zeros(3), gripper=0.0, objects=objects, phase=2,
                           drawer_opening=0.14)
    op.act(obs(0.0), StepEvents(), None)
    op._idx = len(op._route) - 1  # on the final approach
    op._subs = 1  # the first submovement is over: corrections from here
    pushes = [np.any(op.act(obs(0.05 * i), StepEvents(), None).translation != 0) for i in range(1, 40)]
    runs = [len(r) for r in "".join("1" if p else "0" for p in pushes).split("0") if r]
    assert runs and max(runs) >= 3  # a correction keeps pushing until the hand has moved


def test_a_correction_the_robot_carried_off_on_the_other_axes_is_followed_by_one_on_both_sticks():
    # measured loop: the updated policy answered the x stick with forward and up and the z stick
    # with down and back; correcting one stick at a time, the participant stayed 1-2 cm from the
    # place point for 20 s, each correction undoing the last
    from ilsa.robot import Observation, StepEvents

    def next_push(started_at):
        op, layout, objects = _exact_pill_participant(reaction_s=0.0, condition="ilsa")
        grasp = np.asarray(layout.obj("bottle"), float) + np.array([0.01, 0.0, 0.0])  # 1 cm past the centre
        hand = grasp + np.array([-0.02, 0.0, 0.02])  # 2 cm short and 2 cm high

        def obs(t):
            return Observation(time_s=t, ee_pos=hand, ee_rpy=np.zeros(3), gripper=0.0, objects=objects, phase=2,
                               drawer_opening=0.14)
        op.act(obs(0.0), StepEvents(), None)
        op._idx = len(op._route) - 1  # on the final approach
        op._subs, op._aim = 2, None  # an x-y correction has just ended: the next one starts now
        op._stick, op._stick_from = "xy", grasp + started_at
        return op.act(obs(0.05), StepEvents(), None).translation

    carried = next_push(np.array([-0.04, 0.0, 0.0]))  # began level with the grasp point: z error grew 2 cm
    assert carried[0] > 0 and carried[2] < 0  # forward and down together
    kept = next_push(np.array([-0.04, 0.0, 0.02]))  # began as high as it is now: one stick again
    assert (kept[2] != 0) != bool(np.any(kept[:2]))  # exactly one stick pushed


def test_a_hand_on_the_table_backs_away_upward_not_toward_the_nearest_box():
    # measured dead-lock: taking the nearest box (the drawer) for the table, the hand backed off
    # along the table top, touched it again, and so on until the time-out
    from ilsa.geometry import Box
    op = SimulatedParticipant(ParticipantProfile(), np.random.default_rng(0))
    drawer = Box("drawer", (0.5, 0.0, 0.05), (0.05, 0.1, 0.05))
    away = op._away_from(np.array([0.40, 0.0, 0.03]), ("table",), [drawer])
    np.testing.assert_allclose(away, [0.0, 0.0, 1.0])
    both = op._away_from(np.array([0.44, 0.0, 0.03]), ("table", "drawer"), [drawer])
    assert both[2] > 0 and both[0] < 0  # up, and away from the drawer it also touches


def test_the_participant_lets_go_a_reaction_time_before_a_moving_hand_reaches_the_target():
    # measured: letting go only once the hand had arrived, the inputs still queued for the reaction
    # time carried it about 1 cm past a grasp point or a drawer handle, the correction overshot the
    # other way, and trials took 81-117 s instead of 44-48 s
    from ilsa.robot import Observation, StepEvents
    op, layout, objects = _exact_pill_participant(reaction_s=0.25)

    def obs(t, hand):
        return Observation(time_s=t, ee_pos=hand, ee_rpy=np.zeros(3), gripper=0.0, objects=objects, phase=2,
                           drawer_opening=0.14)
    far = np.asarray(layout.obj("bottle"), float) + np.array([-0.2, 0.0, 0.0])
    op.act(obs(0.0, far), StepEvents(), None)
    target = op._route[-1].copy()
    op._idx = len(op._route) - 1  # on the final approach, aiming at the true target
    op._aim, op._stick = np.zeros(3), None
    hand = target - np.array([0.015, 0.0, 0.0])  # 1.5 cm short, moving 4 mm per step toward it
    last = StepRecord(t=0.95, state=[], user_action=[1, 0, 0], a_m=[0] * 6, a_f=[0] * 6, cosine=float("nan"),
                      executed=Executed.USER, executed_action=[1, 0, 0, 0, 0, 0], gripper=0.0, rotation_mode=False,
                      phase=2, ee_pos=list(hand - [0.004, 0.0, 0.0]), ee_rpy=[0, 0, 0])
    op.act(obs(1.0, hand), StepEvents(), last)
    # five more steps of queued input will carry the hand 2 cm: it lets go now and looks again
    assert op._aim is None and op._busy_until > 1.0


def test_the_participants_picture_of_the_hand_matches_the_simulated_gripper():
    # the participant keeps its own numbers (the operators do not import the simulator); they must
    # describe the gripper it sees
    from ilsa.operators import simulated as sim_op
    from ilsa.sim.gen3 import GRIPPER
    assert sim_op.HAND_DEPTH == pytest.approx(GRIPPER.finger_len - GRIPPER.tip_beyond_tcp)
    assert sim_op.HAND_REACH == pytest.approx(GRIPPER.tip_beyond_tcp)
    assert sim_op.HAND_SPAN == pytest.approx(GRIPPER.open_gap / 2)
    from ilsa.sim.env import GRASP_X_RANGE, GRASP_Y_TOL
    assert sim_op.PADS == pytest.approx(GRASP_X_RANGE) and sim_op.PADS_CENTRED == pytest.approx(GRASP_Y_TOL)


def test_a_grip_decided_on_a_push_stands_while_the_object_is_between_the_pads():
    # measured: a grip the participant decided because the hand pushed the cup along in its grip
    # was called off whenever the hand was not also at its aimed grasp point; the robot carried
    # the hand forward, the participant pulled it back, and the cycle took 120 s of a 144 s trial
    from ilsa.robot import Observation, StepEvents
    op, layout, objects = _exact_pill_participant(reaction_s=0.0)
    bottle = np.asarray(layout.obj("bottle"), float)

    def obs(t, hand):
        return Observation(time_s=t, ee_pos=hand, ee_rpy=np.zeros(3), gripper=0.0, objects=objects, phase=2,
                           drawer_opening=0.14)
    op.act(obs(0.0, bottle + np.array([-0.2, 0.0, 0.0])), StepEvents(), None)
    hand = bottle + np.array([0.028, 0.0, 0.0])  # the bottle 2.8 cm behind the TCP: in the pads,
    # 1.8 cm past the aimed grasp point (1 cm past the centre), beyond 1.5 alignment tolerances

    def grips(on_push: bool) -> bool:
        op._pending, op._grip_on_push, op._busy_until, op._await_until = "grip", on_push, -1.0, None
        return op.act(obs(1.0, hand), StepEvents(), None).gripper_toggle

    assert grips(True)  # decided on the push: the bottle is still between the pads
    assert not grips(False)  # decided at the target: the hand drifted off it, re-align first
    op._grip = 0.0
    hand = bottle + np.array([0.045, 0.0, 0.0])  # 4.5 cm: between the fingers, not the pads
    assert not grips(True)
    hand = bottle + np.array([0.028, 0.0, 0.039])  # in the pads' reach but 3.9 cm above the centre
    assert not grips(True)  # (measured: such a grip held the cup, and the pour never counted)


def test_a_participant_whose_hand_let_go_of_the_handle_mid_phase_goes_back_and_grasps_it_again():
    # measured: a retry of the handle's grasp, decided a reaction time before the grasp registered,
    # opened the hand as the pull began; at the pull target with the gripper open (the phase's end
    # state) the participant waited there until the 300 s time-out
    from ilsa.robot import Observation, StepEvents
    op, layout, objects = _exact_pill_participant(reaction_s=0.0)
    handle = np.asarray(layout.obj("handle"), float)
    pull_target = np.asarray(get_task("pill").phases(layout)[1].target_pos, float)

    def obs(t, hand, grasped, gripper):
        return Observation(time_s=t, ee_pos=hand, ee_rpy=np.zeros(3), gripper=gripper, objects=objects,
                           phase=1, grasped=grasped, drawer_opening=0.0)
    op._grip = 1.0
    op.act(obs(0.0, handle.copy(), "handle", 1.0), StepEvents(), None)  # the pull begins, handle in hand
    np.testing.assert_allclose(op._route[-1], pull_target, atol=1e-9)
    op._grip = 0.0  # the late retry opened the hand: the handle stays on the closed drawer
    away = pull_target.copy()  # and the hand went on to where the handle should have gone
    u = op.act(obs(5.0, away, None, 0.0), StepEvents(), None)
    assert op._regrasp is not None and op._regrasp.gripper_after == 1.0
    assert op._route[-1][0] > away[0] + 0.05  # back toward the handle, not waiting at the target
    assert u.translation[0] > 0
    toggled = False  # at the handle's grasp point it closes the hand again
    grasp_point = handle + np.array([GRASP_DEPTH, 0.0, 0.0])
    for i in range(200):
        if op.act(obs(6.0 + 0.05 * i, grasp_point, None, 0.0), StepEvents(), None).gripper_toggle:
            toggled = True
            break
    assert toggled and op._grip == 1.0
    op.act(obs(20.0, grasp_point, "handle", 1.0), StepEvents(), None)  # held again: on with the pull
    assert op._regrasp is None
    np.testing.assert_allclose(op._route[-1], pull_target + (grasp_point - handle), atol=1e-9)


def test_the_participant_counter_steers_against_sustained_drift_not_against_a_single_robot_step():
    # measured: judged on the last step alone, a participant correcting the hand's height at the
    # pill bottle counter-steered against every single 3 mm step the robot took along x; the robot
    # followed the counter-steer a reaction time later, each such step ended the pause that would
    # have handed over the override, and the cycle took 60 s of a 103.2 s trial
    op, layout, objects = _exact_pill_participant(reaction_s=0.0)
    step = _pill_stepper(op, objects, moved=(1.0, 0, 0, 0, 0, 0))
    start = np.asarray(layout.obj("bottle"), float) + np.array([-0.25, 0.0, 0.0])  # well below the safe height

    pos, t = start.copy(), 0.0
    u0 = step(t, pos, Executed.PAUSED)  # its push along its route
    assert np.linalg.norm(u0) > 0.5
    for _ in range(5):  # the robot stands paused against it ...
        t += 0.05
        step(t, pos, Executed.PAUSED)
    t += 0.05  # ... then takes one 3 mm step along +x
    u = step(t, pos + [0.003, 0, 0], Executed.ROBOT, prev=pos)
    # one step is no drift: it keeps pushing its own way (only eased off near the housing)
    assert u @ u0 / (np.linalg.norm(u) * np.linalg.norm(u0)) > 0.9999
    pos = pos + [0.003, 0, 0]
    for _ in range(5):  # the robot keeps driving along +x
        t += 0.05
        u = step(t, pos + [0.003, 0, 0], Executed.ROBOT, prev=pos)
        pos = pos + [0.003, 0, 0]
    assert u[0] - u[2] * u0[0] / u0[2] < -0.3  # sustained drift: it counter-steers along -x


def test_a_pushed_object_is_followed_wherever_it_stands_but_a_fallen_one_only_a_little_way():
    # measured: with every object followed at most TRACK_LIMIT, a cup pushed 24 cm along the shelf's
    # back panel had the participant toggle the gripper 8 cm from it for 250 s (ablation, C2)
    from ilsa.operators.simulated import STANDING_TOL, TRACK_LIMIT
    from ilsa.robot import Observation, StepEvents
    op, task, layout = _steady_participant("cereal", 5)
    home = np.asarray(layout.obj("cup"), float)

    def target(cup):
        objs = {k: np.asarray(v, float) for k, v in layout.objects.items()}
        objs["cup"] = cup
        obs = Observation(time_s=1.0, ee_pos=home + np.array([-0.3, 0.0, 0.1]), ee_rpy=np.zeros(3), gripper=0.0,
                          objects=objs, phase=0)
        op.act(obs, StepEvents(), None)
        return op._route[-1] - np.array([GRASP_DEPTH, 0.0, 0.0])  # the aimed point less the grasp depth

    standing = home + np.array([0.14, -0.19, 0.0])  # pushed 24 cm, still upright
    np.testing.assert_allclose(target(standing), standing, atol=1e-9)
    fallen = home + np.array([0.14, -0.19, -2 * STANDING_TOL])  # the same, lying on its side
    assert np.linalg.norm(target(fallen) - home) == pytest.approx(TRACK_LIMIT)


def _pill_participant_on_route(**profile):
    """A noiseless participant without reaction delay on pill layout 3, its route planned from 25 cm
    in front of the bottle, its hand held still 10 cm short of the route's first waypoint and 2 cm
    below it: (step(t, pos, executed_before) -> stick, that position, the time)."""
    op, layout, objects = _exact_pill_participant(reaction_s=0.0, condition="static", **profile)
    step = _pill_stepper(op, objects)
    step(0.0, np.asarray(layout.obj("bottle"), float) + np.array([-0.25, 0.0, 0.0]), Executed.IDLE)
    pos = op._route[op._idx] - np.array([0.10, 0.0, 0.02])
    for k in range(6):  # the hand stands still there: no drift to counter-steer against
        step(0.05 * (k + 1), pos, Executed.IDLE)
    return step, pos, 0.3


def test_pushing_through_a_pause_pushes_harder_the_way_it_meant_to_go():
    # measured: pushing each stick to full deflection through a pause turned a participant who
    # pulled a cup out from under the shelf, 2 cm too high, into one pushing 45 degrees down into the
    # table; the policy, updated to pull the cup out, did not agree with that and the robot paused again
    from ilsa.operators.simulated import MIN_PUSH
    speed = ParticipantProfile().speed
    step, pos, t = _pill_participant_on_route()
    driving = step(t + 0.05, pos, Executed.ROBOT)
    assert driving[2] == pytest.approx(MIN_PUSH) and driving[0] > 2 * driving[2]  # mostly along x
    step, pos, t = _pill_participant_on_route(persistence=1.0)
    paused = step(t + 0.05, pos, Executed.PAUSED)
    assert paused @ driving / (np.linalg.norm(paused) * np.linalg.norm(driving)) > 0.9999  # the same way
    assert max(np.linalg.norm(paused[:2]), abs(paused[2])) == pytest.approx(speed)  # ... and firmly


def test_a_participant_who_sees_the_cereal_miss_the_bowl_moves_the_cup_over_it():
    # measured: a cup gripped 2.7 cm off its centre was rolled at the pour position 14.1 cm from the
    # bowl, 1 mm outside the pour's 14 cm; the participant, at its target with the roll done, waited
    # there until the 300 s time-out
    from ilsa.operators.simulated import HELD_GOAL_MARGIN
    from ilsa.robot import Observation, StepEvents
    from ilsa.tasks.cereal import POUR_ROLL, POUR_XY_TOL
    task = get_task("cereal")
    layout = task.sample_layouts(0, 1)[0]
    bowl = layout.obj("bowl")
    hand = task.pour_pos(layout)
    rpy = np.array([POUR_ROLL, 0.0, 0.0])

    def at_the_pour(cup_off_y: float) -> tuple[SimulatedParticipant, list]:
        op = SimulatedParticipant(ParticipantProfile(reaction_s=0.0, noise=0.0, perception=0.0), np.random.default_rng(0))
        op.reset(task, layout, "teleop", 0.05, rng=np.random.default_rng(0))
        cup = bowl + np.array([0.0, cup_off_y, 0.1])
        objects = {"cup": cup, "bowl": bowl, "shelf": layout.obj("shelf")}
        inputs = [op.act(Observation(time_s=0.05 * k, ee_pos=hand, ee_rpy=rpy, gripper=1.0, objects=objects,
                                     phase=2, grasped="cup"), StepEvents(), None) for k in range(60)]
        return op, inputs

    op, inputs = at_the_pour(-(POUR_XY_TOL - 0.005))  # the cereal lands inside: it holds the pour
    assert not any(np.any(u.translation != 0) for u in inputs)
    assert np.allclose(op._route[-1], hand)
    op, inputs = at_the_pour(-(POUR_XY_TOL + 0.001))  # 1 mm outside: it moves the hand toward the bowl
    shift = op._route[-1] - hand
    assert shift[1] == pytest.approx(POUR_XY_TOL + 0.001 - HELD_GOAL_MARGIN * POUR_XY_TOL)
    assert shift[0] == pytest.approx(0.0) and shift[2] == pytest.approx(0.0)
    assert any(u.translation[1] > 0 for u in inputs)  # out of rotation mode, and on its way (+y)


def test_a_hand_the_robot_carries_off_the_line_to_the_grasp_is_lined_up_across_the_fingers_first():
    # measured: a policy that drifted the open hand 2.6 cm sideways on every approach pushed the
    # cup with a fingertip; the participant backed off and let it approach again, the cup went 16 cm
    # back against the shelf's back panel and along it, and two ablation trials timed out
    from ilsa.operators.simulated import LINE_UP_TOL
    def approach(off_y):
        """push(t, off_y): the stick with the robot carrying the hand in along x, 5 cm short of the
        grasp point and `off_y` across the fingers (the first step at `off_y`)."""
        op, layout, objects = _exact_pill_participant(reaction_s=0.0, condition="ilsa")
        step = _pill_stepper(op, objects, moved=(0.7, 0, 0, 0, 0, 0))
        grasp = np.asarray(layout.obj("bottle"), float) + np.array([0.01, 0.0, 0.0])  # GRASP_DEPTH along x
        step(0.0, grasp + [-0.05, off_y, 0.0], Executed.ROBOT)
        op._idx = len(op._route) - 1  # on the final approach

        clock = [0.0]

        def push(off_y):  # the hand held there for longer than the participant judges motion over
            pos = grasp + np.array([-0.05, off_y, 0.0])
            for _ in range(6):
                clock[0] += 0.05
                u = step(clock[0], pos, Executed.ROBOT, prev=pos - [0.0035, 0.0, 0.0])
            return u
        return push

    push = approach(-0.02)
    u = push(-0.02)  # carried 2 cm off across the fingers: it moves across, not in
    assert u[1] > 0.25 and u[0] == 0.0
    u = push(-0.005)  # still outside half the tolerance: it goes on across
    assert u[1] > 0.25 and u[0] == 0.0
    u = push(-0.5 * LINE_UP_TOL + 0.001)  # lined up: in along the fingers
    assert u[0] > 0.25 and abs(u[1]) < 0.3 * u[0]
    u = approach(-0.9 * LINE_UP_TOL)(-0.9 * LINE_UP_TOL)  # within the tolerance: the robot may carry it in
    assert u[0] > 0.25 and abs(u[1]) < 0.3 * u[0]


def test_the_line_up_is_judged_where_the_moving_hand_will_be_a_reaction_time_later():
    # measured: judged where the hand was, a participant (reaction 0.25 s) let the robot carry the
    # open hand across the 7.5 mm band and past it, 1.5 cm to either side, for 170 s of a pill trial
    from ilsa.operators.simulated import LINE_UP_TOL
    op, layout, _ = _exact_pill_participant(reaction_s=0.25, condition="ilsa")  # 5 steps ahead
    final, rot = np.asarray(layout.obj("bottle"), float), np.eye(3)  # fingers along x, across y

    def line_up(off_y, step_y):  # the robot carried the hand in the last step by `step_y` across
        pos = final + np.array([-0.05, off_y, 0.0])
        last = StepRecord(t=0.0, state=[], user_action=[1, 0, 0], a_m=[0] * 6, a_f=[1, 0, 0, 0, 0, 0], cosine=1.0,
                          executed=Executed.ROBOT, executed_action=[1, 0, 0, 0, 0, 0], gripper=0.0, rotation_mode=False,
                          phase=2, ee_pos=list(pos - [0.0, step_y, 0.0]), ee_rpy=[0, 0, 0])
        return op._lined_up_point(pos, rot, final, last)

    assert line_up(-1.4 * LINE_UP_TOL, 0.002) is not None  # carried off the line: it lines up ...
    assert line_up(-0.8 * LINE_UP_TOL, 0.0) is not None  # ... still off by more than half: on across
    assert line_up(-0.8 * LINE_UP_TOL, 0.0012) is None  # ... moving in so fast it will be: it lets go now
    op._line_up = final
    assert line_up(-0.4 * LINE_UP_TOL, -0.001) is None  # ... within half now, though drifting out


def test_a_submovement_that_gets_no_nearer_its_aim_ends_and_the_participant_looks_again():
    # measured: aiming 7 cm past a drawer's place point, a participant pushed the bottle toward it
    # for 75 s while the updated policy would not go there and drove only the push's up and down
    from ilsa.operators.simulated import SUBMOVE_STALL_S
    op, layout, objects = _exact_pill_participant(reaction_s=0.0, condition="ilsa")
    step = _pill_stepper(op, objects, moved=(0.0, 0, 0.5, 0, 0, 0))
    grasp = np.asarray(layout.obj("bottle"), float) + np.array([0.01, 0.0, 0.0])
    hand = grasp + np.array([-0.06, 0.0, 0.0])
    step(0.0, hand, Executed.ROBOT)
    op._idx, op._subs = len(op._route) - 1, 1  # on the final approach, a correction under way
    op._aim = np.array([0.07, 0.0, 0.0])  # it believes the target is 7 cm past the grasp point
    t, pushes, aims, prev = 0.0, [], [], hand
    for k in range(int((SUBMOVE_STALL_S + 0.5) / 0.05)):  # the robot drives the hand up and down,
        t += 0.05                                          # 4 mm a step, never nearer the aim
        cur = hand + np.array([0.0, 0.0, 0.004 * (k % 2 == 0)])
        pushes.append((t, step(t, cur, Executed.ROBOT, prev=prev)))
        aims.append((t, None if op._aim is None else op._aim.copy()))
        prev = cur
    assert all(u[0] > 0.25 for s, u in pushes)  # pushing toward the target it believes in, then the true one
    held = [a for s, a in aims if s < SUBMOVE_STALL_S - 1e-9]
    assert all(a is not None and np.allclose(a, [0.07, 0, 0]) for a in held)  # the belief holds for a second ...
    assert aims[-1][1] is not None and np.linalg.norm(aims[-1][1]) < 1e-9  # ... then it looked again


def test_a_mapping_error_turns_a_segments_first_push_a_quarter_turn_until_the_participant_sees_it():
    with pytest.raises(ConfigError, match="ParticipantProfile.mapping_error must be in \\[0, 1\\], got 1.5"):
        ParticipantProfile(mapping_error=1.5)
    assert ParticipantProfile.sample(np.random.default_rng(3)).mapping_error == 0.0  # off unless set
    task = get_task("cereal")
    op = SimulatedParticipant(ParticipantProfile(mapping_error=1.0, mapping_error_s=0.5), np.random.default_rng(1))
    op.reset(task, task.sample_layouts(21, 1)[0], "teleop", 0.05)
    push = np.array([0.6, 0.0])
    first = op._mapped(1.0, push, None)
    assert abs(first[0]) < 1e-12 and abs(abs(first[1]) - 0.6) < 1e-12  # forward taken for sideways
    np.testing.assert_allclose(op._mapped(1.4, push, None), first)  # still confused within mapping_error_s
    np.testing.assert_allclose(op._mapped(1.6, push, None), push)  # then it sees the hand go wrong
    op._mapping_drawn = False  # a new segment: drawn again
    assert not np.allclose(op._mapped(2.0, push, None), push)


def _driven(x0: float, dx: float, executed: Executed, steps: int = 6) -> tuple[SimulatedParticipant, StepRecord]:
    """A participant with mapping errors on every segment whose hand the robot (or the user) has
    moved `dx` [m] along x per step for `steps` steps, and the last step's record."""
    task = get_task("cereal")
    op = SimulatedParticipant(ParticipantProfile(mapping_error=1.0, mapping_error_s=0.5), np.random.default_rng(1))
    op.reset(task, task.sample_layouts(21, 1)[0], "ilsa", 0.05)
    for k in range(steps):
        op._hand_seen.append(np.array([x0 + k * dx, 0.0, 0.2]))
    last = StepRecord(t=0.25, state=[], user_action=[1, 0, 0], a_m=[0] * 6, a_f=[1, 0, 0, 0, 0, 0], cosine=1.0,
                      executed=executed, executed_action=[1, 0, 0, 0, 0, 0], gripper=0.0, rotation_mode=False,
                      phase=0, ee_pos=[x0 + (steps - 1) * dx, 0.0, 0.2], ee_rpy=[0, 0, 0])
    return op, last


def test_no_mapping_error_while_the_robot_already_carries_the_hand_the_way_the_participant_means():
    push = np.array([0.6, 0.0])
    op, last = _driven(0.3, 0.004, Executed.ROBOT)  # the policy drives it forward at 0.8 of full speed
    np.testing.assert_allclose(op._mapped(1.0, push, last), push)  # it pushes along: no confusion
    assert op._mapping_drawn  # ... and this segment's draw is spent
    for dx, executed in ((-0.004, Executed.ROBOT),  # the robot drives it the other way
                         (0.0005, Executed.ROBOT),  # it barely moves (0.1 of full speed)
                         (0.004, Executed.USER)):  # the participant's own override moved it
        op, last = _driven(0.3, dx, executed)
        assert not np.allclose(op._mapped(1.0, push, last), push), (dx, executed)


def test_mapping_errors_cost_a_teleoperation_trial_time_and_none_leaves_it_as_it_was():
    base = _trial("teleop", seed=3)
    again = _trial("teleop", seed=3, profile=ParticipantProfile(mapping_error=0.0, mapping_error_s=2.0))
    assert again.summary == base.summary  # probability 0 draws nothing: the same trial
    wrong = _trial("teleop", seed=3, profile=ParticipantProfile(mapping_error=1.0))
    assert wrong.summary.success and wrong.summary.completion_time_s > base.summary.completion_time_s
