"""MuJoCo simulation of both tasks on a 6-DOF Kinova Gen3: the robot of every simulated study.

    from ilsa.sim import MujocoRobot, SimConfig
    robot = MujocoRobot(get_task("cereal"))
    obs = robot.reset(layout)
    obs, events = robot.step(Command(delta_pos, delta_rpy, gripper))

Modules: `gen3` (the arm + gripper MJCF from the public kinematic numbers), `scene` (each task's
objects and obstacles from a `Layout`), `ik` (damped least squares on `mj_jacSite`), `env`
(`MujocoRobot`, implementing `ilsa.robot.Robot`, and `SimConfig`).

What a real-arm backend must provide to stand in for `MujocoRobot` (the same list as in
`ilsa.robot`; the simulator's way of doing each is in brackets):
- `reset(layout)`: move the arm to the layout's start pose, tool level and pointing forward (the
  coordinator arranges the objects as the layout says and confirms) and return the first
  observation [IK from a seed posture; the scene is built from the layout].
- `step(command)`: one control period, blocking until it has elapsed: the Cartesian TCP delta
  (translation [m], X-Y-Z angle deltas [rad]) applied to the *measured* pose, within joint limits
  and the 0.8727 rad/s joint speed limit, plus the absolute gripper command [DLS IK to joint
  position servos, physics at 2 ms].
- Observation: time since reset, TCP pose from forward kinematics, gripper state 0..1, object
  positions (motion capture or fiducials; for objects in hand, the hand pose), phase index, what is
  held, the drawer opening (encoder or marker), the joints [read from the simulation].
- Events: contacts with named obstacles (force/torque threshold or tactile skin) [contact pairs],
  grasp/release (gripper closed on an object / opened) [the criterion in `ilsa.sim.env`], and the
  task progress rule `TaskSpec.update_progress` applied to each observation [the same call].
- `close()`; `control_dt` and `task` attributes. `render()` is a simulator extra.

Headless rendering: `MUJOCO_GL` is set to `egl` here (unless already set) before MuJoCo is
imported; it only takes effect if nothing imported `mujoco` earlier in the process.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from ilsa.sim.env import MujocoRobot, SimConfig  # noqa: E402
from ilsa.sim.gen3 import GEN3_JOINT_SPEED_LIMIT, GRIPPER  # noqa: E402
from ilsa.sim.ik import DampedLeastSquaresIK, IKConfig  # noqa: E402

__all__ = ["GEN3_JOINT_SPEED_LIMIT", "GRIPPER", "DampedLeastSquaresIK", "IKConfig", "MujocoRobot", "SimConfig"]
