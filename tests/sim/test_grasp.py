"""Grasping by weld: the criterion, holding through transport, release, and the drawer."""

import numpy as np

from ilsa.sim import MujocoRobot
from ilsa.sim.env import GRASP_X_RANGE
from ilsa.tasks import get_task, pill
from ilsa.sim.scripted import drive_to, hold


def _at_cup(seed=0):
    task = get_task("cereal")
    robot = MujocoRobot(task)
    layout = task.sample_layouts(seed, 1)[0]
    robot.reset(layout)
    route = task.safe_route(layout, 0, np.asarray(layout.start_pos))
    for p in route:
        drive_to(robot, p)
    return robot, layout


def test_closing_on_the_cup_grasps_it_and_it_stays_in_hand_through_transport():
    robot, layout = _at_cup(1)
    cup0 = layout.obj("cup")
    obs, _ = drive_to(robot, cup0, tol=0.003)
    obs, evs = hold(robot, 1.0, 12)
    assert [e.grasped for e in evs if e.grasped] == ["cup"]
    assert obs.grasped == "cup" and obs.phase == 1
    # the cup's pose in the hand frame at grasp time is the oracle it must keep
    p, rot = robot.tcp_pose()
    rel0 = rot.T @ (obs.objects["cup"] - p)
    task = robot.task
    worst = 0.0
    for v in task.safe_route(layout, 1, obs.ee_pos) + [task.pour_pos(layout)]:
        obs, evs = drive_to(robot, v, grip=1.0)
        p, rot = robot.tcp_pose()
        worst = max(worst, np.linalg.norm(rot.T @ (obs.objects["cup"] - p) - rel0))
        assert all(e.released is None for e in evs)
    assert obs.grasped == "cup"
    assert obs.objects["cup"][2] > cup0[2] + 0.25  # carried up onto the shelf level
    assert worst < 0.003  # [m] the cup did not slip in the hand


def test_the_cup_is_released_on_open_and_falls():
    robot, layout = _at_cup(2)
    drive_to(robot, layout.obj("cup"), tol=0.003)
    hold(robot, 1.0, 10)
    drive_to(robot, layout.obj("cup") + np.array([-0.12, 0, 0.0]), grip=1.0)
    obs, _ = drive_to(robot, robot._observation().ee_pos + np.array([0, 0, 0.05]), grip=1.0)
    z_held = obs.objects["cup"][2]
    obs, evs = hold(robot, 0.0, 15)
    assert evs[0].released == "cup" and obs.grasped is None
    assert obs.objects["cup"][2] < z_held - 0.03  # dropped back to the table
    assert abs(obs.objects["cup"][2] - 0.05) < 0.01


def test_closing_in_free_space_grasps_nothing_and_closes_fully():
    task = get_task("cereal")
    robot = MujocoRobot(task)
    robot.reset(task.sample_layouts(0, 1)[0])
    obs, evs = hold(robot, 1.0, 20)
    assert all(e.grasped is None for e in evs) and obs.grasped is None
    assert obs.gripper == 1.0 and robot.finger_gap() < 0.003


def test_gripper_takes_the_stroke_time_to_close():
    task = get_task("cereal")
    robot = MujocoRobot(task)
    robot.reset(task.sample_layouts(0, 1)[0])
    obs, _ = hold(robot, 1.0, 6)  # 0.3 s: half way (stroke 0.6 s)
    assert 0.45 < obs.gripper < 0.55
    assert 0.03 < robot.finger_gap() < 0.055


def test_cup_ahead_of_the_fingertips_is_not_grasped():
    robot, layout = _at_cup(3)
    # stop with the cup centre 4.5 cm ahead of the TCP (beyond the pads' reach, GRASP_X_RANGE)
    stand_off = 0.045
    assert stand_off > GRASP_X_RANGE[1]
    drive_to(robot, layout.obj("cup") - np.array([stand_off, 0, 0]), tol=0.003)
    obs, evs = hold(robot, 1.0, 15)
    assert obs.grasped is None and all(e.grasped is None for e in evs)
    assert not robot.grasp_ok("cup")


def _place_cup_in_tool_frame(robot, offset, gap):
    """Teleport the cup to `offset` (3,) [m] in the TCP frame and set the finger gap [m]."""
    import mujoco

    m, d = robot.model, robot.data
    p, rot = robot.tcp_pose()
    qadr = m.jnt_qposadr[m.joint("cup_free").id]
    d.qpos[qadr:qadr + 3] = p + rot @ np.asarray(offset)
    d.qpos[robot._finger_q] = (0.085 - gap) / 2
    mujoco.mj_kinematics(m, d)


def test_grasp_criterion_accepts_only_a_cup_between_the_closed_pads():
    task = get_task("cereal")
    robot = MujocoRobot(task)
    robot.reset(task.sample_layouts(0, 1)[0])
    width = 0.07
    cases = [  # (offset in the TCP frame [m], finger gap [m], expected)
        ((0.0, 0.0, 0.0), width, True),
        ((-0.025, 0.01, -0.03), width - 0.004, True),
        ((0.02, 0.0, 0.0), width, False),  # centre beyond the fingertips
        ((-0.04, 0.0, 0.0), width, False),  # too deep toward the palm
        ((0.0, 0.02, 0.0), width, False),  # off to the side
        ((0.0, 0.0, 0.045), width, False),  # pads near the cup's rim
        ((0.0, 0.0, 0.0), 0.0, False),  # fingers shut: not around the cup
        ((0.0, 0.0, 0.0), 0.085, False),  # fingers open
    ]
    for offset, gap, want in cases:
        _place_cup_in_tool_frame(robot, offset, gap)
        assert robot.grasp_ok("cup") is want, (offset, gap)


def _pull_drawer(seed: int, grip_on_handle: float):
    task = get_task("pill")
    robot = MujocoRobot(task)
    layout = task.sample_layouts(seed, 1)[0]
    robot.reset(layout)
    handle = layout.obj("handle")
    drive_to(robot, handle, tol=0.003)
    _, close_evs = hold(robot, grip_on_handle, 10)
    obs, pull_evs = drive_to(robot, handle - np.array([pill.OPEN_TARGET, 0, 0]), grip=grip_on_handle, max_steps=80)
    return robot, layout, obs, close_evs, pull_evs


def test_drawer_opens_when_the_handle_is_grasped_and_pulled():
    robot, layout, obs, close_evs, pull_evs = _pull_drawer(5, 1.0)
    assert [e.grasped for e in close_evs if e.grasped] == ["handle"]
    assert obs.grasped == "handle"
    assert abs(obs.drawer_opening - pill.OPEN_TARGET) < 0.006
    # the handle moved with the drawer
    assert np.allclose(obs.objects["handle"], layout.obj("handle") - [obs.drawer_opening, 0, 0], atol=1e-6)
    # release: the progress rule moves on to reach_bottle
    obs, evs = hold(robot, 0.0, 3)
    assert evs[0].released == "handle" and obs.phase == 2
    assert [e.phase_done for e in close_evs + pull_evs + evs if e.phase_done] == ["reach_handle", "pull_drawer"]


def test_drawer_stays_shut_when_the_hand_moves_back_open():
    robot, _, obs, close_evs, _ = _pull_drawer(5, 0.0)
    assert all(e.grasped is None for e in close_evs)
    assert obs.drawer_opening < 0.002 and obs.phase == 0


def test_bottle_grasped_on_the_housing_lifts_off_with_the_hand():
    task = get_task("pill")
    robot = MujocoRobot(task)
    layout = task.sample_layouts(7, 1)[0]
    robot.reset(layout)
    b = layout.obj("bottle")
    for v in task.safe_route(layout, 2, robot._observation().ee_pos):
        drive_to(robot, v)
    drive_to(robot, b, tol=0.003)
    obs, evs = hold(robot, 1.0, 10)
    assert obs.grasped == "bottle"
    obs, evs = drive_to(robot, b + np.array([0, 0, 0.1]), grip=1.0)
    assert abs(obs.objects["bottle"][2] - (b[2] + 0.1)) < 0.006
    assert all("housing" not in e.contacts for e in evs)  # leaving its support is not a contact


def test_a_held_cup_neither_sags_at_rest_nor_slows_small_commands():
    task = get_task("cereal")
    robot = MujocoRobot(task)
    layout = task.sample_layouts(5, 4)[1]
    robot.reset(layout)
    for p in task.safe_route(layout, 0, np.asarray(layout.start_pos)):
        drive_to(robot, p)
    drive_to(robot, layout.obj("cup"), tol=0.003)
    hold(robot, 1.0, 10)
    for v in task.safe_route(layout, 1, robot._observation().ee_pos) + [task.pour_pos(layout)]:
        drive_to(robot, v, grip=1.0)
    assert robot.held == "cup"
    hold(robot, 1.0, 5)
    z0 = robot._observation().ee_pos[2]
    obs, _ = hold(robot, 1.0, 40)  # 2 s of zero commands with the cup's weight on the arm
    assert abs(obs.ee_pos[2] - z0) < 0.001
    # a slow upward command (1.5 mm per step, 0.3 of full scale) is followed, not eaten by the load
    from ilsa.robot import Command

    z1 = obs.ee_pos[2]
    for _ in range(20):
        obs, _ = robot.step(Command(np.array([0.0, 0.0, 0.0015]), np.zeros(3), 1.0))
    assert abs((obs.ee_pos[2] - z1) - 20 * 0.0015) < 0.003
