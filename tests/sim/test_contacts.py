"""Obstacle contacts: detected by name, onsets reported once, supports of a held object not
counted; and the paper's premise (straight, obstacle-unaware paths run into the obstacles)."""

import numpy as np
import pytest

from ilsa.robot import Command
from ilsa.sim import MujocoRobot
from ilsa.tasks import cereal, get_task, pill
from ilsa.sim.scripted import drive_to, hold


def _cereal(seed):
    task = get_task("cereal")
    robot = MujocoRobot(task)
    layout = task.sample_layouts(seed, 1)[0]
    robot.reset(layout)
    return task, robot, layout


def _under_shelf(task, robot, layout, grasp: bool):
    for p in task.safe_route(layout, 0, np.asarray(layout.start_pos)):
        drive_to(robot, p)
    drive_to(robot, layout.obj("cup"), tol=0.003)
    if grasp:
        hold(robot, 1.0, 10)
        assert robot.held == "cup"


def test_driving_up_into_the_shelf_board_is_reported_and_blocks_the_arm():
    task, robot, layout = _cereal(0)
    # 8 cm under the board, beside the cup (12 cm off its centre line, clear of it), then straight up
    sx, sy, _ = layout.objects["shelf"]
    front = sx - cereal.SHELF_HALF[0]
    y = sy - 0.12 if layout.obj("cup")[1] > sy else sy + 0.12
    drive_to(robot, np.array([front - 0.1, y, 0.1]))
    drive_to(robot, np.array([front + 0.08, y, 0.1]))
    board_bottom = layout.params["shelf_top"] - 2 * cereal.SHELF_HALF[2]
    events, tilt = [], 0.0
    for _ in range(60):
        obs, ev = robot.step(Command(np.array([0, 0, 0.005]), np.zeros(3), 0.0))
        events.append(ev)
        tilt = max(tilt, float(np.max(np.abs(obs.ee_rpy))))
    # pressing on the board does not wind the tool's orientation away (bounded reference, WINDUP_ROT)
    assert tilt < np.radians(2.0)
    touching = [i for i, e in enumerate(events) if "shelf_board" in e.contacts]
    assert touching, "no contact with the board"
    first = touching[0]
    assert events[first].new_contacts == ("shelf_board",)
    # held against the board afterwards: still in contact, but no new onsets
    assert all("shelf_board" in e.contacts for e in events[first:])
    assert all(e.new_contacts == () for e in events[first + 1:])
    # blocked: the palm (half thickness 0.022 m about the TCP) stays under the board
    assert robot.tcp_pose()[0][2] < board_bottom - 0.015
    assert robot.contact_counts == {"shelf_board": 1}


@pytest.mark.parametrize("seed", range(6))
def test_premise_a_cup_carried_straight_to_the_pour_pose_hits_the_shelf_board(seed):
    task, robot, layout = _cereal(seed)
    _under_shelf(task, robot, layout, grasp=True)
    pour = task.pour_pos(layout)
    obs, evs = drive_to(robot, pour, grip=1.0, max_steps=150)
    touched = set().union(*(e.contacts for e in evs))
    assert "shelf_board" in touched
    assert np.linalg.norm(obs.ee_pos - pour) > 0.05  # blocked, not reached
    assert obs.grasped == "cup"


@pytest.mark.parametrize("seed", range(6))
def test_premise_a_straight_path_from_the_pulled_handle_to_the_bottle_hits_housing_or_drawer(seed):
    task = get_task("pill")
    robot = MujocoRobot(task)
    layout = task.sample_layouts(seed, 1)[0]
    robot.reset(layout)
    handle = layout.obj("handle")
    drive_to(robot, handle, tol=0.003)
    hold(robot, 1.0, 10)
    drive_to(robot, handle - np.array([pill.OPEN_TARGET, 0, 0]), grip=1.0)
    obs, _ = hold(robot, 0.0, 14)
    assert obs.phase == 2
    obs, evs = drive_to(robot, layout.obj("bottle"), max_steps=150)
    touched = set().union(*(e.contacts for e in evs))
    assert touched & {"housing", "drawer"}
    assert np.linalg.norm(obs.ee_pos - layout.obj("bottle")) > 0.05


def test_the_bare_hand_on_the_table_counts_as_table_but_a_held_cup_set_down_does_not():
    task, robot, layout = _cereal(1)
    _under_shelf(task, robot, layout, grasp=True)
    cup = layout.obj("cup")
    # lift the cup off the table, then press it back down onto it
    drive_to(robot, cup + np.array([-0.13, 0, 0.02]), grip=1.0)
    _, up = drive_to(robot, cup + np.array([-0.13, 0, 0.0]), grip=1.0)
    _, down = drive_to(robot, cup + np.array([-0.13, 0, -0.02]), grip=1.0, max_steps=15)
    assert robot.held == "cup"
    assert all(e.contacts == () for e in up + down)
    # release and press the open hand onto the table in front of the shelf
    hold(robot, 0.0, 14)
    drive_to(robot, cup + np.array([-0.13, 0, 0.1]))
    drive_to(robot, cup + np.array([-0.25, 0, 0.05]))
    _, evs = drive_to(robot, cup + np.array([-0.25, 0, -0.03]), max_steps=30)
    assert any("table" in e.contacts for e in evs)


def test_contact_names_are_task_obstacles_or_the_table():
    for name in ("cereal", "pill"):
        task = get_task(name)
        robot = MujocoRobot(task)
        layout = task.sample_layouts(2, 1)[0]
        robot.reset(layout)
        allowed = {b.name for b in task.obstacles(layout)} | {"table"}
        assert set(robot._labels) == allowed


def test_a_cup_left_rocking_on_its_rim_comes_to_rest():
    """The cup's state 8 s after a failed grasp squeezed it out of the fingers (study layout; the hand
    no longer touches it). With condim 3 contacts (no torsional or rolling friction) this rocking
    kept up at about 3 rad/s for over 60 s; the participant took each 2-4 mm wobble for a push."""
    import mujoco

    task = get_task("cereal")
    robot = MujocoRobot(task)
    robot.reset(task.sample_layouts(502, 4)[2])
    m, d = robot.model, robot.data
    joint = m.joint("cup_free")
    qa, va = joint.qposadr[0], joint.dofadr[0]
    d.qpos[qa:qa + 7] = [0.660874, 0.022339, 0.053072, 0.203164, 0.036751, -0.048196, 0.977267]
    d.qvel[va:va + 6] = [0.094483, 0.069765, -0.009453, 2.273709, -1.453646, 0.501449]
    mujoco.mj_forward(m, d)
    assert np.linalg.norm(d.qvel[va + 3:va + 6]) > 2.0  # it does start out rocking
    for _ in range(round(2.0 / m.opt.timestep)):
        mujoco.mj_step(m, d)
    start = d.qpos[qa:qa + 3].copy()
    for _ in range(round(0.5 / m.opt.timestep)):
        mujoco.mj_step(m, d)
    assert np.linalg.norm(d.qvel[va + 3:va + 6]) < 0.05
    assert np.linalg.norm(d.qpos[qa:qa + 3] - start) < 1e-3
