"""`MujocoRobot`: the MuJoCo backend of the `ilsa.robot.Robot` Protocol.

One control step (`SimConfig.control_dt`, 50 ms by default):
1. Release: if something is held and the gripper command is open (< 0.5), the grasp weld goes off.
2. Target: the Cartesian delta of the command is applied to the *measured* TCP pose (position plus
   delta_pos; rotation from the X-Y-Z angles plus delta_rpy), so an arm that is blocked by an
   obstacle does not wind up. (Precisely: from the measured pose moved toward the previous step's
   commanded pose by at most WINDUP_POS = 1 mm / WINDUP_ROT = 0.04 rad, so that loads and servo
   lag do not accumulate into creep or drift; see `MujocoRobot._reference`.)
3. IK: damped least squares (`ilsa.sim.ik`) from the measured joints to that pose; the joint change
   is scaled down uniformly (keeping the Cartesian direction) so no joint exceeds the Gen3 speed
   limit (0.8727 rad/s) over the period; joint limits are respected by the solver.
4. Physics: the joint position servos' targets ramp linearly from the measured joints to the new
   targets over the period (the velocity servos get the ramp's speed as feed-forward), in `SimConfig.checks_per_step` chunks of physics steps; after each chunk
   the contacts are read (so brief touches inside the period are not missed).
5. Gripper: its state g (0 open .. 1 closed, what `Observation.gripper` reports) moves toward the
   command at 1 / `GRIPPER.stroke_time` per second; the fingers are position-servoed to g (and stop
   where an object blocks them).
6. Grasp (see `grasp_ok`), contacts (see `MujocoRobot` docstring), task progress
   (`task.update_progress` with `ilsa.tasks.WorldState`), observation and events.

Grasp criterion (checked at the end of every step while the gripper is commanded closed and nothing
is held), for each graspable object (cup; drawer handle; pill bottle):
- the fingers have closed onto it: the measured gap between the pads lies within
  [width - GRASP_GAP_BELOW, width + GRASP_GAP_ABOVE] of the object's width at its grasp point;
- its grasp point (cup / bottle centre, the handle's grasp point), in the TCP frame, lies between
  the pads: x (along the fingers) in GRASP_X_RANGE, |y| <= GRASP_Y_TOL, |z| <= the object's
  half-height allowance.
Then a weld equality (hand <-> object body; the drawer body for the handle, so pulling slides the
drawer) is switched on with the current relative pose, the finger targets stop where the fingers
touched it, and the object stops colliding with the hand (it still collides with the scene, which
is how a held cup hits the shelf). Opening the gripper (command < 0.5) switches all of it back.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from ilsa.exceptions import ConfigError, RobotError
from ilsa.geometry import matrix_to_rpy, rpy_to_matrix
from ilsa.robot import Command, Observation, StepEvents
from ilsa.sim.gen3 import ARM_CONTYPE, ARM_JOINTS, GEN3_JOINT_SPEED_LIMIT, GRIPPER
from ilsa.sim.ik import DampedLeastSquaresIK, IKConfig, rotation_error, rotvec_to_matrix
from ilsa.sim.scene import SceneOptions, SceneSpec, build_scene
from ilsa.tasks.base import Layout, Progress, TaskSpec, WorldState

GRASP_X_RANGE = (-0.03, 0.006)
"""[m] grasp point's position along the fingers, TCP frame: from 3 cm behind the TCP (toward the
palm face at -5.5 cm) to just short of the fingertips (+1 cm)."""
GRASP_Y_TOL = 0.015
"""[m] grasp point's offset across the fingers (closing fingers centre a free object)."""
GRASP_GAP_BELOW = 0.006
"""[m] the pads may sit this much inside the object's width (contact penetration, soft objects)."""
GRASP_GAP_ABOVE = 0.004
"""[m] ... or this much outside it (fingers touching but not yet squeezing)."""
SPEED_MARGIN = 0.97
"""Fraction of the joint speed limit the IK step may use: the servos overshoot a saturated ramp by
~1-2 % (measured), so commanding 97 % keeps the measured joint speed within the Gen3 limit."""
WINDUP_POS = 0.001
"""[m] most the step reference may lead the measured TCP position. Enough to hold a static load
(a held cup deflects the servos by ~0.4 mm) without creep, small enough that a user or policy
closing the loop on the measured position sees no limit cycle, and a blocked arm leans on an
obstacle by at most this plus one delta."""
WINDUP_ROT = 0.04
"""[rad] most the step reference may lead the measured TCP orientation (one full-scale step, ROT_STEP)."""
GRIPPER_CLOSED = 0.5
"""Gripper commands >= this close the gripper (and may grasp), below it open (and release)."""

SEED_POSTURE = (0.0, 0.45, -2.45, 0.0, 1.32, 0.0)
"""[rad] joint seed of the reset IK: elbow up, wrist bent so the tool is level and points forward
(one IK branch; the start pose's solution from here is continued through the whole trial)."""


@dataclass(frozen=True)
class SimConfig:
    """Settings of the MuJoCo backend."""

    physics_dt: float = 0.002
    """[s] physics step (reference-facts §3: "physics 2 ms, control 20 Hz is common")."""
    control_dt: float = 0.05
    """[s] control period (20 Hz, as above); must be a whole number of physics steps."""
    checks_per_step: int = 5
    """Chunks per control period: servo-target ramp points and contact reads (5 -> every 10 ms);
    the largest divisor of the physics steps per period not above this is used (`chunks`)."""
    base_pos: tuple[float, float, float] = (-0.25, -0.03, 0.0)
    """[m] robot base on the table. The task layouts put the start pose 0.30 m ahead of the origin
    with the tool level and pointing forward; a Gen3 with a 2F-85-sized gripper has its wrist
    0.30 m behind the TCP then, so the base must stand 0.25 m behind the origin to reach the start
    pose (J3's +-2.66 rad range limits how far the arm folds) and still reach the farthest pour
    pose (x 0.68, y -0.29, z 0.43) with the elbow bent; y -0.03 centres the asymmetric pour range."""
    joint_speed_limit: float = GEN3_JOINT_SPEED_LIMIT
    """[rad/s] per joint (reference-facts §3)."""
    solver_iterations: int = 8
    """Newton solver iterations per physics step (MuJoCo's default is 100; 8 converge here)."""
    ls_iterations: int = 6
    """Line-search iterations per solver iteration."""
    sleep: bool = True
    """Let objects at rest sleep (MuJoCo's sleeping islands: no collision tests against the table
    until something awake touches them). Results match the awake simulation to contact
    precision; it halves the physics cost of a resting cup or bottle (docs/bench/sim.md)."""
    ik: IKConfig = field(default_factory=IKConfig)
    """Inverse kinematics settings."""
    seed_posture: tuple[float, ...] = SEED_POSTURE
    """[rad] joint seed of the reset IK."""
    reset_tol: float = 1e-3
    """[m] a start pose the reset IK misses by more than this raises `RobotError`."""

    def __post_init__(self) -> None:
        if self.physics_dt <= 0 or self.control_dt <= 0:
            raise ConfigError(f"physics_dt and control_dt must be > 0 s; got {self.physics_dt}, {self.control_dt}")
        n = self.control_dt / self.physics_dt
        if abs(n - round(n)) > 1e-6 or round(n) < 1:
            raise ConfigError(f"control_dt ({self.control_dt} s) must be a whole multiple of physics_dt "
                              f"({self.physics_dt} s)")
        if self.checks_per_step < 1:
            raise ConfigError(f"checks_per_step must be >= 1; got {self.checks_per_step}")
        if self.joint_speed_limit <= 0:
            raise ConfigError(f"joint_speed_limit must be > 0 rad/s; got {self.joint_speed_limit}")
        if len(self.seed_posture) != 6:
            raise ConfigError(f"seed_posture needs 6 joint angles; got {len(self.seed_posture)}")

    @property
    def substeps(self) -> int:
        """Physics steps per control period."""
        return int(round(self.control_dt / self.physics_dt))

    @property
    def chunks(self) -> int:
        """Chunks actually used: the largest divisor of `substeps` not above `checks_per_step`."""
        return max(k for k in range(1, min(self.checks_per_step, self.substeps) + 1) if self.substeps % k == 0)


def _as_vec3(v, what: str) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise RobotError(f"Command.{what} must be a finite (3,) vector; got {v!r}")
    return a


class MujocoRobot:
    """The simulated Gen3 for one task (`ilsa.robot.Robot`).

    What counts as an obstacle contact (`StepEvents.contacts`, by obstacle name, `task.obstacles`
    names plus "table"): any touch between an arm link, the hand or a finger and an obstacle geom
    (shelf_board, shelf_back; housing; the drawer's floor and walls, not its handle; the table),
    and any touch between the *held* object and an obstacle geom, except the held object's
    supports: the table and its destination (bowl; drawer floor) never count, and the surface it
    stood on (table; housing top) does not count until it has first been lifted off it.
    Touching a free object (cup, bottle) or the bowl is not an obstacle contact. While the handle is
    held the drawer is the held object, so the hand touching the drawer then is not counted either.
    """

    def __init__(self, task: TaskSpec, config: SimConfig = SimConfig()):
        if not isinstance(task, TaskSpec):
            raise ConfigError(f"MujocoRobot needs a TaskSpec; got {type(task).__name__}")
        self.task = task
        self.config = config
        self.control_dt = config.control_dt
        self.model: mujoco.MjModel | None = None
        self.data: mujoco.MjData | None = None
        self.scene: SceneSpec | None = None
        self.layout: Layout | None = None
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}
        # per-component wall time [s] since reset, for benchmarks
        self.timings: dict[str, float] = {"ik": 0.0, "physics": 0.0, "contacts": 0.0, "progress": 0.0}
        self.timing_enabled = False

    # ------------------------------------------------------------------ setup
    def reset(self, layout: Layout) -> Observation:
        """Build the layout's scene, put the TCP at `layout.start_pos` (level, pointing forward).

        Each reset compiles a new `self.model` / `self.data` (the geometry depends on the layout):
        anything that holds them (a MuJoCo viewer) must take the new ones after a reset."""
        if layout.task != self.task.name:
            raise ConfigError(f"layout is for task {layout.task!r}, this robot runs {self.task.name!r}")
        self.close()
        cfg = self.config
        opts = SceneOptions(timestep=cfg.physics_dt, iterations=cfg.solver_iterations,
                            ls_iterations=cfg.ls_iterations, base_pos=cfg.base_pos, sleep=cfg.sleep)
        self.scene = build_scene(self.task, layout, opts)
        self.model = m = mujoco.MjModel.from_xml_string(self.scene.xml)
        self.data = d = mujoco.MjData(m)
        self.layout = layout
        self.phases = self.task.phases(layout)
        self.ik = DampedLeastSquaresIK(m, "tcp", ARM_JOINTS, cfg.ik)
        self._qadr = self.ik.qadr
        self._dadr = self.ik.dadr
        self._tcp = m.site("tcp").id
        self._hand = m.body("hand").id
        self._act_arm = np.array([m.actuator(f"a_{j}").id for j in ARM_JOINTS])
        self._act_vel = np.array([m.actuator(f"v_{j}").id for j in ARM_JOINTS])
        self._act_fingers = np.array([m.actuator(f"a_finger_{s}").id for s in ("left", "right")])
        self._finger_q = np.array([m.jnt_qposadr[m.joint(f"finger_{s}").id] for s in ("left", "right")])
        self._half_open = GRIPPER.open_gap / 2
        self._max_dq = SPEED_MARGIN * cfg.joint_speed_limit * cfg.control_dt

        q0, ep, er = self.ik.solve(np.asarray(cfg.seed_posture, float), np.asarray(layout.start_pos, float),
                                   rpy_to_matrix(np.zeros(3)), cfg.ik.reset_iterations)
        if ep > cfg.reset_tol or er > 10 * cfg.ik.tol_rot:
            raise RobotError(f"start pose {layout.start_pos} is out of reach from base {cfg.base_pos} "
                             f"(IK error {ep:.4f} m, {er:.4f} rad)")
        d.qpos[self._qadr] = q0
        d.ctrl[self._act_arm] = q0
        d.ctrl[self._act_vel] = 0.0
        d.ctrl[self._act_fingers] = 0.0
        mujoco.mj_forward(m, d)
        self._ref_pos, self._ref_rot = self.tcp_pose()

        # contact label tables
        self._labels = sorted(set(self.scene.obstacle_of_geom.values()))
        lab_id = {n: i for i, n in enumerate(self._labels)}
        geom_label = np.full(m.ngeom, -1, dtype=np.int64)
        for gname, lab in self.scene.obstacle_of_geom.items():
            geom_label[m.geom(gname).id] = lab_id[lab]
        arm_bodies = self._subtree(m, m.body("base").id)
        is_arm = np.isin(m.geom_bodyid, list(arm_bodies))
        pair = np.full((m.ngeom, m.ngeom), -1, dtype=np.int64)
        arm_ids = np.flatnonzero(is_arm)
        obs_ids = np.flatnonzero(geom_label >= 0)
        for a in arm_ids:
            pair[a, obs_ids] = geom_label[obs_ids]
            pair[obs_ids, a] = geom_label[obs_ids]
        self._geom_label = geom_label
        self._pair_list = pair.tolist()
        self._held_lists: dict[str, tuple[frozenset[int], list[int], list[int], frozenset[int]]] = {}
        for g in self.scene.graspables:
            body = m.body(g.body).id
            own = np.flatnonzero(m.geom_bodyid == body)
            lifted = geom_label.copy()
            lifted[own] = -1
            for s in g.target_support:
                lifted[m.geom(s).id] = -1
            unlifted = lifted.copy()
            for s in g.origin_support:
                unlifted[m.geom(s).id] = -1
            self._held_lists[g.name] = (frozenset(own.tolist()), unlifted.tolist(), lifted.tolist(),
                                        frozenset(m.geom(n).id for n in g.origin_support))
        self._graspables = {g.name: g for g in self.scene.graspables}
        self._own_geoms = {g.name: np.flatnonzero(m.geom_bodyid == m.body(g.body).id) for g in self.scene.graspables}
        self._free_conaffinity = m.geom_conaffinity.copy()
        self._held_conaffinity = m.geom_conaffinity & ~np.int32(ARM_CONTYPE)
        self._grasp_site = {g.name: m.site(g.site).id for g in self.scene.graspables}
        self._grasp_body = {g.name: m.body(g.body).id for g in self.scene.graspables}
        self._weld = {g.name: m.equality(f"grasp_{g.name}").id for g in self.scene.graspables}
        self._obj_bodies = {k: m.body(v).id for k, v in self.scene.object_bodies.items()}
        self._obj_sites = {k: m.site(v).id for k, v in self.scene.object_sites.items()}
        self._drawer_q = (m.jnt_qposadr[m.joint(self.scene.drawer_joint).id]
                          if self.scene.drawer_joint else None)

        self.gripper = 0.0
        self.held: str | None = None
        self._lifted = False
        self._finger_hold = np.zeros(2)
        self.progress = Progress()
        self._prev_contacts: frozenset[str] = frozenset()
        self.contact_counts: dict[str, int] = {}
        self.last_ik_error = (0.0, 0.0)
        for k in self.timings:
            self.timings[k] = 0.0
        return self._observation()

    @staticmethod
    def _subtree(m: mujoco.MjModel, root: int) -> set[int]:
        """Ids of `root` and every body below it."""
        out = {root}
        for b in range(m.nbody):  # bodies are stored parents first
            if m.body_parentid[b] in out and b != 0:
                out.add(b)
        return out

    def _require(self) -> tuple[mujoco.MjModel, mujoco.MjData]:
        if self.model is None or self.data is None:
            raise RobotError("call reset(layout) before step() or render()")
        return self.model, self.data

    # ------------------------------------------------------------------ measurements
    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Measured TCP position (3,) [m] and rotation matrix (3, 3)."""
        _, d = self._require()
        return d.site_xpos[self._tcp].copy(), d.site_xmat[self._tcp].reshape(3, 3).copy()

    def joints(self) -> np.ndarray:
        """Measured arm joint positions (6,) [rad]."""
        _, d = self._require()
        return d.qpos[self._qadr].copy()

    def finger_gap(self) -> float:
        """Measured gap between the finger pads [m]."""
        _, d = self._require()
        return float(GRIPPER.open_gap - d.qpos[self._finger_q].sum())

    def drawer_opening(self) -> float:
        """[m] (0 for a task without a drawer)."""
        if self._drawer_q is None:
            return 0.0
        return float(self.data.qpos[self._drawer_q])

    def object_positions(self) -> dict[str, np.ndarray]:
        """Current positions (3,) [m] of the task's objects (cup, bowl / handle, bottle, drawer)."""
        d = self.data
        out = {k: d.xpos[b].copy() for k, b in self._obj_bodies.items()}
        out.update({k: d.site_xpos[s].copy() for k, s in self._obj_sites.items()})
        return out

    def grasp_ok(self, name: str) -> bool:
        """The grasp criterion (module docstring) for graspable `name`, on the current state."""
        _, d = self._require()
        g = self._graspables[name]
        pos, rot = self.tcp_pose()
        r = rot.T @ (d.site_xpos[self._grasp_site[name]] - pos)  # grasp point in the TCP frame
        gap = self.finger_gap()
        return bool(
            g.width - GRASP_GAP_BELOW <= gap <= g.width + GRASP_GAP_ABOVE
            and GRASP_X_RANGE[0] <= r[0] <= GRASP_X_RANGE[1]
            and abs(r[1]) <= GRASP_Y_TOL
            and abs(r[2]) <= g.half_height
        )

    # ------------------------------------------------------------------ step
    def step(self, command: Command) -> tuple[Observation, StepEvents]:
        """Execute one control period of `command` (see the module docstring)."""
        m, d = self._require()
        cfg = self.config
        dpos = _as_vec3(command.delta_pos, "delta_pos")
        drpy = _as_vec3(command.delta_rpy, "delta_rpy")
        grip_cmd = float(command.gripper)
        if not np.isfinite(grip_cmd):
            raise RobotError(f"Command.gripper must be finite; got {command.gripper!r}")
        grip_cmd = min(max(grip_cmd, 0.0), 1.0)
        timing = self.timing_enabled
        if timing:
            import time
            t0 = time.perf_counter()

        released = None
        if self.held is not None and grip_cmd < GRIPPER_CLOSED:
            released = self.held
            self._detach()

        # IK target one delta away from the reference pose (the measured pose, see `_reference`)
        q_meas = d.qpos[self._qadr].copy()
        pos, rot = self._reference()
        rpy = matrix_to_rpy(rot)
        q_t, ep, er = self.ik.solve(q_meas, pos + dpos, rpy_to_matrix(rpy + drpy))
        dq = q_t - q_meas
        big = float(np.max(np.abs(dq)))
        clipped = big > self._max_dq
        if clipped:
            dq *= self._max_dq / big
        q_t = q_meas + dq
        self._ref_pos, self._ref_rot = self.ik.fk(q_t)  # the pose the joints are now sent to
        self.last_ik_error = (ep, er)
        if timing:
            t1 = time.perf_counter()
            self.timings["ik"] += t1 - t0

        # gripper state and finger targets
        rate = cfg.control_dt / GRIPPER.stroke_time
        self.gripper = float(np.clip(self.gripper + np.clip(grip_cmd - self.gripper, -rate, rate), 0.0, 1.0))
        fingers = np.full(2, self.gripper * self._half_open)
        if self.held is not None:
            fingers = np.minimum(fingers, self._finger_hold)

        # physics with a ramped servo target, contacts read after each chunk
        d.ctrl[self._act_fingers] = fingers
        k = cfg.chunks
        n = cfg.substeps // k
        touched: set[str] = set()
        t_contacts = 0.0
        d.ctrl[self._act_vel] = dq / cfg.control_dt  # velocity feed-forward, within the speed limit
        for i in range(1, k + 1):
            d.ctrl[self._act_arm] = q_meas + dq * ((i - 0.5) / k)  # chunk mid-point of the ramp
            mujoco.mj_step(m, d, n)
            if timing:
                tc = time.perf_counter()
            self._read_contacts(touched)
            if timing:
                t_contacts += time.perf_counter() - tc
        mujoco.mj_kinematics(m, d)
        if timing:
            t2 = time.perf_counter()
            self.timings["physics"] += t2 - t1 - t_contacts
            self.timings["contacts"] += t_contacts

        grasped = None
        if self.held is None and grip_cmd >= GRIPPER_CLOSED:
            for name in self._graspables:
                if self.grasp_ok(name):
                    self._attach(name)
                    grasped = name
                    break

        contacts = tuple(sorted(touched))
        new = tuple(c for c in contacts if c not in self._prev_contacts)
        self._prev_contacts = frozenset(contacts)
        for c in new:
            self.contact_counts[c] = self.contact_counts.get(c, 0) + 1

        objects = self.object_positions()
        ee_pos, ee_rot = self.tcp_pose()
        ee_rpy = matrix_to_rpy(ee_rot)
        opening = self.drawer_opening()
        before = self.progress
        world = WorldState(ee_pos=ee_pos, ee_rpy=ee_rpy, gripper=self.gripper, grasped=self.held,
                           objects=objects, drawer_opening=opening, dt=cfg.control_dt)
        self.progress = self.task.update_progress(self.layout, before, world)
        phase_done = self.phases[before.phase].name if self.progress.phase != before.phase else None
        success = self.progress.success and not before.success
        if success and phase_done is None:
            phase_done = self.phases[before.phase].name
        if timing:
            self.timings["progress"] += time.perf_counter() - t2

        obs = self._observation(ee_pos, ee_rpy, objects, opening)
        ev = StepEvents(contacts=contacts, new_contacts=new, grasped=grasped, released=released,
                        phase_done=phase_done, success=success,
                        extras={"ik_pos_err": ep, "ik_rot_err": er, "speed_clipped": float(clipped)})
        return obs, ev

    def _reference(self) -> tuple[np.ndarray, np.ndarray]:
        """The pose this step's delta is applied to: the measured TCP pose, moved toward the pose
        the previous step commanded by at most WINDUP_POS (position) and WINDUP_ROT (orientation).
        So a static load (a held cup) or servo lag does not turn into creep or drift, while a
        blocked arm leans on the obstacle by at most that bound plus one delta: no wind-up. (A
        5 mm position bound was tried first: a user or policy closing the loop on the measured
        position then saw servo overshoot and a +-5 mm limit cycle; with 1 mm and stiffer servos
        neither creep nor a cycle is measurable.)"""
        d = self.data
        pos = d.site_xpos[self._tcp].copy()
        rot = d.site_xmat[self._tcp].reshape(3, 3).copy()
        e = self._ref_pos - pos
        n = float(np.linalg.norm(e))
        if n > WINDUP_POS:
            e *= WINDUP_POS / n
        w = rotation_error(self._ref_rot, rot)
        a = float(np.linalg.norm(w))
        if a > WINDUP_ROT:
            w *= WINDUP_ROT / a
        return pos + e, rotvec_to_matrix(w) @ rot

    def _observation(self, ee_pos: np.ndarray | None = None, ee_rpy: np.ndarray | None = None,
                     objects: dict[str, np.ndarray] | None = None, opening: float | None = None) -> Observation:
        d = self.data
        if ee_pos is None:
            ee_pos, rot = self.tcp_pose()
            ee_rpy = matrix_to_rpy(rot)
        return Observation(time_s=float(d.time), ee_pos=ee_pos, ee_rpy=ee_rpy, gripper=self.gripper,
                           objects=self.object_positions() if objects is None else objects,
                           phase=self.progress.phase, grasped=self.held,
                           drawer_opening=self.drawer_opening() if opening is None else opening,
                           joints=d.qpos[self._qadr].copy())

    def _attach(self, name: str) -> None:
        """Switch on the weld hand <-> object body with their current relative pose."""
        m, d = self.model, self.data
        eq = self._weld[name]
        b1, b2 = self._hand, self._grasp_body[name]
        anchor_w = d.site_xpos[self._grasp_site[name]]
        r2 = d.xmat[b2].reshape(3, 3)
        r1 = d.xmat[b1].reshape(3, 3)
        anchor2 = r2.T @ (anchor_w - d.xpos[b2])  # grasp point in body2's frame
        anchor1 = r1.T @ (anchor_w - d.xpos[b1])  # ... and in body1's frame
        q1inv = np.zeros(4)
        mujoco.mju_negQuat(q1inv, d.xquat[b1])
        rel = np.zeros(4)
        mujoco.mju_mulQuat(rel, q1inv, d.xquat[b2])
        m.eq_data[eq, 0:3] = anchor2
        m.eq_data[eq, 3:6] = anchor1
        m.eq_data[eq, 6:10] = rel
        m.eq_data[eq, 10] = 1.0
        d.eq_active[eq] = 1
        self.held = name
        self._lifted = False
        self._finger_hold = d.qpos[self._finger_q].copy()  # the fingers stay where they touched it
        # while welded, the object no longer collides with the hand (the finger-object contacts
        # would only fight the weld and cost the most solver work); it still collides with the scene
        own = self._own_geoms[name]
        m.geom_conaffinity[own] = self._held_conaffinity[own]

    def _detach(self) -> None:
        """Switch the grasp weld off and let the object collide with the hand again."""
        name = self.held
        self.data.eq_active[self._weld[name]] = 0
        own = self._own_geoms[name]
        self.model.geom_conaffinity[own] = self._free_conaffinity[own]
        self.held = None

    def _read_contacts(self, touched: set[str]) -> None:
        """Add the labels of this instant's obstacle contacts (see the class docstring) to `touched`."""
        d = self.data
        nc = d.ncon
        held = self.held
        if nc == 0:
            if held is not None:
                self._lifted = True
            return
        pair = self._pair_list  # nested lists: plain indexing beats numpy for a handful of contacts
        labels = self._labels
        if held is None:
            for g1, g2 in d.contact.geom[:nc].tolist():
                lab = pair[g1][g2]
                if lab >= 0:
                    touched.add(labels[lab])
            return
        own, unlifted, lifted, support = self._held_lists[held]
        table = lifted if self._lifted else unlifted
        on_support = False
        for g1, g2 in d.contact.geom[:nc].tolist():
            other = g2 if g1 in own else (g1 if g2 in own else -1)
            if other < 0:
                lab = pair[g1][g2]
            else:
                lab = table[other]
                on_support |= other in support
            if lab >= 0:
                touched.add(labels[lab])
        if not on_support:
            self._lifted = True

    # ------------------------------------------------------------------ rendering
    def render(self, width: int = 640, height: int = 480, camera: str | int | None = None) -> np.ndarray:
        """Offscreen RGB image (height, width, 3) uint8 (needs MUJOCO_GL=egl or osmesa headless)."""
        m, d = self._require()
        if width < 1 or height < 1 or width > m.vis.global_.offwidth or height > m.vis.global_.offheight:
            raise ConfigError(f"render size {width}x{height} must be within 1..{m.vis.global_.offwidth} x "
                              f"1..{m.vis.global_.offheight}")
        key = (width, height)
        if key not in self._renderers:
            try:
                self._renderers[key] = mujoco.Renderer(m, height=height, width=width)
            except Exception as e:  # no GL context
                raise RobotError(f"offscreen rendering failed ({e}); set MUJOCO_GL=egl before importing mujoco") from e
        r = self._renderers[key]
        if camera is None:
            r.update_scene(d)
        else:
            names = [m.camera(i).name for i in range(m.ncam)]
            if isinstance(camera, str) and camera not in names:
                raise ConfigError(f"unknown camera {camera!r}; valid: {', '.join(names)}")
            r.update_scene(d, camera=camera)
        return r.render().copy()

    def close(self) -> None:
        """Free the renderers (the model and data are dropped on the next reset)."""
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()
