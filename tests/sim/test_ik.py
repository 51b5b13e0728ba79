"""Inverse kinematics: rotation error and Jacobian against independent oracles, reachability of
every phase target and via point over seeded layouts, and closed-loop tracking in free space."""

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ilsa.exceptions import ConfigError
from ilsa.geometry import matrix_to_rpy, rpy_to_matrix, wrap_angle
from ilsa.robot import Command
from ilsa.sim import MujocoRobot, SimConfig
from ilsa.sim.env import SEED_POSTURE
from ilsa.sim.gen3 import ARM_JOINTS, rpy_quat
from ilsa.sim.ik import DampedLeastSquaresIK, IKConfig, rotation_error
from ilsa.sim.scene import SceneOptions, build_scene
from ilsa.state import POS_STEP, ROT_STEP
from ilsa.tasks import cereal, get_task


def _model(task_name: str = "cereal", seed: int = 0):
    task = get_task(task_name)
    layout = task.sample_layouts(seed, 1)[0]
    return task, layout, mujoco.MjModel.from_xml_string(
        build_scene(task, layout, SceneOptions(base_pos=SimConfig().base_pos)).xml)


def test_rotation_error_equals_scipy_rotation_vector_of_relative_rotation():
    rng = np.random.default_rng(0)
    for _ in range(50):
        a, b = Rotation.random(random_state=rng), Rotation.random(random_state=rng)
        want = (b * a.inv()).as_rotvec()
        got = rotation_error(b.as_matrix(), a.as_matrix())
        assert np.allclose(got, want, atol=1e-7)


def test_rotation_error_handles_half_turns():
    r = Rotation.from_rotvec([0.0, np.pi, 0.0]).as_matrix()
    w = rotation_error(r, np.eye(3))
    assert np.isclose(np.linalg.norm(w), np.pi) and np.allclose(np.abs(w), [0, np.pi, 0], atol=1e-6)


def test_urdf_rpy_quaternion_matches_scipy_extrinsic_xyz():
    for rpy in [(np.pi, 0, 0), (np.pi / 2, 0, 0), (0.3, -0.7, 1.1)]:
        w, x, y, z = rpy_quat(rpy)
        assert np.allclose(Rotation.from_quat([x, y, z, w]).as_matrix(), rpy_to_matrix(np.array(rpy)), atol=1e-12)


def test_site_jacobian_matches_finite_differences_of_forward_kinematics():
    _, _, m = _model()
    ik = DampedLeastSquaresIK(m, "tcp", ARM_JOINTS)
    q = np.array(SEED_POSTURE) + 0.1
    ik.fk(q)
    mujoco.mj_comPos(m, ik.data)
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, ik.data, jacp, jacr, ik.site_id)
    h = 1e-6
    p0, r0 = ik.fk(q)
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = h
        p1, r1 = ik.fk(q + dq)
        assert np.allclose((p1 - p0) / h, jacp[:, ik.dadr[i]], atol=1e-5)
        assert np.allclose(rotation_error(r1, r0) / h, jacr[:, ik.dadr[i]], atol=1e-5)


def test_tool_frame_at_the_start_pose_points_forward_with_z_up():
    task = get_task("cereal")
    robot = MujocoRobot(task)
    obs = robot.reset(task.sample_layouts(0, 1)[0])
    _, rot = robot.tcp_pose()
    assert np.allclose(rot[:, 0], [1, 0, 0], atol=1e-3)  # x along the fingers: forward
    assert np.allclose(rot[:, 2], [0, 0, 1], atol=1e-3)  # z up
    assert np.allclose(obs.ee_rpy, 0, atol=1e-3)
    # the fingers close along the tool y axis
    left = robot.data.xpos[robot.model.body("finger_left").id]
    right = robot.data.xpos[robot.model.body("finger_right").id]
    assert np.allclose((left - right) / np.linalg.norm(left - right), rot[:, 1], atol=1e-6)


def _route_poses(task, layout):
    """Start pose, every via point of `safe_route` and every phase target, as one path."""
    phases = task.phases(layout)
    cur = np.asarray(layout.start_pos, float)
    out = []
    for k, ph in enumerate(phases):
        for v in task.safe_route(layout, k, cur):
            out.append((np.asarray(v, float), np.zeros(3)))
        out.append((np.asarray(ph.target_pos, float), np.asarray(ph.target_rpy, float)))
        cur = np.asarray(ph.target_pos, float)
    return out


@pytest.mark.parametrize("task_name", ["cereal", "pill"])
def test_ik_reaches_every_phase_target_and_via_point_over_40_seeded_layouts(task_name):
    task = get_task(task_name)
    _, _, m = _model(task_name)
    ik = DampedLeastSquaresIK(m, "tcp", ARM_JOINTS)
    for layout in task.sample_layouts(11, 40):
        q, ep, er = ik.solve(np.array(SEED_POSTURE), np.asarray(layout.start_pos), np.eye(3), 400)
        assert ep < 1e-3 and er < 1e-2
        pos, rpy = np.asarray(layout.start_pos, float), np.zeros(3)
        for tgt, trpy in _route_poses(task, layout):
            # continue along the straight path in steps of at most POS_STEP / ROT_STEP, as the arm moves
            n = int(max(np.linalg.norm(tgt - pos) / POS_STEP, np.max(np.abs(trpy - rpy)) / ROT_STEP)) + 1
            for s in range(1, n + 1):
                q, ep, er = ik.solve(q, pos + (tgt - pos) * s / n, rpy_to_matrix(rpy + (trpy - rpy) * s / n), 5)
            assert ep < 1e-3, (layout.seed, tgt, ep)
            assert er < np.radians(0.5), (layout.seed, trpy, er)
            assert np.all(q >= ik.lo - 1e-9) and np.all(q <= ik.hi + 1e-9)
            pos, rpy = tgt, trpy


def test_ik_clips_iterates_into_the_joint_ranges():
    _, _, m = _model()
    ik = DampedLeastSquaresIK(m, "tcp", ARM_JOINTS)
    # a target far out of reach: the solver stretches the arm but never leaves the ranges
    q, ep, _ = ik.solve(np.array(SEED_POSTURE), np.array([1.5, 0.0, 0.3]), np.eye(3), 200)
    assert ep > 0.3
    assert np.all(q >= ik.lo - 1e-12) and np.all(q <= ik.hi + 1e-12)


def test_ik_config_rejects_bad_values_with_a_message():
    with pytest.raises(ConfigError, match="damping=-1"):
        IKConfig(damping=-1)
    with pytest.raises(ConfigError, match="iterations=0"):
        IKConfig(iterations=0)


def _drive_to(robot, pos, rpy, steps=200):
    obs = robot._observation()
    for _ in range(steps):
        dp = pos - obs.ee_pos
        n = np.linalg.norm(dp)
        if n > POS_STEP:
            dp *= POS_STEP / n
        dr = np.clip(wrap_angle(rpy - obs.ee_rpy), -ROT_STEP, ROT_STEP)
        obs, _ = robot.step(Command(dp, dr, 0.0))
    return obs


def test_arm_tracks_free_space_targets_to_5mm_and_2deg():
    task = get_task("cereal")
    robot = MujocoRobot(task)
    layout = task.sample_layouts(2, 1)[0]
    robot.reset(layout)
    rng = np.random.default_rng(5)
    for _ in range(6):
        # free space in front of the shelf and above it
        pos = np.array([rng.uniform(0.2, 0.38), rng.uniform(-0.2, 0.2), rng.uniform(0.3, 0.5)])
        rpy = np.array([rng.uniform(-0.6, 0.6), rng.uniform(-0.4, 0.4), rng.uniform(-0.6, 0.6)])
        obs = _drive_to(robot, pos, rpy, steps=120)
        p, rot = robot.tcp_pose()
        assert np.linalg.norm(p - pos) < 0.005
        assert np.degrees(np.linalg.norm(rotation_error(rpy_to_matrix(rpy), rot))) < 2.0
        assert np.allclose(matrix_to_rpy(rot), obs.ee_rpy)


def test_each_step_lands_within_5mm_and_2deg_of_a_smooth_command():
    task = get_task("pill")
    robot = MujocoRobot(task)
    obs = robot.reset(task.sample_layouts(3, 1)[0])
    worst_p = worst_r = 0.0
    for i in range(120):  # a circle in y-z with a slow roll oscillation
        dp = POS_STEP * np.array([0.0, np.cos(i / 15), np.sin(i / 15)])
        dr = np.array([0.5 * ROT_STEP * np.cos(i / 10), 0.0, 0.0])
        target_p, target_r = obs.ee_pos + dp, rpy_to_matrix(obs.ee_rpy + dr)
        obs, _ = robot.step(Command(dp, dr, 0.0))
        p, rot = robot.tcp_pose()
        worst_p = max(worst_p, np.linalg.norm(p - target_p))
        worst_r = max(worst_r, np.linalg.norm(rotation_error(target_r, rot)))
    assert worst_p < 0.005 and np.degrees(worst_r) < 2.0


def _corner_layouts(task_name: str, n: int, seed: int):
    """Layouts at the corners of the sampler's ranges (each range at one of its two ends)."""
    from ilsa.tasks import pill
    from ilsa.tasks.base import HOME_JITTER, HOME_POS, Layout

    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        end = lambda lo_hi: lo_hi[int(rng.integers(2))]  # noqa: E731
        start = tuple(float(v) for v in HOME_POS + rng.choice([-HOME_JITTER, HOME_JITTER], 3))
        if task_name == "cereal":
            sx, sy, top = end(cereal.SHELF_X_RANGE), end(cereal.SHELF_Y_RANGE), end(cereal.SHELF_TOP_RANGE)
            front = sx - cereal.SHELF_HALF[0]
            cup = (front + end(cereal.CUP_DEPTH_RANGE), sy + end((-cereal.CUP_Y_JITTER, cereal.CUP_Y_JITTER)),
                   cereal.CUP_HALF_HEIGHT)
            bowl = (sx + end((-0.04, 0.06)), sy + end((0.0, 0.10)), top + cereal.BOWL_HALF_HEIGHT)
            out.append(Layout("cereal", 0, start, {"cup": cup, "bowl": bowl, "shelf": (sx, sy, top - cereal.SHELF_HALF[2])},
                              {"shelf_top": top}))
        else:
            hx, hy = end(pill.HOUSING_X_RANGE), end(pill.HOUSING_Y_RANGE)
            front = hx - pill.HOUSING_HALF[0]
            bottle = (hx + end((-0.02, 0.05)), hy + end((-0.07, 0.07)),
                      2 * pill.HOUSING_HALF[2] + pill.BOTTLE_HALF_HEIGHT)
            out.append(Layout("pill", 0, start, {"handle": (front - pill.HANDLE_OFFSET, hy, pill.HANDLE_Z),
                                                 "bottle": bottle, "housing": (hx, hy, pill.HOUSING_HALF[2])}))
    return out


@pytest.mark.parametrize("task_name", ["cereal", "pill"])
def test_ik_reaches_the_targets_of_layouts_at_the_corners_of_the_sampling_ranges(task_name):
    task = get_task(task_name)
    _, _, m = _model(task_name)
    ik = DampedLeastSquaresIK(m, "tcp", ARM_JOINTS)
    for layout in _corner_layouts(task_name, 24, seed=3):
        q, ep, _ = ik.solve(np.array(SEED_POSTURE), np.asarray(layout.start_pos), np.eye(3), 400)
        assert ep < 1e-3
        pos, rpy = np.asarray(layout.start_pos, float), np.zeros(3)
        for tgt, trpy in _route_poses(task, layout):
            n = int(max(np.linalg.norm(tgt - pos) / 0.01, np.max(np.abs(trpy - rpy)) / 0.08)) + 1
            for s in range(1, n + 1):
                q, ep, er = ik.solve(q, pos + (tgt - pos) * s / n, rpy_to_matrix(rpy + (trpy - rpy) * s / n), 6)
            assert ep < 1e-3 and er < np.radians(0.5), (layout.objects, tgt, ep, er)
            pos, rpy = tgt, trpy
