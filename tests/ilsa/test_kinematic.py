import numpy as np
import pytest

from ilsa.exceptions import DataError
from ilsa.kinematic import (TrajectorySet, generate_kinematic, interpolate_path, interpolate_segment,
                            synthetic_user_action)
from ilsa.state import POS_STEP, ROT_STEP, SLICES
from ilsa.tasks import get_task


def test_synthetic_user_action_signs_follow_target_direction():
    rng = np.random.default_rng(0)
    for _ in range(200):
        d = rng.normal(size=3)
        d[rng.integers(3)] = 0.0  # a tie goes to the negative side ("otherwise")
        u = synthetic_user_action(rng, d)
        assert np.all((u >= 0)[d > 0]) and np.all((u <= 0)[d <= 0])
        assert np.all(np.abs(u) <= 1)


def test_interpolate_segment_uses_the_larger_of_position_and_rotation_steps():
    p, r = interpolate_segment(np.zeros(3), np.zeros(3), np.array([0.0123, 0, 0]), np.zeros(3))
    assert len(p) - 1 == 3  # ceil(0.0123 / 0.005)
    np.testing.assert_allclose(p[-1], [0.0123, 0, 0])
    p, r = interpolate_segment(np.zeros(3), np.zeros(3), np.array([0.001, 0, 0]), np.array([-2.0, 0, 0]))
    assert len(p) - 1 == 50  # ceil(2.0 / 0.04) rotation dominates
    steps = np.linalg.norm(np.diff(p, axis=0), axis=1)
    assert steps.max() <= POS_STEP + 1e-12
    assert np.abs(np.diff(r, axis=0)).max() <= ROT_STEP + 1e-12


def test_interpolate_path_wraps_rotation_the_short_way_and_keeps_via_points():
    poses = [(np.zeros(3), np.array([3.0, 0, 0])), (np.array([0.01, 0, 0]), np.array([-3.0, 0, 0])),
             (np.array([0.01, 0.01, 0]), np.array([-3.0, 0, 0]))]
    p, r = interpolate_path(poses)
    # 3.0 -> -3.0 is 0.283 rad the short way: ceil(0.2832 / 0.04) = 8 steps, then 2 position steps
    assert len(p) == 1 + 8 + 2
    np.testing.assert_allclose(p[8], [0.01, 0, 0])


def test_kinematic_trajectories_follow_the_phase_targets():
    task = get_task("pill")
    ts = generate_kinematic(task, n=3, seed=5)
    layouts = task.sample_layouts(5, 3, pretraining=True)
    for traj, lay in zip(ts, layouts):
        phases = task.phases(lay)
        np.testing.assert_allclose(traj.states[0, SLICES["ee_pos"]], lay.start_pos, atol=1e-6)
        # integrating a_r reproduces the positions
        pos = traj.states[0, :3] + np.cumsum(traj.actions[:, :3] * POS_STEP, axis=0)
        np.testing.assert_allclose(pos[:-1], traj.states[1:, :3], atol=1e-5)
        for k, ph in enumerate(phases):
            rows = traj.states[traj.phase == k]
            np.testing.assert_allclose(rows[-1, :3], ph.target_pos, atol=1e-5)  # phase ends at its target
            np.testing.assert_allclose(rows[:, SLICES["target_pos"]], np.broadcast_to(ph.target_pos, (len(rows), 3)), atol=1e-6)
            assert rows[0, 13 + k] == 1.0
            want_grip = 0.0 if k == 0 else phases[k - 1].gripper_after
            assert np.all(rows[:, 6] == want_grip)
        assert np.all(np.abs(traj.actions) <= 1 + 1e-6)
        # a_u signs point toward the phase target
        tgt = traj.states[:, SLICES["target_pos"]]
        d = tgt - traj.states[:, :3]
        assert np.all((traj.user > 0) == (d > 0))


def test_kinematic_data_are_seeded_and_hash_is_stable():
    task = get_task("cereal")
    a, b, c = generate_kinematic(task, 4, seed=1), generate_kinematic(task, 4, seed=1), generate_kinematic(task, 4, seed=2)
    assert a.content_hash() == b.content_hash() != c.content_hash()
    assert len(generate_kinematic(task).trajectories) == 50


def test_trajectory_set_round_trips_and_detects_damage(tmp_path):
    ts = generate_kinematic(get_task("cereal"), 3, seed=0)
    path = tmp_path / "k.npz"
    h = ts.save(path)
    back = TrajectorySet.load(path)
    assert back.content_hash() == h == ts.content_hash()
    assert back.task == "cereal" and back.seed == 0 and len(back) == 3
    np.testing.assert_array_equal(back.trajectories[2].actions, ts.trajectories[2].actions)
    # tamper: rewrite one array keeping the old meta
    with np.load(path) as z:
        d = {k: z[k] for k in z.files}
    d["actions"] = d["actions"] + 1
    np.savez(path, **d)
    with pytest.raises(DataError, match="damaged"):
        TrajectorySet.load(path)
    with pytest.raises(DataError, match="does not exist"):
        TrajectorySet.load(tmp_path / "missing.npz")
    with pytest.raises(DataError, match=r"is a folder; give a \.npz file"):
        TrajectorySet.load(tmp_path)
    (tmp_path / "text.npz").write_text("not an archive")
    with pytest.raises(DataError, match=r"text\.npz' is not a \.npz archive; give one written by TrajectorySet\.save"):
        TrajectorySet.load(tmp_path / "text.npz")


def test_cereal_pretraining_carries_run_toward_the_user_as_well():
    """The pretraining data place cup and bowl anywhere in the workspace (paper §III-B), so some
    carries come toward the user (-x): the heads have produced the motion an update under the shelf
    needs (measured: on the study scene's layouts alone no carry step ever had a_x < -0.03)."""
    ts = generate_kinematic(get_task("cereal"), seed=0)
    carry = np.concatenate([t.actions[t.phase == 1] for t in ts])
    assert (carry[:, 0] < -0.5).mean() > 0.05 and (carry[:, 2] > 0.5).mean() > 0.3
