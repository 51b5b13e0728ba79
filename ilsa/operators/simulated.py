"""The simulated participant: the stand-in for a person in simulated studies.

It knows the task and its obstacles (what a participant sees in the scene), and drives the robot
the way the paper's users did, through the same 3-D stick input a person produces:

- **Route.** At the start of every phase it takes the task's collision-free via points
  (`TaskSpec.safe_route`) followed by the phase target, and pushes the stick toward the next one.
  It skips a via point when the straight line to the one after it is clear of the obstacles by
  `CLEARANCE` (a person goes straight when the way is clear).
- **Sticks.** One stick for x/y and one for z (paper §III-B). Each stick is pushed with magnitude
  `speed`, eased off proportionally inside `slow_radius` of the waypoint (speed-accuracy trade-off,
  Fitts 1954) but never below `MIN_PUSH` while the waypoint is not reached (a user learns the dead
  zone). Gaussian noise is added per axis and the device's dead zone (0.25, released code) applied.
- **Final approach.** A phase target is reached by aimed submovements (Woodworth 1899; Meyer et
  al. 1988): each aims at the target as perceived, with an error whose SD per axis is `perception`
  times the remaining distance (endpoint spread grows with movement amplitude, Schmidt et al. 1979);
  when the participant believes it has arrived it looks again (`reaction_s`) and, if it is not
  within `align_tol`, starts a new submovement. A robot that stops on its own at the target (shared
  autonomy), or does not move although it was commanded to (blocked, e.g. at the drawer's end
  stop), ends the submovement at once: the participant sees it. A submovement that has brought the hand no
  nearer its aim for `SUBMOVE_STALL_S` ends too (the robot going elsewhere), and it looks again.
- **Depth.** The endpoint error is stretched `depth_factor` times along the line of sight from
  the participant's eyes (`EYE`, seated beside the robot's base): pointing and reaching errors form
  ellipsoids elongated along the viewing direction (McIntyre et al. 1997).
- **Corrections one stick at a time.** The first submovement of a final approach uses both sticks;
  each correction after it uses one stick, x-y or z, whichever error looks larger (the paper's
  dual-stick mapping, §III-B; a novice with a multi-axis controller commands one control group at a
  time, the assumption behind mode-switching assistance, Herlant et al. 2016). That choice
  takes the other stick's axes to stay put. When the hand has moved off on them during a
  correction (their error grew by more than the tolerance, e.g. the robot driving along its own
  way), the participant sees the error on both and the next correction uses both
  sticks, as the first one did
  (measured: with one stick every time, an updated policy that answered the x stick with forward
  and up and the z stick with down and back kept a participant 1-2 cm from the place point for
  20 s, each correction undoing the last; docs/bench/e2e.md, round 11).
- **Going along with the robot.** When the robot drives on the final approach and its heading passes
  within the participant's own endpoint uncertainty of the believed target (`FOLLOW_SIGMAS`), the
  participant takes the robot's line as the better estimate and pushes along it (cue combination
  weighted by reliability, Ernst & Banks 2002): it does not fight a robot that goes where it wants
  to go, only one that goes elsewhere.
- **Steering law.** Far from obstacles the stick is pushed to `speed`; within `steer_width` of one
  the deflection falls in proportion to the clearance (speed through a constrained path grows with
  its width, Accot & Zhai 1997). This slows the participant's own driving (teleoperation,
  overrides) but not the robot's: in shared autonomy the robot moves at the policy's speed.
- **Reaction delay.** Every input reaches the device `reaction_s` late (a FIFO of control steps);
  human simple visual reaction time is about 0.2-0.3 s (Welford 1980; Jensen 2006). On the final
  approach it makes up for the delay: it lets go where it predicts the moving hand will be
  `reaction_s` ahead (people predict the delayed consequences of their commands with internal
  forward models; Miall & Wolpert 1996).
- **Containers.** A phase target inside an obstacle box (the bottle's place in the drawer) is
  reached from above: the participant releases at the box's top plus `CLEARANCE`.
- **Pushing.** The target of a grasp follows the object if it is nudged (wherever it stands; a fallen
  object only up to `TRACK_LIMIT`), and
  is approached `GRASP_DEPTH` past its centre. If the object moves while the hand is near it, the
  hand is pushing it. With the object between the open fingers the participant stops and closes
  the gripper on it (then checks, as below); if the object is between the pads (`PADS`), that grip
  stands even though the hand is not at its aimed grasp point. Pushed by the outside of a finger,
  the fingertips or the underside of the hand, it pulls the hand back along the approach axis for `BACKOFF_S` and
  approaches again.
- **Lining up.** When the robot carries the open hand toward an object to grasp more than
  `LINE_UP_TOL` across the fingers off the grasp point, at most `LINE_UP_RANGE` short of it along the fingers, the participant
  moves the hand across until it is lined up, then goes on in (a person brings the fingers either
  side of the object before closing in; a robot that drifts sideways on every approach otherwise
  pushes the object away with a fingertip, approach after approach). Like a submovement's end, the
  line-up's end is judged also where the moving hand will be `reaction_s` ahead.
- **Gripper.** At a phase target it dwells `decision_s` (checking the alignment), then toggles the
  gripper if the phase ends with the other gripper state. If the phase does not advance within
  `GRASP_CHECK_S` it toggles back and retries with half the alignment tolerance. If the hand lets go
  of the object a phase holds (the handle, the cup, the bottle) before the phase is done, e.g. a
  retry decided a reaction time before the grasp registered, it goes back to the object and grasps
  it again, then carries on with the phase.
- **Rotation.** Orientation is corrected in rotation mode when the error to the phase's target
  orientation exceeds `rot_tol` at the target (the pour is a roll to the pour angle); entering or
  leaving rotation mode costs `mode_switch_s` of no input (mode switching takes a large share of
  assistive-arm teleoperation time, Herlant et al. 2016). With the orientation done, in a phase that needs the
  held object somewhere (`TaskSpec.held_object_goal`: the cup over the bowl), a participant who
  sees it outside (the cereal falling beside the bowl) moves the hand until it is over it.
- **Persistence.** In shared autonomy the participant keeps pushing its own direction. If the robot
  pauses it pushes through the pause (so the arbitration turns the disagreement into an override),
  harder but the same way: the push is scaled up until its larger stick reaches `speed` (measured:
  pushing each stick to `speed` instead turned a pull out from under the shelf, 2 cm too high, into a
  push 45 degrees down into the table, which an update that had learnt to pull the cup out did not
  agree with), except that with probability 1 - `persistence` it first hesitates `hesitation_s` (once per route
  segment). When the robot has drifted more than `deviation_tol` off the route and the straight line
  back to the waypoint is not clear, it steers back to the route; after a contact it backs away from
  the obstacle for `BACKOFF_S` of motion (paused steps do not count: it pushes through the pause,
  so the arbitration hands it the override). When the hand stays pressed against an obstacle without moving
  (in contact, and the last commanded motion did not happen: `_stopped`) it backs away again,
  away from the obstacle and against the motion that pressed the hand in (the part touching may be
  the fingers or the arm, not the tool centre point the "away" direction is computed from), and
  takes the task's collision-free route from where it is (measured: without this, a participant
  whose hand rested on the pill housing's edge pushed into it, agreeing with the policy, for the
  rest of a 300 s trial; docs/bench/e2e.md). While the robot drives, the participant counter-steers against any
  noticeable sideways drift off its intended direction (`DRIFT_TOL`, `COUNTER_GAIN`), which makes
  the disagreement visible to the arbitration; when the robot's motion agrees with its route it
  just keeps pushing toward the waypoint and lets the robot drive.

- **Mapping errors** (off by default). With probability `mapping_error` the first push of a route
  segment has the x-y axes confused, a quarter turn either way, for `mapping_error_s`; then the
  participant sees the hand go wrong and pushes the right way. A participant who sees the robot
  already carrying the hand its way pushes along with that motion and makes no such error
  (`GOING_SPEED`). `sample` leaves it at 0: it exists to measure what an assistance that obeys every
  push costs a user who is sometimes wrong (docs/bench/e2e.md, rounds 14, 18 and 20).

`ParticipantProfile.sample(rng)` draws the parameters of one simulated person; the ranges are stated
next to each field. Every record the participant makes carries `kind = "simulated"`.
"""

from __future__ import annotations

from collections import deque
from dataclasses import asdict, dataclass, fields

import numpy as np

from ilsa.exceptions import ConfigError
from ilsa.geometry import Box, rpy_to_matrix, wrap_angle
from ilsa.operators.base import DEAD_ZONE, UserInput, apply_dead_zone
from ilsa.questionnaire import LIKERT_ITEMS, LIKERT_MAX, LIKERT_MIN
from ilsa.records import Executed, StepRecord
from ilsa.robot import Observation, StepEvents
from ilsa.state import POS_STEP
from ilsa.tasks.base import Layout, Phase, TaskSpec

OPERATOR_KIND = "simulated"
MIN_PUSH = DEAD_ZONE + 0.05
"""Smallest stick deflection the participant uses while still moving: just past the dead zone."""
CLEARANCE = 0.05
"""[m] margin by which a straight line must miss every obstacle to count as clear (about the
half-width of the Gen3's two-finger gripper)."""
VIA_TOL = 0.025
"""[m] distance at which a via point (not the phase target) counts as passed."""
ROT_SLOW = 0.3
"""[rad] orientation error below which the rotation stick is eased off."""
GRASP_CHECK_S = 1.0
"""[s] time after a gripper toggle within which the participant expects the phase to advance."""
BACKOFF_S = 0.5
"""[s] how long the participant backs away from an obstacle after touching it."""
MIN_ALIGN_TOL = 0.004
"""[m] the finest alignment a participant aims for on retries."""
REALIGN_FACTOR = 3.0
"""Once at a phase target, the participant moves again only if the tool is this many alignment
tolerances away (hysteresis: it does not chase the last millimetre while rotating or gripping)."""
DRIFT_TOL = 0.3
"""Sideways robot motion (in full-scale steps, `POS_STEP`, the mean over the last `PUSH_WINDOW_S`)
the participant notices while the robot drives; beyond it the participant counter-steers (measured:
judged on the last step alone, a participant correcting the hand's height at the pill bottle
counter-steered against each single 3 mm step the robot took along x, the robot followed the
counter-steer the other way a reaction time later, and every such step ended the pause that would
have handed the participant the override: a 60 s cycle in a 103.2 s trial)."""
COUNTER_GAIN = 1.0
"""Counter-steering: the participant pushes against the noticed sideways drift this strongly (a
person corrects a drifting vehicle by steering against the drift; 1 = cancels it)."""
GOING_SPEED = 0.25
"""Hand speed (fraction of the full-scale step, over the hand window) at which a participant sees
the robot carrying the hand somewhere: it then pushes along with that motion, if it goes its way,
instead of finding the stick's direction itself (no mapping error)."""
GRASP_DEPTH = 0.01
"""[m] how far past an object's centre, along the approach (tool x) axis, the participant brings the
tool centre point before closing: a person closes the hand with the object between the fingers,
not at the fingertips (the middle of the simulator's grasp window `ilsa.sim.env.GRASP_X_RANGE`,
-0.03..0.006 m object-minus-TCP, is about 1.2 cm)."""
PADS = (-0.03, 0.006)
"""[m] where along the fingers (TCP frame, object minus TCP) the pads close on an object: from 3 cm
behind the TCP to just short of the fingertips (the simulated gripper's `ilsa.sim.env.GRASP_X_RANGE`)."""
PADS_CENTRED = 0.015
"""[m] how far off the fingers' midline (across, `GRASP_Y_TOL`, and in height) an object may sit for
a grip decided on a push to stand."""
PUSH_TOL = 0.002
"""[m] motion of the object to be grasped within `PUSH_WINDOW_S` that shows the participant the hand
is pushing it."""
PUSH_WINDOW_S = 0.25
"""[s] time over which the participant sees an object move (measured: judged per 50 ms step, a
hand creeping at ~1.2 mm per step pushed a pill bottle 6 cm and off the housing unnoticed; the
trial ran to the 300 s time-out while the bottle rolled away on the table)."""
PUSH_NEAR = 0.10
"""[m] ... when the object is this close to the tool centre point (measured: at 0.06 m a finger's
outer side pushed a cup 11 cm with its centre 6.5 cm from the TCP, unnoticed, until it toppled
and rolled 40 cm away; the participant re-tried the grasp at the tracking limit for 300 s)."""
TRACK_LIMIT = 0.15
"""[m] how far from where it stood the participant follows an object it means to grasp once the
object has fallen (its height off by more than `STANDING_TOL`: a cup rolling on its side is not
chased across the table); one still standing is followed wherever it stands (measured: at 0.05 m
a cup pushed 6.7 cm ended 9 mm beyond the grasp window of a hand parked at the limit, and the
participant re-tried the grasp there until the 300 s time-out; at 0.15 m for a standing cup too, a
cup pushed 24 cm along the shelf's back panel in the ablation had the participant toggle the
gripper 8 cm from it for 250 s; following it, the participant reaches the cup, but that trial
still times out: the cup is pinned under the board against the back panel)."""
HELD_GOAL_MARGIN = 0.8
"""A participant who sees the held object outside where the phase needs it (the cup beside the
bowl, `TaskSpec.held_object_goal`) moves it to within this fraction of the tolerance."""
STANDING_TOL = 0.01
"""[m] an object whose centre is within this of the height it stood at is still standing."""
GRIP_ALIGN = 1.5
"""The participant toggles the gripper only with the tool within this many alignment tolerances."""
HAND_DEPTH = 0.055
"""[m] how far behind the tool centre point the palm face lies (`ilsa.sim.gen3.GRIPPER`: 6.5 cm
fingers, tips 1 cm ahead of the TCP)."""
HAND_REACH = 0.01
"""[m] how far ahead of the tool centre point the fingertips reach."""
HAND_HEIGHT = 0.04
"""[m] an object's centre this far above or below the tool centre point still has the fingers at
its height (the cup and the bottle stand 9-10 cm tall)."""
HAND_SPAN = 0.0425
"""[m] half the gap between the open fingers (Robotiq 2F-85: 85 mm): an object whose centre lies
within it, across the fingers, is between them."""
STOPPED_FRACTION = 0.25
"""The robot counts as stopped when it moved less than this fraction of the commanded translation
(plus `STOPPED_SLACK`) in a step that executed a motion (the policy's or the user's)."""
STOPPED_SLACK = 2e-4
"""[m] per-step motion a person cannot see."""
EYE = np.array([-0.70, -0.45, 0.60])
"""[m] where the participant's eyes are: seated beside and behind the robot's base (as a wheelchair
user beside an assistive arm), looking across the table along the arm's reach."""
TABLE = "table"
"""The contact name of the table top (`ilsa.sim.scene.TABLE_NAME`): a surface, not an obstacle box."""
LINE_UP_TOL = 0.0075
"""[m] how far off the line along its fingers through the grasp point the participant lets the
robot carry the open hand toward an object before it lines the hand up itself: an 85 mm gap closing
on a 70 mm cup leaves 7.5 mm a side (measured: a policy that drifted the hand 2.6 cm sideways on each
approach pushed the cup with a fingertip, the participant backed off and let it approach again,
and the cup went 16 cm back to the shelf's back panel and then along it: two 300 s time-outs)."""
LINE_UP_RANGE = 0.10
"""[m] ... within this distance of the grasp point along the fingers (where a person watches the
fingers against the object)."""
SUBMOVE_STALL_S = 1.0
"""[s] an aimed submovement that has brought the hand no nearer (by `STALL_PROGRESS`) to where it
aims for this long ends, and the participant looks again (submovements last a few tenths of a
second; Meyer et al. 1988). Measured: aiming 7 cm past a drawer's place point (the endpoint error
of a submovement begun 30 cm away), a participant pushed the bottle toward it for 75 s while the
updated policy, rightly, would not go there, and drove only the push's up and down."""
STALL_PROGRESS = 0.002
"""[m] progress toward the aim that counts as getting nearer."""
FOLLOW_SIGMAS = 2.0
"""On the final approach the participant goes along with the robot's heading when the robot's line
passes this many endpoint-error SDs (per axis, times sqrt(3) for the 3-D norm) or fewer from where
the participant believes the target is."""


@dataclass(frozen=True)
class ParticipantProfile:
    """One simulated person's parameters (the defaults are a typical novice)."""

    perception: float = 0.08  # endpoint error SD per axis / distance to the target; 0.04-0.12
    speed: float = 0.75  # stick deflection when far from a waypoint, 0..1; sampled 0.55-0.95
    noise: float = 0.08  # std of the stick noise per axis; sampled 0.03-0.15 (lower with skill)
    reaction_s: float = 0.25  # input delay [s]; sampled N(0.25, 0.05) clipped to 0.15-0.40
    slow_radius: float = 0.06  # [m] distance inside which it eases off; sampled 0.04-0.09
    steer_width: float = 0.10  # [m] obstacle clearance at which it stops slowing; 0.06-0.15
    depth_factor: float = 2.0  # endpoint error SD along the line of sight / across it; 1.5-3.0
    align_tol: float = 0.012  # [m] alignment it accepts at a target; sampled 0.008-0.016 (skill)
    rot_tol: float = 0.15  # [rad] orientation error it accepts at a target (about 9 degrees)
    mode_switch_s: float = 1.0  # [s] lost per rotation-mode switch; sampled lognormal, median 1 s
    decision_s: float = 0.5  # [s] dwell at a target before toggling the gripper; sampled 0.3-0.8
    persistence: float = 0.8  # probability of pushing through a pause at once; sampled 0.5-1.0
    hesitation_s: float = 0.6  # [s] released stick after a pause when not persisting; 0.3-1.0
    deviation_tol: float = 0.03  # [m] off-route drift it tolerates when the way back is blocked
    mapping_error: float = 0.0  # probability that a route segment's first push has the x-y axes confused; not sampled (0)
    mapping_error_s: float = 0.8  # [s] how long such a push lasts before the participant sees the hand go wrong
    leniency: float = 0.0  # questionnaire bias in scale points; sampled N(0, 0.5)
    likert_noise: float = 0.5  # std of the answer noise in scale points

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not np.isfinite(v):
                raise ConfigError(f"ParticipantProfile.{f.name} must be finite, got {v!r}")
        if not 0.0 < self.speed <= 1.0:
            raise ConfigError(f"ParticipantProfile.speed must be in (0, 1], got {self.speed}")
        for name in ("persistence", "mapping_error"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"ParticipantProfile.{name} must be in [0, 1], got {getattr(self, name)}")
        for name in ("perception", "depth_factor", "noise", "reaction_s", "mode_switch_s", "decision_s", "hesitation_s",
                     "mapping_error_s", "likert_noise"):
            if getattr(self, name) < 0:
                raise ConfigError(f"ParticipantProfile.{name} must be >= 0, got {getattr(self, name)}")
        for name in ("slow_radius", "steer_width", "align_tol", "rot_tol", "deviation_tol"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"ParticipantProfile.{name} must be > 0, got {getattr(self, name)}")

    @classmethod
    def sample(cls, rng: np.random.Generator) -> ParticipantProfile:
        """One person's parameters from `rng`: a latent skill in [0, 1] sets noise and precision
        together; speed, reaction time, mode-switch cost and patience vary independently."""
        skill = float(rng.uniform(0.0, 1.0))
        return cls(
            perception=0.12 - 0.08 * skill,
            speed=float(rng.uniform(0.55, 0.95)),
            noise=0.15 - 0.12 * skill,
            reaction_s=float(np.clip(rng.normal(0.25, 0.05), 0.15, 0.40)),
            slow_radius=float(rng.uniform(0.04, 0.09)),
            align_tol=0.016 - 0.008 * skill,
            mode_switch_s=float(np.clip(rng.lognormal(0.0, 0.3), 0.5, 2.5)),
            decision_s=float(rng.uniform(0.3, 0.8)),
            persistence=float(rng.uniform(0.5, 1.0)),
            hesitation_s=float(rng.uniform(0.3, 1.0)),
            leniency=float(rng.normal(0.0, 0.5)),
            steer_width=float(rng.uniform(0.06, 0.15)),  # drawn last: earlier draws unchanged
            depth_factor=float(rng.uniform(1.5, 3.0)),
        )

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


@dataclass(frozen=True)
class Experience:
    """What a participant experienced in one condition x task (means per trial), which the
    questionnaire answers are drawn from."""

    condition: str
    completion_time_s: float  # mean completion time [s]
    pauses: float = 0.0  # mean pause episodes per trial (provenance; answers use paused_share)
    overrides: float = 0.0  # mean override episodes per trial (provenance; answers use hand_share)
    contacts: float = 0.0  # mean obstacle-contact onsets per trial
    mode_switches: float = 0.0  # mean rotation-mode switches per trial
    success_rate: float = 1.0  # fraction of trials completed
    paused_share: float = 0.0  # mean fraction of a trial's steps the robot stood paused against the user's push
    hand_share: float = 0.0  # mean fraction of the moving steps the participant drove by hand (teleoperation: 1)

    @classmethod
    def from_results(cls, condition: str, results: list) -> Experience:
        """Means over `results` (a list of `ilsa.trial.TrialResult`)."""
        if not results:
            raise ConfigError("Experience.from_results needs at least one trial result")
        s = [r.summary for r in results]
        switches = [sum(1 for a, b in zip(r.records, r.records[1:]) if a.rotation_mode != b.rotation_mode)
                    + (1 if r.records and r.records[0].rotation_mode else 0) for r in results]
        paused, hand = [], []
        for r in results:
            modes = [rec.executed for rec in r.records]
            n_user, n_robot = modes.count(Executed.USER), modes.count(Executed.ROBOT)
            paused.append(modes.count(Executed.PAUSED) / max(1, len(modes)))
            hand.append(n_user / max(1, n_user + n_robot))
        return cls(
            condition=condition,
            completion_time_s=float(np.mean([x.completion_time_s for x in s])),
            pauses=float(np.mean([x.pauses for x in s])),
            overrides=float(np.mean([x.overrides for x in s])),
            contacts=float(np.mean([x.contacts for x in s])),
            mode_switches=float(np.mean(switches)),
            success_rate=float(np.mean([x.success for x in s])),
            paused_share=float(np.mean(paused)),
            hand_share=float(np.mean(hand)),
        )


LIKERT_REFERENCE_TIME_S = 60.0
"""[s] completion time that feels neither slow nor fast (the order of the paper's trial times)."""
LIKERT_BASE = 5.0
"""Answer (1-7) of a participant whose trials went without pauses, contacts, hand driving or delay."""
LIKERT_WEIGHTS: dict[str, dict[str, float]] = {
    # scale points per unit of: paused (share of the trial the robot stood still against the
    # participant's push, 0..1), hand (share of the moving time driven by hand, 0..1; teleoperation
    # 1), contacts and mode switches (per trial), extra time (per reference time beyond it,
    # negative when faster), failed-trial fraction. Each item falls with the experiences a person
    # would plausibly blame for it; driving by hand costs effort but is the feeling of control.
    "feel_in_control": {"paused": -3.0, "hand": 0.5, "contacts": -0.20, "time": -0.3, "fail": -1.5},
    "low_mental_effort": {"hand": -2.0, "paused": -1.0, "contacts": -0.10, "switches": -0.25, "time": -0.8,
                          "fail": -1.0},
    "intuitiveness": {"paused": -2.0, "hand": -0.5, "switches": -0.20, "time": -0.4, "fail": -1.0},
    "ease_of_task_completion": {"hand": -1.0, "paused": -1.0, "contacts": -0.20, "switches": -0.10, "time": -1.0,
                                "fail": -2.0},
    "smooth_motions": {"paused": -4.0, "contacts": -0.25, "switches": -0.15, "time": -0.3},
    "precise_motions": {"contacts": -0.35, "paused": -1.0, "time": -0.3, "fail": -1.0},
    "no_errors": {"paused": -2.0, "contacts": -0.45, "fail": -2.0},
}
"""Why shares and not counts: the released override cycle (`ilsa.arbitration`, 0.3 s obeyed, 0.4 s
stopped) cuts one continuous correction into many pause and override episodes, so their counts
measure the cycle's parameters, not what the participant lived through (measured: 40-100 pause
episodes per shared-autonomy trial; count weights saturated every answer at 1). The share of time
stopped and the share driven by hand do not change when the same correction is cut finer."""


class SimulatedParticipant:
    """A scripted, seeded participant (see the module docstring for its behaviour).

    `profile`: the person's parameters; `rng`: its noise source (a trial's `reset(..., rng=)`
    replaces it for that trial so a seeded trial repeats exactly).
    """

    kind = OPERATOR_KIND

    def __init__(self, profile: ParticipantProfile | None = None, rng: np.random.Generator | None = None) -> None:
        self.profile = profile or ParticipantProfile()
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self._trial_rng = self.rng
        self._task: TaskSpec | None = None
        self._layout: Layout | None = None
        self._pull_dir: np.ndarray | None = None  # the slide a held handle moves along (unit, 3,); set per phase

    # -- trial set-up -----------------------------------------------------------------------
    def reset(self, task: TaskSpec, layout: Layout, condition: str, control_dt: float,
              rng: np.random.Generator | None = None) -> None:
        if control_dt <= 0:
            raise ConfigError(f"control_dt must be > 0 s, got {control_dt}")
        self._task, self._layout, self._condition, self._dt = task, layout, condition, float(control_dt)
        self._trial_rng = rng if rng is not None else self.rng
        self._phases = task.phases(layout)
        n_delay = int(round(self.profile.reaction_s / self._dt))
        self._queue: deque[UserInput] = deque([UserInput()] * n_delay)
        self._phase = -1
        self._mode = False  # rotation mode as the participant has set it
        self._grip = 0.0  # gripper state as the participant has commanded it
        self._busy_until = -1.0  # no input until then (mode switch, hesitation, dwell)
        self._pending: str | None = None  # action to take when the busy time ends
        self._grip_on_push = False  # the pending grip was decided on a push with the object in the grip
        self._backoff_until = -1.0
        self._backoff_dir = np.zeros(3)
        self._line_up: np.ndarray | None = None  # where the participant lines the open hand up, if it does
        self._sub_best: tuple[float, float] | None = None  # (nearest distance to the aim, when) this submovement
        self._await_until: float | None = None  # waiting for the phase to advance after a toggle
        self._hesitated = False
        self._mapping_drawn = False  # this segment's mapping-error draw done
        self._confused_until = -1.0  # pushing with the x-y axes confused until then
        self._confusion = np.eye(2)
        self._was_paused = False
        self._aim: np.ndarray | None = None  # perception error (3,) [m] of the current submovement
        self._subs = 0  # submovements started on this phase's final approach
        self._stick: str | None = None  # "xy" / "z": the one stick a correction uses; None: both
        self._stick_from: np.ndarray | None = None  # where the current submovement began
        self._target_obj: str | None = None
        self._carry_goal: np.ndarray | None = None  # where the held object goes (3,) [m]
        self._held: str | None = None  # the object this phase began holding (handle, cup, bottle)
        self._regrasp: Phase | None = None  # grasping the held object again after the hand let go of it
        self._track_home: np.ndarray | None = None  # where the object to grasp stood when tracking began
        self._arrived = False  # at the phase target (translation done)
        # recent positions of the object to grasp and of the hand (the drift it counter-steers
        # against), over PUSH_WINDOW_S
        window = max(1, int(round(PUSH_WINDOW_S / self._dt))) + 1
        self._obj_seen: deque[np.ndarray] = deque(maxlen=window)
        self._hand_seen: deque[np.ndarray] = deque(maxlen=window)

    def close(self) -> None:
        pass

    # -- control ---------------------------------------------------------------------------
    def act(self, obs: Observation, events: StepEvents, last: StepRecord | None) -> UserInput:
        """The device input for the next step: the decision made `reaction_s` ago."""
        if self._task is None:
            raise ConfigError("SimulatedParticipant.act called before reset")
        self._queue.append(self._decide(obs, events, last))
        return self._queue.popleft()

    def _new_phase(self, obs: Observation) -> None:
        assert self._task is not None and self._layout is not None
        self._phase = obs.phase
        p = self._phases[min(obs.phase, len(self._phases) - 1)]
        vias = self._task.safe_route(self._layout, obs.phase, np.asarray(obs.ee_pos, float))
        target = np.array(p.target_pos, dtype=float)
        for box in self._obstacles(obs):  # a target inside an open container (the drawer):
            if box.contains(target):  # release above it, the hand clear of its walls
                target[2] = box.center[2] + box.half[2] + CLEARANCE
        self._route = [np.asarray(obs.ee_pos, float)] + [np.asarray(v, float) for v in vias] + [target]
        # pulling a drawer by its handle: the target is where the handle goes (the drawer open), and
        # the participant watches the handle, not the fingers; the hand can only go where it can
        pulling = p.subtask == "open" and obs.grasped is not None and obs.grasped in obs.objects
        self._carry_goal = target.copy() if pulling else None
        self._pull_dir = None
        if pulling:
            d = target - np.asarray(obs.objects[obs.grasped], float)
            self._pull_dir = d / max(float(np.linalg.norm(d)), 1e-9)
        # a target at an object (cup, handle, bottle) follows the object if it gets pushed
        self._target_obj = next((k for k in self._layout.objects if k != obs.grasped
                                 and np.linalg.norm(self._layout.obj(k) - p.target_pos) < 1e-3), None)
        self._held = obs.grasped if obs.grasped in obs.objects else None
        self._regrasp = None
        self._track_home = None
        self._grip_on_push = False
        self._await_until = None
        self._hesitated = False
        self._mapping_drawn = False
        self._start_approach()

    def _start_approach(self) -> None:
        """A new route to a new target: the first leg, the profile's tolerance, no submovement yet,
        and a new object to watch (or none)."""
        self._obj_seen.clear()
        self._idx, self._tol, self._subs, self._stick, self._aim = 1, self.profile.align_tol, 0, None, None
        self._arrived = False
        self._line_up = None
        self._sub_best = None

    def _start_regrasp(self, obs: Observation, pos: np.ndarray) -> None:
        """The hand let go of the object this phase holds, with the phase not done (measured: a retry
        of the handle's grasp, decided a reaction time before the grasp registered, opened the hand
        as the pull began; the participant, at the pull target with the gripper open as the phase
        ends, waited there for 300 s): a person sees the object left behind, goes back to it at
        `pos` (3,) [m] and grasps it again, then carries on with the phase."""
        assert self._held is not None
        p = self._phases[min(obs.phase, len(self._phases) - 1)]
        obj = np.asarray(obs.objects[self._held], dtype=float)
        self._regrasp = Phase(f"regrasp_{self._held}", p.subtask, obj.copy(), np.asarray(p.target_rpy, float), 1.0)
        self._route = [pos.copy(), obj.copy()]
        self._target_obj, self._track_home = self._held, obj.copy()
        self._carry_goal, self._pull_dir = None, None
        self._start_approach()

    def _replan(self, obs: Observation, pos: np.ndarray) -> None:
        """Take the task's collision-free via points again, from the current position `pos` (3,) [m]
        to the current phase target (a person who finds the way blocked looks for another)."""
        assert self._task is not None and self._layout is not None
        vias = [] if self._regrasp is not None else self._task.safe_route(self._layout, obs.phase, pos)
        self._route = [pos.copy()] + [np.asarray(v, float) for v in vias] + [self._route[-1]]
        self._idx = 1
        self._line_up = None
        self._mapping_drawn = False  # a new route: its first segment gets a mapping-error draw

    def _hold(self) -> UserInput:
        return UserInput(rotation_mode=self._mode)

    def _obstacles(self, obs: Observation) -> list[Box]:
        assert self._task is not None and self._layout is not None
        return self._task.obstacles(self._layout, drawer_opening=obs.drawer_opening)

    def _clear(self, a: np.ndarray, b: np.ndarray, obstacles: list[Box]) -> bool:
        return not any(o.inflated(CLEARANCE).segment_hits(a, b) for o in obstacles)

    def _decide(self, obs: Observation, events: StepEvents, last: StepRecord | None) -> UserInput:
        prof, t = self.profile, float(obs.time_s)
        pos = np.asarray(obs.ee_pos, dtype=float)
        self._hand_seen.append(pos)
        if obs.phase != self._phase:
            self._new_phase(obs)
        if self._regrasp is not None and obs.grasped == self._held:
            self._new_phase(obs)  # holding it again: on with the phase from here
        elif (self._regrasp is None and self._held is not None and obs.grasped is None and self._grip < 0.5
              and self._pending is None and self._await_until is None and self._held in obs.objects):
            self._start_regrasp(obs, pos)
        phase = self._regrasp or self._phases[min(obs.phase, len(self._phases) - 1)]

        if t < self._busy_until:
            return self._hold()
        if self._pending is not None:  # the busy time ends with a button press
            action, self._pending = self._pending, None
            if action == "mode":
                self._mode = not self._mode
                return UserInput(rotation_mode=self._mode)
            if action == "grip":
                # a grip decided because the hand pushes the object along in its grip stands while
                # the object is still between the pads; any other grip is called off if the hand
                # drifted off its target during the dwell
                obj = obs.objects.get(self._target_obj) if self._grip_on_push else None
                if obj is not None:
                    off = not self._in_grip(pos, rpy_to_matrix(obs.ee_rpy), np.asarray(obj, float))
                else:
                    off = np.linalg.norm(self._route[-1] - pos) > GRIP_ALIGN * self._tol
                self._grip_on_push = False
                if off:
                    self._arrived = False  # drifted off the target during the dwell: re-align first
                    return self._hold()
                self._grip = 1.0 - self._grip
                self._await_until = t + prof.reaction_s + GRASP_CHECK_S
                return UserInput(rotation_mode=self._mode, gripper_toggle=True)

        if self._await_until is not None:  # toggled the gripper; wait for the phase to advance
            if t < self._await_until:
                return self._hold()
            self._await_until = None  # it did not: undo the toggle and retry more precisely
            self._tol = max(MIN_ALIGN_TOL, self._tol / 2)
            self._arrived = False
            self._grip = 1.0 - self._grip
            return UserInput(rotation_mode=self._mode, gripper_toggle=True)

        # translation: follow the route to the phase target
        if self._target_obj is not None and self._target_obj in obs.objects:
            obj = np.asarray(obs.objects[self._target_obj], dtype=float)
            self._obj_seen.append(obj)
            pushed = (len(self._obj_seen) > 1 and np.linalg.norm(obj - self._obj_seen[0]) > PUSH_TOL
                      and np.linalg.norm(obj - pos) < PUSH_NEAR)
            home = self._layout.obj(self._target_obj) if self._track_home is None else self._track_home
            off = obj - home  # an object still standing is followed where it stands; a fallen one
            if np.linalg.norm(off) > TRACK_LIMIT and abs(off[2]) > STANDING_TOL:  # is not chased
                obj = home + off * (TRACK_LIMIT / np.linalg.norm(off))
            self._route[-1] = obj
            if phase.gripper_after > 0.5:  # to grasp it, close the hand with the object deep in it
                rot = rpy_to_matrix(obs.ee_rpy)  # tool frame: x along the fingers
                self._route[-1] = obj + GRASP_DEPTH * rot[:, 0]
                if pushed and self._grip < 0.5 and self._await_until is None:
                    self._aim = None
                    self._obj_seen.clear()  # judge the next push afresh
                    if self._between_fingers(pos, rot, obj):
                        # the hand is pushing the object along between its fingers: stop and close
                        self._busy_until = t + prof.reaction_s
                        self._pending = "grip"
                        self._grip_on_push = self._in_grip(pos, rot, obj)
                        return self._hold()
                    # pushing it with the outside of the hand: pull back and approach again
                    # (measured: stopping to close here, a hand resting on a cup's top called off
                    # every grip while the robot pushed the cup 15 cm along the table into the
                    # shelf's back panel; the trial took 112.9 s, 34.7 s with this)
                    self._backoff_dir = -rot[:, 0]  # pull back the way it came
                    self._backoff_until = t + BACKOFF_S
                    self._replan(obs, pos)
        if self._carry_goal is not None and obs.grasped is not None and obs.grasped in obs.objects:
            # the hand goes wherever brings the handle to its goal (it holds it off-centre by the
            # grasp's offset; measured: aiming the fingers at a drawer-pull target off the handle's
            # slide line, a participant pushed against the slide for 300 s and never let go)
            self._route[-1] = self._carry_goal + (pos - np.asarray(obs.objects[obs.grasped], float))
        final = self._route[-1]
        while self._idx < len(self._route) - 1:
            if np.linalg.norm(self._route[self._idx] - pos) < VIA_TOL:
                self._idx += 1
                self._hesitated = False
                self._mapping_drawn = False
            elif self._idx + 1 < len(self._route) - 1 and self._clear(pos, self._route[self._idx + 1], self._obstacles(obs)):
                self._idx += 1  # the straight line to the next via point is clear: skip this one
                self._mapping_drawn = False  # a new segment for the mapping-error draw
            else:
                break
        last_leg = self._idx == len(self._route) - 1
        if not last_leg:
            goal, tol, need_move = self._route[self._idx], VIA_TOL, True
        else:  # the final approach: aimed submovements at the perceived target
            tol = self._tol
            if self._aim is not None and last is not None and last.executed == Executed.ROBOT:
                self._follow_robot(pos, last, final)
            if self._aim is not None:
                stopped = last is not None and _stopped(last, pos)
                # a one-stick correction is done within tol / sqrt(2) on its axes, so that two of
                # them bring the hand within tol (measured: judged at tol, an error of 6.3 mm in x-y
                # and 6.6 mm in z, each within an 8.3 mm tolerance but 9.1 mm together, had the
                # participant "arrive" on either stick at once and look again forever)
                sub_tol = tol / np.sqrt(2.0) if self._stick is not None else tol
                lead = self._lead(pos, last)
                sub = self._sub_goal(final, pos)
                if min(np.linalg.norm(sub - pos), np.linalg.norm(sub - lead)) <= sub_tol:  # believes it has arrived: look again
                    self._aim = None
                    self._busy_until = t + prof.reaction_s
                    return self._hold()
                if stopped:  # the robot stopped (at the target, or blocked): look again now
                    self._aim = None
                elif t < self._backoff_until:  # backing away: progress counts again once it is over
                    self._sub_best = None
                elif self._stalled(float(np.linalg.norm(sub - pos)), t):  # no nearer for a while
                    self._aim = None
            # once at the target (rotating, or about to grip) it only re-aligns for a clear miss
            slack = REALIGN_FACTOR if (self._mode or self._arrived) else 1.0
            need_move = self._aim is not None or np.linalg.norm(final - pos) > slack * tol
            self._arrived = not need_move
            if need_move and self._aim is None and self._line_up is None:  # (a line-up aims itself)
                self._aim = self._perceive(pos, final)
                self._sub_best = None
                self._subs += 1
                carried = self._carried_off(pos, final, tol)
                self._stick = None
                if self._subs > 1 and not carried:  # a correction: one stick at a time, the larger perceived error first
                    e = final + self._aim - pos
                    self._stick = "xy" if np.linalg.norm(e[:2]) >= abs(e[2]) else "z"
                self._stick_from = pos.copy()
            goal = self._sub_goal(final, pos) if self._aim is not None else final
            if phase.gripper_after > 0.5 and self._grip < 0.5:
                line_up = self._lined_up_point(pos, rpy_to_matrix(obs.ee_rpy), final, last)
                if line_up is not None:
                    goal, need_move, self._aim, self._arrived = line_up, True, None, False
                    tol = min(tol, LINE_UP_TOL / 2)
        if need_move:
            if self._mode:  # back to translation mode first
                return self._switch_mode(t)
            return self._translate(obs, events, last, pos, goal, tol)

        # orientation at the target
        err = wrap_angle(np.asarray(phase.target_rpy, float) - np.asarray(obs.ee_rpy, float))
        if np.max(np.abs(err)) > prof.rot_tol:
            if not self._mode:
                return self._switch_mode(t)
            mag = prof.speed * np.minimum(1.0, np.abs(err) / ROT_SLOW)
            mag = np.where(np.abs(err) > prof.rot_tol, np.maximum(mag, MIN_PUSH), 0.0)
            rot = self._noisy(np.sign(err) * mag)
            return UserInput(rotation=rot, rotation_mode=True)

        if self._aim_held_object(obs):  # the cereal falls beside the bowl: move the hand first
            return self._hold()

        # gripper at the target: it grips only when aligned within GRIP_ALIGN tolerances
        if abs(phase.gripper_after - self._grip) > 0.5:
            if np.linalg.norm(final - pos) > GRIP_ALIGN * self._tol:
                if self._mode:  # orientation is done: back to translation mode to align
                    return self._switch_mode(t)
                self._arrived = False
                return self._hold()
            self._busy_until = t + prof.decision_s
            self._pending, self._grip_on_push = "grip", False
        return self._hold()

    def _aim_held_object(self, obs: Observation) -> bool:
        """At the target, with the orientation done, in a phase that needs the held object somewhere
        (`TaskSpec.held_object_goal`: the cup over the bowl): if the object is outside the phase's
        horizontal tolerance, the participant moves its target so that the object comes within
        `HELD_GOAL_MARGIN` of it, and returns True (measured: a cup gripped 2.7 cm off its centre
        was rolled at the pour position 14.1 cm from the bowl, 1 mm outside the pour's 14 cm; the
        participant, at its target with the roll done, waited there until the 300 s time-out)."""
        assert self._task is not None and self._layout is not None
        goal = self._task.held_object_goal(self._layout, obs.phase)
        if goal is None or obs.grasped is None or obs.grasped not in obs.objects:
            return False
        point, tol = goal
        miss = (np.asarray(point, float) - np.asarray(obs.objects[obs.grasped], float))[:2]
        d = float(np.linalg.norm(miss))
        if d <= tol:
            return False
        self._route[-1] = self._route[-1].copy()
        self._route[-1][:2] += miss * (1.0 - HELD_GOAL_MARGIN * tol / d)
        self._aim, self._arrived = None, False
        return True

    def _perceive(self, pos: np.ndarray, final: np.ndarray) -> np.ndarray:
        """The endpoint error (3,) [m] of a submovement from `pos` at the target `final`: per-axis
        SD `perception` times the distance, stretched `depth_factor` times along the line of sight
        from `EYE` (pointing and reaching errors form ellipsoids elongated along the viewing
        direction; McIntyre et al. 1997)."""
        dist = float(np.linalg.norm(final - pos))
        e = self._trial_rng.normal(0.0, self.profile.perception * dist, size=3)
        sight = final - EYE
        sight = sight / max(float(np.linalg.norm(sight)), 1e-9)
        e = e + (self.profile.depth_factor - 1.0) * float(e @ sight) * sight
        if self._pull_dir is not None:
            # pulling a handle on a slide, the hand can only go along it: a person judges how far
            # to pull, not a point in space (measured: a 5 cm height error in the pull target had
            # the participant push the handle down against its slide, and steer back and forth
            # along it, until the 300 s time-out)
            e = float(e @ self._pull_dir) * self._pull_dir
        return e

    def _carried_off(self, pos: np.ndarray, final: np.ndarray, tol: float) -> bool:
        """Whether the last one-stick correction, now ending at `pos`, left the error to `final` on
        the other stick's axes more than `tol` larger than where it began: the hand moved off on the
        axes that correction left alone (the robot driving its own way, or a back-off from a contact
        on the way), and the next correction uses both sticks."""
        if self._stick is None or self._stick_from is None:
            return False
        axes = slice(2, 3) if self._stick == "xy" else slice(0, 2)
        then = float(np.linalg.norm((final - self._stick_from)[axes]))
        now = float(np.linalg.norm((final - pos)[axes]))
        return now - then > tol

    def _sub_goal(self, final: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """Where the current submovement aims (3,): the believed target, on the axes of the one
        stick used for a correction (`_stick`; x-y on one stick, z on the other, paper §III-B)."""
        assert self._aim is not None
        believed = final + self._aim
        if self._stick is None:
            return believed
        goal = pos.copy()
        axes = slice(0, 2) if self._stick == "xy" else slice(2, 3)
        goal[axes] = believed[axes]
        return goal

    def _follow_robot(self, pos: np.ndarray, last: StepRecord, final: np.ndarray) -> None:
        """The robot drives on the final approach: if its heading passes within `FOLLOW_SIGMAS`
        of the participant's own endpoint uncertainty of where it believes the target is, the
        participant takes the robot's line as the better estimate and aims along it (a person
        combines its own noisy estimate with another cue; Ernst & Banks 2002)."""
        assert self._aim is not None
        v = pos - np.asarray(last.ee_pos, dtype=float)
        n = float(np.linalg.norm(v))
        if n < STOPPED_SLACK:
            return
        u = v / n
        believed = final + self._aim
        ahead = max(0.0, float((believed - pos) @ u))
        nearest = pos + ahead * u  # where the robot's line passes closest to the believed target
        sigma = self.profile.perception * float(np.linalg.norm(believed - pos))
        if np.linalg.norm(nearest - believed) <= FOLLOW_SIGMAS * sigma * np.sqrt(3.0):
            self._aim = nearest - final
            self._stick = None  # the robot composes the motion: push along it

    def _stalled(self, dist: float, t: float) -> bool:
        """Whether the current submovement, now `dist` [m] from its aim at time `t` [s], has got no
        nearer by `STALL_PROGRESS` for `SUBMOVE_STALL_S` (then the participant looks again)."""
        if self._sub_best is None or dist < self._sub_best[0] - STALL_PROGRESS:
            self._sub_best = (dist, t)
            return False
        if t - self._sub_best[1] >= SUBMOVE_STALL_S:
            self._sub_best = None
            return True
        return False

    def _lined_up_point(self, pos: np.ndarray, rot: np.ndarray, final: np.ndarray,
                        last: StepRecord | None) -> np.ndarray | None:
        """Where the participant moves the open hand to line it up with the grasp point `final` (3,)
        before going on in, or None when it lets the approach go on. The robot has carried the hand
        more than `LINE_UP_TOL` across the fingers (`rot[:, 1]`) off the grasp point `final`, within
        `LINE_UP_RANGE` of it along them (`rot[:, 0]`): the participant moves the hand across until
        within half the tolerance (a person brings the fingers either side of an object before
        closing in). It ends as a submovement does, also judged where the moving hand will be a
        reaction time ahead (`_lead`). The participant's own moves never start it (its submovements
        aim at the point)."""
        d = pos - final
        depth = float(d @ rot[:, 0])
        across = float(d @ rot[:, 1])
        off = abs(across)
        if self._line_up is not None:  # lining up: until within half the tolerance (or past the point),
            # here or a reaction time ahead (measured: judged only here, a participant let the robot
            # carry the hand across the 7.5 mm band and past it, 1.5 cm to either side, for 170 s)
            lead = abs(float((self._lead(pos, last) - final) @ rot[:, 1]))
            on = min(off, lead) > LINE_UP_TOL / 2 and depth <= 0
        else:  # the robot carried it off, near enough to see the fingers against the object
            robot = last is not None and last.executed == Executed.ROBOT
            on = robot and -LINE_UP_RANGE <= depth <= 0 and off > LINE_UP_TOL
        self._line_up = pos - across * rot[:, 1] if on else None
        return self._line_up

    def _lead(self, pos: np.ndarray, last: StepRecord | None) -> np.ndarray:
        """Where the moving hand at `pos` (3,) will be when an input decided now reaches the device:
        the inputs arrive `reaction_s` late, and a person predicts a moving hand that far ahead."""
        if last is None:
            return pos
        return pos + (pos - np.asarray(last.ee_pos, float)) * (self.profile.reaction_s / self._dt)

    def _switch_mode(self, t: float) -> UserInput:
        self._busy_until = t + self.profile.mode_switch_s
        self._pending = "mode"
        return self._hold()

    def _noisy(self, stick: np.ndarray) -> np.ndarray:
        """Human noise on the deflected axes, then the device's clip and dead zone."""
        s = np.asarray(stick, dtype=float)
        moving = s != 0
        noise = self._trial_rng.normal(0.0, self.profile.noise, size=3)
        return apply_dead_zone(np.clip(np.where(moving, s + noise, 0.0), -1.0, 1.0))

    def _translate(self, obs: Observation, events: StepEvents, last: StepRecord | None,
                   pos: np.ndarray, goal: np.ndarray, tol: float) -> UserInput:
        prof, t = self.profile, float(obs.time_s)
        obstacles = self._obstacles(obs)
        blocked = bool(events.contacts) and last is not None and _stopped(last, pos) and t >= self._backoff_until
        if events.new_contacts or blocked:
            touched = events.new_contacts or events.contacts
            self._backoff_dir = self._away_from(pos, touched, obstacles)
            if blocked:  # ... and pull back against the motion that pressed the hand in
                pressed = np.asarray(last.executed_action[:3], float)
                back = self._backoff_dir - pressed / max(float(np.linalg.norm(pressed)), 1e-9)
                if np.linalg.norm(back) > 1e-6:
                    self._backoff_dir = back / np.linalg.norm(back)
            self._backoff_until = t + BACKOFF_S
            self._aim = None  # a touch is news about where things are: look again afterwards
            if blocked:  # pressed against an obstacle and not moving: find a way round from here
                self._replan(obs, pos)
        if t < self._backoff_until:
            if last is not None and last.executed == Executed.PAUSED:
                self._backoff_until += self._dt  # it pushes through a pause: the time away counts only moving
            return UserInput(translation=self._noisy(prof.speed * self._backoff_dir))

        paused = last is not None and last.executed == Executed.PAUSED
        onset, self._was_paused = paused and not self._was_paused, paused
        if onset and not self._hesitated:  # the first pause on this segment: hesitate, or persist
            self._hesitated = True
            if self._trial_rng.uniform() > prof.persistence:
                self._busy_until = t + prof.hesitation_s
                return self._hold()

        aim = goal
        prev = self._route[self._idx - 1]
        closest = _closest_on_segment(prev, goal, pos)
        if np.linalg.norm(pos - closest) > prof.deviation_tol and not self._clear(pos, goal, obstacles):
            aim = closest  # drifted off the route and the way on is blocked: steer back
        d = aim - pos
        stick = np.zeros(3)
        dxy, dz = d[:2], d[2]
        nxy = float(np.linalg.norm(dxy))
        dist = float(np.linalg.norm(goal - pos))
        # steering law (Accot & Zhai 1997): speed through a constrained path grows with its width,
        # so the participant slows down near obstacles; the robot's own speed is the policy's
        top = prof.speed * min(1.0, _clearance(pos, obstacles) / prof.steer_width)
        if nxy > tol / 2:
            m = max(MIN_PUSH, min(top, prof.speed * min(1.0, nxy / prof.slow_radius)))
            stick[:2] = m * dxy / nxy
        if abs(dz) > tol / 2:
            m = max(MIN_PUSH, min(top, prof.speed * min(1.0, abs(dz) / prof.slow_radius)))
            stick[2] = m * np.sign(dz)
        if dist <= tol / 2 and not np.any(stick):
            return self._hold()
        stick[:2] = self._mapped(t, stick[:2], last)
        if paused:  # pushing through a pause means pushing firmly, the way it meant to go
            stick *= max(1.0, prof.speed / max(float(np.linalg.norm(stick[:2])), abs(float(stick[2]))))
        if last is not None and last.executed == Executed.ROBOT and np.any(stick):
            # the robot drives: counter-steer against its sideways drift off the intended direction
            seen = self._hand_seen  # observed motion per step over the window, full-scale units
            v = (pos - seen[0]) / (POS_STEP * max(1, len(seen) - 1))
            u = stick / np.linalg.norm(stick)
            drift = v - (v @ u) * u
            if np.linalg.norm(drift) > DRIFT_TOL:
                stick = np.clip(stick - COUNTER_GAIN * drift, -1.0, 1.0)
        return UserInput(translation=self._noisy(stick))

    def _mapped(self, t: float, xy: np.ndarray, last: StepRecord | None) -> np.ndarray:
        """The x-y push as the participant's hand makes it. With probability `mapping_error` the first
        push of a route segment has the axes confused: the stick is turned a quarter turn either way
        (forward taken for sideways, as from a seat beside the robot) for `mapping_error_s`, then the
        participant sees the hand go wrong and pushes right. The confusion is in finding the stick's
        direction for a motion one has in mind; a participant who sees the robot already carrying the
        hand its way (`_robot_going`) pushes along with the motion it sees and makes no such error.
        No draw is made at probability 0, so profiles without the error give the same trials as
        before it existed."""
        prof = self.profile
        if prof.mapping_error > 0 and not self._mapping_drawn and np.any(xy):
            self._mapping_drawn = True
            if self._trial_rng.uniform() < prof.mapping_error and not self._robot_going(xy, last):
                sign = 1.0 if self._trial_rng.uniform() < 0.5 else -1.0
                self._confusion = np.array([[0.0, -sign], [sign, 0.0]])
                self._confused_until = t + prof.mapping_error_s
        return self._confusion @ xy if t < self._confused_until else xy

    def _robot_going(self, xy: np.ndarray, last: StepRecord | None) -> bool:
        """Whether the robot is driving the hand in the x-y direction `xy` (2,) the participant means
        to push: executing the policy, moving at `GOING_SPEED` of full speed or more over the hand
        window, within 60 degrees of it."""
        seen = self._hand_seen
        if last is None or last.executed != Executed.ROBOT or len(seen) < 2:
            return False
        v = (seen[-1] - seen[0])[:2] / (POS_STEP * (len(seen) - 1))
        n = float(np.linalg.norm(v))
        return n >= GOING_SPEED and float(v @ xy) >= 0.5 * n * float(np.linalg.norm(xy))

    @staticmethod
    def _in_grip(pos: np.ndarray, rot: np.ndarray, obj: np.ndarray) -> bool:
        """Whether the object's centre `obj` (3,) is between the finger pads of the tool at `pos`
        with orientation `rot` (3, 3): along the fingers within `PADS`, centred across them and in
        height within `PADS_CENTRED` (measured: allowed the hand's 4 cm height, a grip closed 3.9 cm
        below a cup's centre held it, but the pour then never counted; a teleoperation trial ran
        to the 300 s time-out)."""
        r = _tool_frame(pos, rot, obj)
        return bool(PADS[0] <= r[0] <= PADS[1] and abs(r[1]) <= PADS_CENTRED and abs(r[2]) <= PADS_CENTRED)

    def _between_fingers(self, pos: np.ndarray, rot: np.ndarray, obj: np.ndarray) -> bool:
        """Whether the participant sees the object at `obj` (3,) between the open fingers of the
        tool at `pos` with orientation `rot` (3, 3): its centre within the fingers' length (palm face to fingertips, give
        or take the participant's alignment tolerance), within their span across, and at their
        height (`HAND_HEIGHT`)."""
        r = _tool_frame(pos, rot, obj)
        slack = GRIP_ALIGN * self._tol
        return bool(-HAND_DEPTH <= r[0] <= HAND_REACH + slack and abs(r[1]) <= HAND_SPAN and abs(r[2]) <= HAND_HEIGHT)

    def _away_from(self, pos: np.ndarray, names: tuple[str, ...], obstacles: list[Box]) -> np.ndarray:
        """Unit direction from the touched obstacles (nearest if unnamed) toward the tool (3,)."""
        touched = [o for o in obstacles if o.name in names]
        v = np.zeros(3)
        # the table top is touched from above: away from it is up (measured: taking the nearest box
        # instead, a hand on the table backed away from the drawer along the table, again and again,
        # until the 300 s time-out)
        if TABLE in names:
            v[2] += 1.0
        if not touched and obstacles and not np.any(v):
            touched = [min(obstacles, key=lambda o: np.linalg.norm(_closest_on_box(o, pos) - pos))]
        for o in touched:
            c = _closest_on_box(o, pos)
            d = pos - c
            n = float(np.linalg.norm(d))
            if n < 1e-6:  # inside the box: leave through the nearest face
                rel = pos - np.asarray(o.center)
                pen = np.asarray(o.half) - np.abs(rel)
                k = int(np.argmin(pen))
                d = np.zeros(3)
                d[k] = 1.0 if rel[k] >= 0 else -1.0
                n = 1.0
            v += d / n
        n = float(np.linalg.norm(v))
        return v / n if n > 1e-9 else np.array([0.0, 0.0, 1.0])

    # -- questionnaire ---------------------------------------------------------------------
    def answer_likert(self, experience: Experience, rng: np.random.Generator | None = None) -> dict[str, int]:
        """The 7 Likert answers (1-7) drawn from `experience`: `LIKERT_BASE` plus the person's
        leniency plus `LIKERT_WEIGHTS` times the experience, plus noise, rounded and clipped."""
        g = rng if rng is not None else self.rng
        x = {
            "paused": experience.paused_share,
            "hand": experience.hand_share,
            "contacts": experience.contacts,
            "switches": experience.mode_switches,
            "time": experience.completion_time_s / LIKERT_REFERENCE_TIME_S - 1.0,
            "fail": 1.0 - experience.success_rate,
        }
        out: dict[str, int] = {}
        for item in LIKERT_ITEMS:
            w = LIKERT_WEIGHTS[item]
            latent = LIKERT_BASE + self.profile.leniency + sum(w.get(k, 0.0) * v for k, v in x.items())
            latent += g.normal(0.0, self.profile.likert_noise)
            out[item] = int(np.clip(np.rint(latent), LIKERT_MIN, LIKERT_MAX))
        return out

    def likert_record(self, experience: Experience, rng: np.random.Generator | None = None) -> dict:
        """The answers with their provenance: `{"operator_kind": "simulated", "answers": ...,
        "experience": ..., "profile": ...}`."""
        return {"operator_kind": OPERATOR_KIND, "answers": self.answer_likert(experience, rng),
                "experience": asdict(experience), "profile": self.profile.to_dict()}


def _stopped(last: StepRecord, pos: np.ndarray) -> bool:
    """True if the last step executed a motion (robot or user) but the tool hardly moved."""
    if last.executed not in (Executed.ROBOT, Executed.USER) or last.rotation_mode:
        return False
    commanded = float(np.linalg.norm(np.asarray(last.executed_action[:3]))) * POS_STEP
    moved = float(np.linalg.norm(pos - np.asarray(last.ee_pos)))
    return moved < STOPPED_FRACTION * commanded + STOPPED_SLACK


def _closest_on_segment(a: np.ndarray, b: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The point of segment a-b (each (3,)) nearest to p."""
    d = b - a
    L2 = float(d @ d)
    if L2 < 1e-12:
        return a.copy()
    s = float(np.clip((p - a) @ d / L2, 0.0, 1.0))
    return a + s * d


def _tool_frame(pos: np.ndarray, rot: np.ndarray, obj: np.ndarray) -> np.ndarray:
    """The point `obj` (3,) in the frame of the tool at `pos` (3,) with orientation `rot` (3, 3)."""
    return rot.T @ (np.asarray(obj, float) - np.asarray(pos, float))


def _clearance(p: np.ndarray, obstacles: list[Box]) -> float:
    """[m] distance from p (3,) to the nearest obstacle (inf without obstacles, 0 inside one)."""
    if not obstacles:
        return float("inf")
    return min(float(np.linalg.norm(_closest_on_box(o, p) - p)) for o in obstacles)


def _closest_on_box(box: Box, p: np.ndarray) -> np.ndarray:
    """The point of `box` nearest to p (3,) (p itself if inside)."""
    c, h = np.asarray(box.center), np.asarray(box.half)
    return np.clip(p, c - h, c + h)
