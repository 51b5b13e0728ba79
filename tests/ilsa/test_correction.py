import numpy as np

from ilsa.correction import correct_trajectory, override_stretches, raw_trajectory
from ilsa.records import Executed, StepRecord
from ilsa.state import POS_STEP, build_state
from ilsa.tasks import get_task

R, U, P, I = Executed.ROBOT, Executed.USER, Executed.PAUSED, Executed.IDLE
TASK = get_task("cereal")
LAYOUT = TASK.sample_layouts(0, 1)[0]
PHASES = TASK.phases(LAYOUT)


def records(steps):
    """steps: list of (pos (3,), executed, phase); the executed action is the move to the next pos."""
    out = []
    for i, (pos, ex, ph) in enumerate(steps):
        nxt = steps[i + 1][0] if i + 1 < len(steps) else pos
        act = np.zeros(6)
        act[:3] = (np.asarray(nxt) - np.asarray(pos)) / POS_STEP
        s = build_state(TASK, LAYOUT, PHASES, ph, np.asarray(pos, float), np.zeros(3), 0.0)
        out.append(StepRecord(t=0.05 * i, state=s.tolist(), user_action=[0.3, -0.2, 0.1], a_m=[0] * 6, a_f=[0] * 6,
                              cosine=0.0, executed=ex, executed_action=act.tolist(), gripper=0.0,
                              rotation_mode=False, phase=ph, ee_pos=list(map(float, pos)), ee_rpy=[0.0] * 3))
    return out


def x(v, z=0.0):
    return (v, 0.0, z)


def test_override_is_replaced_by_the_straight_line_from_t0_to_t2():
    steps = [(x(0.0), R, 0), (x(0.005), R, 0), (x(0.01), P, 0), (x(0.01), P, 0),
             (x(0.01), U, 0), (x(0.01, -0.005), U, 0), (x(0.01, -0.01), R, 0), (x(0.015, -0.01), R, 0)]
    recs = records(steps)
    assert override_stretches(recs) == [(0, 4, 6)]
    tr = correct_trajectory(recs, TASK, LAYOUT)
    assert tr.source == "corrected"
    # line (0,0,0) -> (0.01,0,-0.01): |d| = 0.01414 m -> 3 steps, then the kept robot steps 6 and 7
    assert len(tr) == 3 + 2
    np.testing.assert_allclose(tr.states[:3, :3], [[0, 0, 0], [0.01 / 3, 0, -0.01 / 3], [0.02 / 3, 0, -0.02 / 3]], atol=1e-6)
    np.testing.assert_allclose(tr.actions[:3, :3], np.full((3, 3), [0.01 / 3, 0, -0.01 / 3]) / POS_STEP, atol=1e-4)
    np.testing.assert_allclose(tr.states[3:, :3], [[0.01, 0, -0.01], [0.015, 0, -0.01]], atol=1e-6)
    np.testing.assert_allclose(tr.actions[3, :3], [1, 0, 0], atol=1e-5)
    # synthetic a_u on the line: +x, z negative, y (no motion) on the negative side
    assert np.all(tr.user[:3, 0] > 0) and np.all(tr.user[:3, 2] <= 0) and np.all(tr.user[:3, 1] <= 0)
    np.testing.assert_allclose(tr.user[3:], [[0.3, -0.2, 0.1]] * 2, atol=1e-6)  # real inputs kept


def test_override_at_the_very_start_starts_the_line_at_the_first_pose():
    steps = [(x(0.0), U, 0), (x(0.0, 0.005), U, 0), (x(0.0, 0.01), R, 0), (x(0.005, 0.01), R, 0)]
    recs = records(steps)
    assert override_stretches(recs) == [(0, 0, 2)]
    tr = correct_trajectory(recs, TASK, LAYOUT)
    np.testing.assert_allclose(tr.states[:, :3], [[0, 0, 0], [0, 0, 0.005], [0, 0, 0.01], [0.005, 0, 0.01]], atol=1e-6)


def test_back_to_back_overrides_chain_into_a_connected_path():
    steps = [(x(0.0), R, 0), (x(0.005), U, 0), (x(0.005, 0.005), R, 0), (x(0.01, 0.005), U, 0),
             (x(0.01, 0.01), P, 0), (x(0.01, 0.01), U, 0), (x(0.01, 0.015), R, 0)]
    recs = records(steps)
    # the second episode runs from t1=3 over the pause to the resume at 6; its t0 is the first's t2
    assert override_stretches(recs) == [(0, 1, 2), (2, 3, 6)]
    tr = correct_trajectory(recs, TASK, LAYOUT)
    pos = tr.states[:, :3]
    np.testing.assert_allclose(pos[0], [0, 0, 0], atol=1e-7)
    np.testing.assert_allclose(pos[-1], [0.01, 0, 0.015], atol=1e-6)
    # connected: each state + its action lands on the next state
    np.testing.assert_allclose(pos[:-1] + tr.actions[:-1, :3] * POS_STEP, pos[1:], atol=1e-6)
    assert np.linalg.norm(np.diff(pos, axis=0), axis=1).max() <= POS_STEP + 1e-7


def test_override_to_the_end_ends_the_line_at_the_last_pose():
    steps = [(x(0.0), R, 0), (x(0.005), R, 0), (x(0.005), U, 0), (x(0.005, -0.005), U, 0), (x(0.005, -0.01), U, 0)]
    recs = records(steps)
    assert override_stretches(recs) == [(0, 2, 4)]
    tr = correct_trajectory(recs, TASK, LAYOUT)
    end = np.array([0.005, 0, -0.01])
    np.testing.assert_allclose(tr.states[-1, :3] + tr.actions[-1, :3] * POS_STEP, end, atol=1e-6)
    assert len(tr) == 3  # ceil(0.01118 / 0.005)


def test_stretches_never_cross_a_phase_change():
    steps = [(x(0.0), R, 0), (x(0.005), U, 0), (x(0.01), U, 0), (x(0.01, 0.005), U, 1), (x(0.01, 0.01), R, 1)]
    recs = records(steps)
    assert override_stretches(recs) == [(0, 1, 3), (3, 3, 4)]
    tr = correct_trajectory(recs, TASK, LAYOUT)
    assert list(tr.phase) == [0, 0, 0, 1, 1]  # ceil(0.01118 / 0.005) = 3 steps, then 1 + the kept robot step
    assert np.all(tr.states[tr.phase == 1, 14] == 1.0)  # phase-1 one-hot


def test_without_overrides_robot_steps_are_kept_and_pauses_dropped():
    steps = [(x(0.0), R, 0), (x(0.005), P, 0), (x(0.005), I, 0), (x(0.005), R, 0), (x(0.01), R, 0)]
    recs = records(steps)
    tr = correct_trajectory(recs, TASK, LAYOUT)
    np.testing.assert_allclose(tr.states[:, 0], [0.0, 0.005, 0.01], atol=1e-7)
    np.testing.assert_allclose(tr.actions, np.array([r.executed_action for r in recs])[[0, 3, 4]], atol=1e-6)


def test_raw_trajectory_keeps_overrides_as_recorded():
    steps = [(x(0.0), R, 0), (x(0.005), P, 0), (x(0.005), U, 0), (x(0.005, -0.005), R, 0)]
    recs = records(steps)
    tr = raw_trajectory(recs)
    assert tr.source == "raw" and len(tr) == 3
    np.testing.assert_allclose(tr.actions[1, :3], [0, 0, -1], atol=1e-6)


def test_correction_is_deterministic_and_empty_input_gives_empty_trajectory():
    steps = [(x(0.0), U, 0), (x(0.0, 0.005), U, 0), (x(0.0, 0.01), R, 0)]
    a, b = correct_trajectory(records(steps), TASK, LAYOUT), correct_trajectory(records(steps), TASK, LAYOUT)
    np.testing.assert_array_equal(a.user, b.user)
    assert len(correct_trajectory([], TASK, LAYOUT)) == 0
    assert len(raw_trajectory(records([(x(0.0), I, 0)]))) == 0


def test_slow_robot_steps_are_sped_up_to_the_released_codes_floor_and_rotations_kept():
    from ilsa.correction import SLOW_FLOOR, sped_up

    steps = [(x(0.0), R, 0), (x(0.002), R, 0), (x(0.007), R, 0), (x(0.0075), R, 0), (x(0.0075), P, 0)]
    recs = records(steps)  # kept robot steps of 0.4, 1.0 and 0.1 of full speed
    tr = correct_trajectory(recs, TASK, LAYOUT)
    np.testing.assert_allclose(tr.actions[:3, 0], [SLOW_FLOOR, 1.0, 0.1], atol=1e-6)  # 0.1: no motion
    np.testing.assert_allclose(tr.states[:, 0], [0.0, 0.002, 0.007, 0.0075], atol=1e-7)  # states as recorded
    a = sped_up(np.array([0.3, -0.3, 0.0, 0.5, 0.0, -0.2]))
    np.testing.assert_allclose(a[:3], np.array([1, -1, 0]) * SLOW_FLOOR / np.sqrt(2), atol=1e-6)
    np.testing.assert_allclose(a[3:], [0.5, 0.0, -0.2])  # the rotation as it was
    np.testing.assert_allclose(sped_up(np.array([0.05, 0, 0, 1.0, 0, 0])), [0.05, 0, 0, 1.0, 0, 0])  # pouring
