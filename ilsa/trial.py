"""The closed-loop trial runner: operator -> (policy + arbitration | teleoperation) -> robot.

One control step of `run_trial`:
1. the operator reads the latest observation and returns a `UserInput`;
2. `teleop`: the sticks' translation (x `ilsa.state.USER_SPEED` x `ilsa.state.POS_STEP` per step) is executed, or
   in rotation mode the sticks' rotation (x `ilsa.state.ROT_STEP`);
   `ilsa`/`static`: the policy gives (a_m, a_f) from the raw state (`ilsa.state.build_state`) and
   a_u; the arbiter (`ilsa.arbitration`, paper §III-D) decides ROBOT / PAUSED / USER / IDLE for
   translation and orientation; rotation commanded directly (rotation mode) bypasses the policy;
3. the gripper command flips on a toggle;
4. the normalised action becomes a `Command` (`ilsa.state.action_to_delta`) and the robot steps;
5. a `StepRecord` is filled and handed to `on_step` (the study logger streams from it).

The trial ends on task success, at the time-out (simulated time, recorded as a failure with
`timed_out=True`; 300 s as released) or when the operator quits (`aborted=True`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ilsa.conditions import get_condition
from ilsa.exceptions import ConfigError
from ilsa.operators.base import Operator, UserInput
from ilsa.records import Executed, StepRecord, TrialSummary, count_episodes
from ilsa.robot import Command, Observation, Robot, StepEvents
from ilsa.state import ACTION_DIM, USER_SPEED, action_to_delta, build_state
from ilsa.tasks.base import Layout, TaskSpec

TRIAL_TIMEOUT_S = 300.0
"""A trial is abandoned after this much (simulated) time and recorded as a failure (released code)."""

OnStep = Callable[[StepRecord, Observation, StepEvents], None]


@dataclass
class TrialResult:
    """What one trial produced: every step's record, the summary, and the layout it ran on."""

    records: list[StepRecord]
    summary: TrialSummary
    layout: Layout
    condition: str = ""
    operator_kind: str = ""  # "simulated", "keyboard" or "gamepad": who produced the input
    timings: dict[str, float] = field(default_factory=dict)  # wall seconds per component


def _arbiter_for(arbiter_config: Any, control_dt: float) -> Any:
    """The core's arbiter (`ilsa.arbitration.Arbiter`) with `arbiter_config`
    (an `ilsa.arbitration.ArbitrationConfig`) or its default."""
    from ilsa import arbitration  # the learning core; imported here so teleop needs no torch

    return arbitration.Arbiter(arbiter_config, control_dt)  # None: ArbitrationConfig() defaults


def summarize(records: list[StepRecord], new_contacts: int, completion_time_s: float,
              success: bool, timed_out: bool = False, aborted: bool = False,
              uses_policy: bool = True) -> TrialSummary:
    """The trial summary from its step records.

    Overrides and pauses are counted as episodes (runs of consecutive steps,
    `ilsa.records.count_episodes`); a user step in rotation mode is direct rotation, not an
    override, and under teleoperation nothing is an override. `new_contacts` is the number of
    contact onsets (an obstacle touched that was not touched on the previous step).
    """
    executed = np.array([r.executed.value for r in records], dtype=object)
    rot = np.array([r.rotation_mode for r in records], dtype=bool)
    override = (executed == Executed.USER.value) & ~rot if uses_policy else np.zeros(len(records), bool)
    paused = executed == Executed.PAUSED.value
    return TrialSummary(
        completion_time_s=float(completion_time_s),
        success=bool(success),
        overrides=count_episodes(override),
        pauses=count_episodes(paused),
        contacts=int(new_contacts),
        steps=len(records),
        override_steps=int(np.count_nonzero(override)),
        pause_steps=int(np.count_nonzero(paused)),
        robot_steps=int(np.count_nonzero(executed == Executed.ROBOT.value)),
        contact_steps=int(sum(1 for r in records if r.contacts)),
        timed_out=bool(timed_out),
        aborted=bool(aborted),
    )


def run_trial(
    robot: Robot,
    task: TaskSpec,
    layout: Layout,
    condition: str,
    operator: Operator,
    policy: Any = None,
    arbiter_config: Any = None,
    seed: int | None = None,
    rng: np.random.Generator | None = None,
    max_time_s: float = TRIAL_TIMEOUT_S,
    on_step: OnStep | None = None,
    arbiter: Any = None,
    timings: bool = False,
) -> TrialResult:
    """Run one trial closed loop and return its records and summary.

    `condition`: a name in `ilsa.conditions.CONDITIONS`; `ilsa`/`static` need `policy` (an object
    with `reset()` and `act(state (23,), a_u (3,)) -> (a_m (6,), a_f (6,))`). `arbiter_config`
    configures the default `ilsa.arbitration.Arbiter`; `arbiter` replaces it (an object with
    `reset()` and `step(a_u, a_f) -> Decision`). `seed`/`rng`: randomness handed to the operator
    (`operator.reset(..., rng=...)`), so a seeded trial repeats exactly. `max_time_s`: time-out in
    simulated seconds. `on_step(record, observation_after, events)` is called after every step.
    `timings`: accumulate wall seconds per component into `TrialResult.timings`.
    """
    cond = get_condition(condition)
    if not (isinstance(max_time_s, (int, float)) and math.isfinite(max_time_s) and max_time_s > 0):
        raise ConfigError(f"max_time_s must be a positive number of seconds, got {max_time_s!r}")
    if layout.task != task.name:
        raise ConfigError(f"layout is for task {layout.task!r} but the task is {task.name!r}")
    if cond.uses_policy and policy is None:
        raise ConfigError(f"condition {condition!r} needs a policy; only 'teleop' runs without one")
    if rng is None and seed is not None:
        rng = np.random.default_rng(seed)

    clock = time.perf_counter
    tm: dict[str, float] = {"operator": 0.0, "policy": 0.0, "arbitration": 0.0, "robot": 0.0, "loop": 0.0}
    t_start = clock()
    dt = float(robot.control_dt)
    phases = task.phases(layout)
    obs = robot.reset(layout)
    events = StepEvents()
    operator.reset(task, layout, condition, dt, rng=rng)
    if cond.uses_policy:
        policy.reset()
        if arbiter is None:
            arbiter = _arbiter_for(arbiter_config, dt)
        arbiter.reset()

    gripper = 1.0 if obs.gripper >= 0.5 else 0.0
    records: list[StepRecord] = []
    last: StepRecord | None = None
    new_contacts = 0
    success = timed_out = aborted = False
    was_rot = False
    zeros6 = np.zeros(ACTION_DIM, dtype=np.float32)
    while True:
        t0 = clock()
        ui: UserInput = operator.act(obs, events, last)
        t1 = clock()
        tm["operator"] += t1 - t0
        if ui.quit:
            aborted = True
            break
        if ui.gripper_toggle:
            gripper = 1.0 - gripper
        state = build_state(task, layout, phases, obs.phase, obs.ee_pos, obs.ee_rpy, obs.gripper)
        a_u = np.zeros(3) if ui.rotation_mode else ui.translation.copy()
        a_m = a_f = zeros6
        cosine = float("nan")
        if cond.uses_policy:
            a_m, a_f = policy.act(state, a_u)
            a_m = np.asarray(a_m, dtype=np.float32).reshape(ACTION_DIM)
            a_f = np.asarray(a_f, dtype=np.float32).reshape(ACTION_DIM)
            t2 = clock()
            tm["policy"] += t2 - t1
            if ui.rotation_mode:
                if not was_rot:
                    arbiter.reset()  # a pause does not carry over a mode switch
                action = np.concatenate([np.zeros(3), ui.rotation])
                executed = Executed.USER if np.any(ui.rotation != 0) else Executed.IDLE
            else:
                decision = arbiter.step(a_u, a_f)
                action = np.asarray(decision.action, dtype=float).reshape(ACTION_DIM)
                executed = Executed(decision.executed)
                cosine = float(decision.cosine)
            tm["arbitration"] += clock() - t2
        else:
            action = (np.concatenate([np.zeros(3), ui.rotation]) if ui.rotation_mode
                      else np.concatenate([USER_SPEED * np.clip(ui.translation, -1.0, 1.0), np.zeros(3)]))
            executed = Executed.USER if np.any(action != 0) else Executed.IDLE
        was_rot = ui.rotation_mode
        action = np.clip(action, -1.0, 1.0)
        dpos, drpy = action_to_delta(action)
        t3 = clock()
        obs_next, events = robot.step(Command(delta_pos=dpos, delta_rpy=drpy, gripper=gripper))
        tm["robot"] += clock() - t3
        new_contacts += len(events.new_contacts)
        rec = StepRecord(
            t=float(obs.time_s),
            state=[float(v) for v in state],
            user_action=[float(v) for v in a_u],
            a_m=[float(v) for v in a_m],
            a_f=[float(v) for v in a_f],
            cosine=cosine,
            executed=executed,
            executed_action=[float(v) for v in action],
            gripper=gripper,
            rotation_mode=bool(ui.rotation_mode),
            phase=int(obs.phase),
            ee_pos=[float(v) for v in obs.ee_pos],
            ee_rpy=[float(v) for v in obs.ee_rpy],
            contacts=list(events.contacts),
            joints=[] if obs.joints is None else [float(v) for v in obs.joints],
            objects={k: [float(x) for x in v] for k, v in obs.objects.items()},
        )
        records.append(rec)
        last = rec
        obs = obs_next
        if on_step is not None:
            on_step(rec, obs, events)
        if events.success:
            success = True
            break
        if obs.time_s >= max_time_s - 1e-9:
            timed_out = True
            break
    tm["loop"] = clock() - t_start
    completion = max_time_s if timed_out else float(obs.time_s)
    summary = summarize(records, new_contacts, completion, success, timed_out, aborted, cond.uses_policy)
    return TrialResult(records, summary, layout, condition, getattr(operator, "kind", ""),
                       tm if timings else {})
