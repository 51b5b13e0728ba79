"""The scenes are feasible: a scripted controller that follows `task.safe_route` and the phase
targets completes each task from several seeded layouts, without touching an obstacle, within
the released 300 s limit; and pouring away from the bowl does not count."""

import numpy as np
import pytest

from ilsa.sim import MujocoRobot
from ilsa.tasks import cereal, get_task
from ilsa.sim.scripted import drive_to, hold, run_route

TRIAL_LIMIT_S = 300.0
"""The released code abandons a trial after 300 s (reference-facts §1)."""


@pytest.mark.parametrize("task_name", ["cereal", "pill"])
def test_route_following_completes_the_task_from_six_seeded_layouts_without_contacts(task_name):
    task = get_task(task_name)
    robot = MujocoRobot(task)
    for layout in task.sample_layouts(2026, 6):
        log = run_route(robot, layout)
        assert log.success, (layout.seed, log.max_phase, log.phases_done)
        assert log.phases_done == list(task.phase_names), layout.seed
        assert log.contacts == set(), (layout.seed, log.contacts)
        assert log.steps * robot.control_dt < TRIAL_LIMIT_S
        # objects carried stayed in the hand: grasp point within 3 mm of the TCP all along
        assert log.held_offsets and max(log.held_offsets) < 0.003


def test_the_pill_bottle_ends_inside_the_drawer():
    task = get_task("pill")
    robot = MujocoRobot(task)
    layout = task.sample_layouts(5, 1)[0]
    log = run_route(robot, layout)
    assert log.success
    obs, _ = hold(robot, 0.0, 20)  # let it settle
    assert task.bottle_in_drawer(layout, obs.objects["bottle"], obs.drawer_opening)
    assert obs.objects["bottle"][2] < 0.06  # resting on the drawer floor (0.01 + half height 0.045)


def test_pouring_counts_only_over_the_bowl():
    task = get_task("cereal")
    robot = MujocoRobot(task)
    layout = task.sample_layouts(8, 1)[0]
    robot.reset(layout)
    for v in task.safe_route(layout, 0, np.asarray(layout.start_pos)):
        drive_to(robot, v)
    drive_to(robot, layout.obj("cup"), tol=0.003)
    hold(robot, 1.0, 10)
    pour = task.pour_pos(layout)
    for v in task.safe_route(layout, 1, robot._observation().ee_pos) + [pour]:
        drive_to(robot, v, grip=1.0)
    assert robot.progress.phase == 2
    # 20 cm toward the robot: the cup is 0.23 m from the bowl (> POUR_XY_TOL); tilt and hold 2 s
    away = pour - np.array([0.2, 0.0, 0.0])
    drive_to(robot, away, grip=1.0)
    _, evs = drive_to(robot, away, rpy=(cereal.POUR_ROLL, 0, 0), grip=1.0)
    _, evs2 = hold(robot, 1.0, int(2 * cereal.POUR_HOLD_S / robot.control_dt))
    assert not any(e.success for e in evs + evs2)
    # back over the bowl (level), tilt: success once the roll is held POUR_HOLD_S past the threshold
    drive_to(robot, away, grip=1.0)
    drive_to(robot, pour, grip=1.0)
    _, evs = drive_to(robot, pour, rpy=(cereal.POUR_ROLL, 0, 0), grip=1.0)
    _, evs2 = hold(robot, 1.0, int(2 * cereal.POUR_HOLD_S / robot.control_dt))
    done = [i for i, e in enumerate(evs + evs2) if e.success]
    assert len(done) == 1
    assert robot.held == "cup"


def test_cereal_runs_on_an_open_table_without_a_shelf(monkeypatch):
    # the pretraining scene (bench/ablation_transfer.py's `open` layouts): no obstacle but the bowl,
    # which the straight reach and carry clear; the simulated participant completes it by hand
    from pathlib import Path

    from ilsa.geometry import Box
    from ilsa.trial import run_trial
    from study.session import make_operator

    monkeypatch.syspath_prepend(str(Path(__file__).parents[2] / "bench"))
    from ablation_transfer import HAND, held_out_layouts

    task = get_task("cereal")
    layouts = held_out_layouts("cereal", "open", 31, 3)
    assert layouts == held_out_layouts("cereal", "open", 31, 3)  # the seed decides
    robot, operator = MujocoRobot(task), make_operator("sim", 4)
    for k, layout in enumerate(layouts):
        assert "shelf" not in layout.objects and task.obstacles(layout) == []
        assert all(task.safe_route(layout, p, np.asarray(layout.start_pos)) == [] for p in range(3))
        cup, bowl = layout.obj("cup"), layout.obj("bowl")
        assert bowl[2] == cereal.BOWL_HALF_HEIGHT  # stands on the table
        keep_out = Box("bowl", tuple(bowl), (cereal.BOWL_RADIUS, cereal.BOWL_RADIUS, cereal.BOWL_HALF_HEIGHT)).inflated(HAND)
        assert not keep_out.segment_hits(np.asarray(layout.start_pos), cup)
        assert not keep_out.segment_hits(cup, task.pour_pos(layout))
        res = run_trial(robot, task, layout, "teleop", operator, seed=k, max_time_s=120.0)
        assert res.summary.success, (layout.seed, res.summary.completion_time_s)
