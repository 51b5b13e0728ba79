"""Corrected trajectory supervision (paper §III-C-1) and the raw trajectory of variant A.

Input: a trial's step records (`ilsa.records.StepRecord`, one per control step, in order). Steps
are ROBOT (a_f executed), USER (override), PAUSED or IDLE (nothing moved).

Definitions used by `correct_trajectory`:

- The records are first split into *phase blocks* (maximal runs of equal `phase`); a corrected
  segment never crosses a phase boundary (its states carry one phase, one gripper value).
- An *override episode* in a block starts at a USER step t1 and ends at t2, the next ROBOT step (the
  robot resumes). Steps between t1 and t2 may be USER, PAUSED or IDLE: overrides separated only by
  pauses or idle steps form one episode. If the robot never resumes within the block, t2 is the
  block's end: the first record of the next block (where the phase changed), or the trial's last
  record ("override to the end").
- t0 is the start of the robot-executed period before t1: the previous episode's t2 (the step the
  robot resumed), or the block's first step when no episode precedes it in the block. An "override
  at the very start" (t1 is the block's first step) has t0 = t1.
- Each [t0, t2] stretch is replaced by the straight line from the pose at t0 to the pose at t2
  (position and rpy, `ilsa.kinematic.interpolate_segment`, at POS_STEP / ROT_STEP), with states built
  by `ilsa.state.build_state` (the block's phase, the gripper value recorded at t0), a_r the step
  along the line and a_u from the synthetic rule toward the pose at t2 (`synthetic_user_action`,
  seeded from the records, so the result is deterministic).
- Outside the stretches, ROBOT steps are kept as recorded: state, the real user input, a_r = the
  executed action. PAUSED and IDLE steps outside the stretches are dropped (nothing moved, and a
  zero action there would teach the robot to stand still).
- Slow kept steps are sped up (the released code's `adjust_slow`): a kept ROBOT step whose
  translation is a motion (at least `POLICY_STILL`) but slower than `SLOW_FLOOR` gets its
  translation scaled up to `SLOW_FLOOR`, direction kept. Those steps are the policy's own a_f,
  which blends its path with a disagreeing user's push and so runs at about 0.6 of full speed;
  learned as they are, each update would teach the robot to drive slower where it was used
  (measured: docs/bench/e2e.md, round 6). Steps that only rotate (the pour) are left as they are;
  the straight lines are at `POS_STEP` per step already (shorter only on their last step).

Consecutive overrides with a short robot run between them ("back-to-back") chain: the second
stretch starts where the first ended (its t0 is the first's t2), so the result is a connected path.

`raw_trajectory` (variant A, uncorrected) keeps every moving step (ROBOT and USER) as recorded, with
a_r = the executed action; PAUSED and IDLE steps are dropped as above.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence

import numpy as np

from ilsa.arbitration import POLICY_STILL
from ilsa.exceptions import DataError
from ilsa.kinematic import Trajectory, interpolate_segment, synthetic_user_action
from ilsa.records import Executed, StepRecord
from ilsa.state import ACTION_DIM, SLICES, STATE_DIM, USER_DIM, build_state, delta_to_action
from ilsa.tasks.base import Layout, TaskSpec


SLOW_FLOOR = 0.8
"""Translation speed (normalised, 1 = `POS_STEP` per step) below which a moving step of a corrected
trajectory is sped up to it: the released code raises corrected actions slower than 0.004 m per step
(`slow_speed`; its kinematic step is 0.005 m) to 0.004 m."""


def sped_up(a: np.ndarray) -> np.ndarray:
    """Action (6,) with a slow translation (`POLICY_STILL` <= |a[:3]| < `SLOW_FLOOR`) scaled up to
    `SLOW_FLOOR`, direction and rotation kept; any other action unchanged."""
    a = np.array(a, np.float32)
    n = float(np.linalg.norm(a[:3]))
    if POLICY_STILL <= n < SLOW_FLOOR:
        a[:3] *= SLOW_FLOOR / n
    return a


def _executed(r: StepRecord) -> Executed:
    return r.executed if isinstance(r.executed, Executed) else Executed(r.executed)


def _empty(source: str) -> Trajectory:
    return Trajectory(np.zeros((0, STATE_DIM)), np.zeros((0, USER_DIM)), np.zeros((0, ACTION_DIM)),
                      np.zeros(0, np.int64), source)


def _records_seed(records: Sequence[StepRecord]) -> int:
    h = hashlib.sha256()
    for r in records:
        h.update(np.asarray(r.ee_pos, np.float64).tobytes())
        h.update(np.asarray(r.user_action, np.float64).tobytes())
    return int.from_bytes(h.digest()[:8], "little")


def _blocks(records: Sequence[StepRecord]) -> list[tuple[int, int]]:
    """[start, end) index ranges of maximal runs of equal phase."""
    out, start = [], 0
    for i in range(1, len(records) + 1):
        if i == len(records) or records[i].phase != records[start].phase:
            out.append((start, i))
            start = i
    return out


def override_stretches(records: Sequence[StepRecord]) -> list[tuple[int, int, int]]:
    """(t0, t1, t2) of every override episode (definitions in the module docstring).

    t2 indexes the record whose pose ends the stretch; it is the block end (next block's first
    record, or the last record) when the robot does not resume.
    """
    out = []
    n = len(records)
    for b0, b1 in _blocks(records):
        prev_t2 = b0
        i = b0
        while i < b1:
            if _executed(records[i]) != Executed.USER:
                i += 1
                continue
            t1 = i
            j = i + 1
            while j < b1 and _executed(records[j]) != Executed.ROBOT:
                j += 1
            t2 = j if j < b1 else (b1 if b1 < n else n - 1)
            out.append((prev_t2, t1, t2))
            prev_t2 = t2
            i = j
    return out


def correct_trajectory(records: Sequence[StepRecord], task: TaskSpec, layout: Layout) -> Trajectory:
    """The corrected trajectory of one trial (source "corrected"); see the module docstring."""
    if not records:
        return _empty("corrected")
    phases = task.phases(layout)
    rng = np.random.default_rng(_records_seed(records))
    stretches = override_stretches(records)
    states, users, actions, phase = [], [], [], []
    replaced = np.zeros(len(records), dtype=bool)
    starts = {}
    for t0, _t1, t2 in stretches:
        replaced[t0:t2] = True  # t2 itself belongs to what follows (the robot's resumed run)
        starts[t0] = t2
    i = 0
    while i < len(records):
        if i in starts:
            t2 = starts[i]
            r0, r2 = records[i], records[t2]
            k = int(r0.phase)
            grip = float(np.asarray(r0.state, np.float32)[SLICES["gripper"]][0])
            p, rpy = interpolate_segment(np.asarray(r0.ee_pos), np.asarray(r0.ee_rpy),
                                         np.asarray(r2.ee_pos), np.asarray(r2.ee_rpy))
            end = p[-1]
            for m in range(len(p) - 1):
                states.append(build_state(task, layout, phases, k, p[m], rpy[m], grip))
                users.append(synthetic_user_action(rng, end - p[m]))
                actions.append(delta_to_action(p[m + 1] - p[m], rpy[m + 1] - rpy[m]))
                phase.append(k)
            i = max(t2, i + 1)
            continue
        r = records[i]
        if not replaced[i] and _executed(r) == Executed.ROBOT:
            states.append(np.asarray(r.state, np.float32))
            users.append(np.asarray(r.user_action, np.float32))
            actions.append(sped_up(r.executed_action))
            phase.append(int(r.phase))
        i += 1
    if not states:
        return _empty("corrected")
    return Trajectory(np.stack(states), np.stack(users), np.stack(actions), np.array(phase), "corrected")


def raw_trajectory(records: Sequence[StepRecord]) -> Trajectory:
    """The uncorrected trajectory (source "raw"): every ROBOT and USER step as recorded."""
    keep = [r for r in records if _executed(r) in (Executed.ROBOT, Executed.USER)]
    if not keep:
        return _empty("raw")
    for r in keep:
        if len(r.state) != STATE_DIM:
            raise DataError(f"step record at t={r.t} has a state of length {len(r.state)}; expected {STATE_DIM}")
    return Trajectory(
        np.array([r.state for r in keep], np.float32),
        np.array([r.user_action for r in keep], np.float32),
        np.array([r.executed_action for r in keep], np.float32),
        np.array([int(r.phase) for r in keep]),
        "raw",
    )
