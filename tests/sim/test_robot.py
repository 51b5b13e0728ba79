"""MujocoRobot as a `Robot`: protocol, configuration errors, observations, the joint speed limit,
determinism, rendering."""

import numpy as np
import pytest

from ilsa.exceptions import ConfigError, RobotError
from ilsa.robot import Command, Robot
from ilsa.sim import GEN3_JOINT_SPEED_LIMIT, MujocoRobot, SimConfig
from ilsa.sim.gen3 import GEN3_LINKS
from ilsa.tasks import get_task

ZERO = np.zeros(3)


def test_mujoco_robot_satisfies_the_robot_protocol():
    robot = MujocoRobot(get_task("pill"))
    assert isinstance(robot, Robot)
    assert robot.control_dt == 0.05


def test_reset_puts_the_tool_at_the_layout_start_pose_and_reports_all_objects():
    for name, objs in (("cereal", {"cup", "bowl"}), ("pill", {"handle", "bottle", "drawer"})):
        task = get_task(name)
        layout = task.sample_layouts(4, 1)[0]
        obs = MujocoRobot(task).reset(layout)
        assert np.allclose(obs.ee_pos, layout.start_pos, atol=1e-3)
        assert obs.time_s == 0.0 and obs.phase == 0 and obs.gripper == 0.0 and obs.grasped is None
        assert set(obs.objects) == objs
        for k in objs & set(layout.objects):
            assert np.allclose(obs.objects[k], layout.objects[k], atol=1e-9)
        assert obs.joints.shape == (6,)


def test_time_advances_by_the_control_period():
    task = get_task("cereal")
    robot = MujocoRobot(task, SimConfig(control_dt=0.04, physics_dt=0.002, checks_per_step=4))
    robot.reset(task.sample_layouts(0, 1)[0])
    for i in range(3):
        obs, _ = robot.step(Command(ZERO, ZERO, 0.0))
    assert obs.time_s == pytest.approx(0.12)


def test_sim_config_rejects_a_control_period_that_is_not_a_multiple_of_the_physics_step():
    with pytest.raises(ConfigError, match=r"control_dt \(0.051 s\) must be a whole multiple of physics_dt \(0.002 s\)"):
        SimConfig(control_dt=0.051)
    with pytest.raises(ConfigError, match="checks_per_step must be >= 1; got 0"):
        SimConfig(checks_per_step=0)


def test_contact_chunks_divide_the_physics_steps_of_a_period():
    assert SimConfig().chunks == 5  # 25 physics steps
    assert SimConfig(checks_per_step=7).chunks == 5
    assert SimConfig(physics_dt=0.025, control_dt=0.05).chunks == 2
    assert SimConfig(checks_per_step=1).chunks == 1
    with pytest.raises(ConfigError, match="physics_dt and control_dt must be > 0"):
        SimConfig(physics_dt=0.0)


def test_a_layout_of_another_task_is_refused():
    robot = MujocoRobot(get_task("cereal"))
    with pytest.raises(ConfigError, match="layout is for task 'pill', this robot runs 'cereal'"):
        robot.reset(get_task("pill").sample_layouts(0, 1)[0])


def test_step_before_reset_and_bad_commands_raise_robot_error():
    task = get_task("cereal")
    robot = MujocoRobot(task)
    with pytest.raises(RobotError, match="call reset"):
        robot.step(Command(ZERO, ZERO, 0.0))
    robot.reset(task.sample_layouts(0, 1)[0])
    with pytest.raises(RobotError, match="Command.delta_pos must be a finite \\(3,\\) vector"):
        robot.step(Command(np.zeros(2), ZERO, 0.0))
    with pytest.raises(RobotError, match="Command.delta_rpy must be a finite"):
        robot.step(Command(ZERO, np.array([np.nan, 0, 0]), 0.0))


def test_joint_ranges_are_the_gen3_numbers():
    task = get_task("cereal")
    robot = MujocoRobot(task)
    robot.reset(task.sample_layouts(0, 1)[0])
    m = robot.model
    for i, link in enumerate(GEN3_LINKS):
        j = m.joint(f"j{i + 1}")
        if link.limit is None:
            assert not m.jnt_limited[j.id]
        else:
            assert np.allclose(m.jnt_range[j.id], [-link.limit, link.limit])


def test_a_saturating_command_moves_no_joint_faster_than_the_gen3_limit():
    task = get_task("cereal")
    robot = MujocoRobot(task)
    obs = robot.reset(task.sample_layouts(1, 1)[0])
    speeds = []
    for i in range(30):  # 10x the full-scale step, sideways and rolling
        q0 = obs.joints
        obs, ev = robot.step(Command(np.array([0.0, 0.05 * (1 if i < 15 else -1), 0.0]), np.array([0.4, 0, 0]), 0.0))
        speeds.append(np.max(np.abs(obs.joints - q0)) / robot.control_dt)
        assert ev.extras["speed_clipped"] == 1.0
    # measured joint motion per period stays within the limit (2 % allowance for servo overshoot)
    assert max(speeds) <= 1.02 * GEN3_JOINT_SPEED_LIMIT
    assert max(speeds) >= 0.9 * GEN3_JOINT_SPEED_LIMIT  # and the limit is actually used


def _trace(seed: int) -> list:
    task = get_task("pill")
    robot = MujocoRobot(task)
    layout = task.sample_layouts(seed, 1)[0]
    robot.reset(layout)
    rng = np.random.default_rng(123)
    out = []
    for i in range(60):
        cmd = Command(rng.uniform(-0.005, 0.005, 3), rng.uniform(-0.04, 0.04, 3), float(i > 30))
        obs, ev = robot.step(cmd)
        out.append((obs.time_s, obs.ee_pos.tobytes(), obs.ee_rpy.tobytes(), obs.gripper, obs.joints.tobytes(),
                    {k: v.tobytes() for k, v in obs.objects.items()}, obs.drawer_opening, ev.contacts))
    return out


def test_the_same_layout_and_commands_give_bit_identical_observations():
    a, b = _trace(9), _trace(9)
    assert a == b
    assert _trace(10) != a


def test_reset_twice_on_one_robot_replays_identically():
    task = get_task("cereal")
    robot = MujocoRobot(task)
    layout = task.sample_layouts(6, 1)[0]
    runs = []
    for _ in range(2):
        robot.reset(layout)
        obs = None
        for i in range(20):
            obs, _ = robot.step(Command(np.array([0.004, -0.002, 0.001]), np.array([0.01, 0, 0]), 0.0))
        runs.append(obs.joints.copy())
    assert np.array_equal(runs[0], runs[1])


def test_render_returns_an_rgb_image_of_the_requested_size():
    task = get_task("cereal")
    robot = MujocoRobot(task)
    robot.reset(task.sample_layouts(0, 1)[0])
    try:
        img = robot.render(64, 48, camera="side")
    except RobotError as e:  # pragma: no cover - machines without EGL/OSMesa
        pytest.skip(str(e))
    assert img.shape == (48, 64, 3) and img.dtype == np.uint8 and img.std() > 0
    with pytest.raises(ConfigError, match="unknown camera 'nope'; valid: "):
        robot.render(64, 48, camera="nope")
    robot.close()
