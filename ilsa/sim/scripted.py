"""A scripted route-following controller (for the simulator's tests and benchmark; it is not the
simulated participant): it drives the TCP at full speed through `task.safe_route` via points and
each phase target, sets the gripper as the phase says, and waits for the task's progress rule to
move on. It proves the scenes feasible and gives a repeatable command stream."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ilsa.geometry import wrap_angle
from ilsa.robot import Command, Observation, StepEvents
from ilsa.sim.env import MujocoRobot
from ilsa.state import POS_STEP, ROT_STEP
from ilsa.tasks.base import Layout

PLACE_RELEASE_Z = 0.14
"""[m] TCP height at which the controller releases the pill bottle. The task's place target
(z 0.075) puts the hand through the drawer's front panel (the hand reaches 0.13 m behind the TCP,
the panel stands 0.07 m behind the target); the bottle is released above the rim instead and
drops in (success only needs its release inside the drawer's open part)."""


@dataclass
class RouteLog:
    """What happened in one scripted run."""

    steps: int = 0
    success: bool = False
    contacts: set[str] = field(default_factory=set)
    grasped: list[str] = field(default_factory=list)
    released: list[str] = field(default_factory=list)
    phases_done: list[str] = field(default_factory=list)
    max_phase: int = 0
    observations: list[Observation] = field(default_factory=list)
    held_offsets: list[float] = field(default_factory=list)


def _cmd_toward(obs: Observation, pos: np.ndarray, rpy: np.ndarray, grip: float) -> Command:
    dp = np.asarray(pos) - obs.ee_pos
    n = np.linalg.norm(dp)
    if n > POS_STEP:
        dp *= POS_STEP / n
    dr = np.clip(wrap_angle(np.asarray(rpy) - obs.ee_rpy), -ROT_STEP, ROT_STEP)
    return Command(dp, dr, grip)


def run_route(robot: MujocoRobot, layout: Layout, max_steps: int = 3000, tol: float = 0.006,
              keep_obs: bool = False, reset: bool = True) -> RouteLog:
    """Run the scripted controller (after `robot.reset(layout)`, unless `reset` is False and the
    robot was just reset to `layout`); stops at success or after `max_steps` control steps."""
    task = robot.task
    phases = task.phases(layout)
    obs = robot.reset(layout) if reset else robot._observation()
    log = RouteLog()
    grip = 0.0

    def do(cmd: Command) -> None:
        nonlocal obs
        obs, ev = robot.step(cmd)
        log.steps += 1
        log.contacts.update(ev.contacts)
        if ev.grasped:
            log.grasped.append(ev.grasped)
        if ev.released:
            log.released.append(ev.released)
        if ev.phase_done:
            log.phases_done.append(ev.phase_done)
        log.success |= ev.success
        log.max_phase = max(log.max_phase, obs.phase)
        if keep_obs:
            log.observations.append(obs)
        if obs.grasped in ("cup", "bottle"):
            log.held_offsets.append(float(np.linalg.norm(obs.objects[obs.grasped] - obs.ee_pos)))

    while not log.success and log.steps < max_steps:
        k = obs.phase
        ph = phases[k]
        target = np.array(ph.target_pos, dtype=float)
        if task.name == "pill" and ph.name == "place_bottle":
            target[2] = max(target[2], PLACE_RELEASE_Z)
        points = [np.asarray(v, float) for v in task.safe_route(layout, k, obs.ee_pos)] + [target]
        # via points with the current orientation kept, the target with the phase's orientation
        for j, p in enumerate(points):
            rpy = ph.target_rpy if j == len(points) - 1 else np.zeros(3)
            while log.steps < max_steps and obs.phase == k and not log.success:
                close = np.linalg.norm(obs.ee_pos - p) <= tol
                ang = np.max(np.abs(wrap_angle(np.asarray(rpy) - obs.ee_rpy))) <= 0.02
                if close and ang:
                    break
                do(_cmd_toward(obs, p, rpy, grip))
        # at the target: set the gripper, hold until the phase moves on (or the gripper settles)
        grip = ph.gripper_after
        wait = 0
        while log.steps < max_steps and obs.phase == k and not log.success and wait < 60:
            do(_cmd_toward(obs, target, ph.target_rpy, grip))
            wait += 1
        if obs.phase == k and not log.success:
            break  # stuck: the test will report it
        # let the fingers finish moving before leaving (e.g. opening around the handle)
        while log.steps < max_steps and abs(robot.gripper - grip) > 1e-6 and not log.success:
            do(Command(np.zeros(3), np.zeros(3), grip))
    return log


def drive_to(robot: MujocoRobot, pos, rpy=(0.0, 0.0, 0.0), grip: float = 0.0, tol: float = 0.004,
             max_steps: int = 400) -> tuple[Observation, list[StepEvents]]:
    """Step toward (pos, rpy) at full speed until within `tol` [m] / 0.02 rad (or `max_steps`)."""
    obs = robot._observation()
    events: list[StepEvents] = []
    for _ in range(max_steps):
        if (np.linalg.norm(obs.ee_pos - np.asarray(pos)) <= tol
                and np.max(np.abs(wrap_angle(np.asarray(rpy) - obs.ee_rpy))) <= 0.02):
            break
        obs, ev = robot.step(_cmd_toward(obs, np.asarray(pos, float), np.asarray(rpy, float), grip))
        events.append(ev)
    return obs, events


def hold(robot: MujocoRobot, grip: float, steps: int) -> tuple[Observation, list[StepEvents]]:
    """Zero motion with gripper command `grip` for `steps` periods."""
    obs, events = robot._observation(), []
    for _ in range(steps):
        obs, ev = robot.step(Command(np.zeros(3), np.zeros(3), grip))
        events.append(ev)
    return obs, events
