"""Where the time of a first trial goes: seconds per phase and per executed mode (docs/bench/e2e.md).

For each task and each of the first `--participants` simulated participants of `e2e_check.py`
(profile from seed 1000 + p, layout 0 of `task.sample_layouts(500 + p, 4)`, operator seed 7), runs
trial 1 under teleoperation and under the pretrained policy (static shared autonomy; the cached
checkpoint of `e2e_check.py`) and prints the completion time, pauses, overrides, the time in
rotation mode, and per phase the seconds the robot spent executing the policy (robot), paused,
executing the user's input (user) and idle.

    python bench/trial_breakdown.py [--tasks cereal,pill] [--participants 2] [--cache DIR]
"""

from __future__ import annotations

import argparse
import collections
from pathlib import Path

import torch

from _common import run_script
from e2e_check import add_common_args, participant_trials, pretrained, trial_operator
from ilsa.policy import Policy
from ilsa.sim import MujocoRobot, SimConfig
from ilsa.tasks import get_task
from ilsa.trial import run_trial


def breakdown(task_name: str, participants: int, cache: Path) -> None:
    task = get_task(task_name)
    model, norm = pretrained(task_name, cache)
    robot = MujocoRobot(task, SimConfig())
    for p in range(participants):
        profile, layouts = participant_trials(task, p)
        layout = layouts[0]
        for cond in ("teleop", "static"):
            op = trial_operator(profile, 0)
            pol = None if cond == "teleop" else Policy(model, norm)
            res = run_trial(robot, task, layout, cond, op, policy=pol, seed=0)
            dt = robot.control_dt
            s = res.summary
            rot = sum(r.rotation_mode for r in res.records) * dt
            print(f"{task_name} p{p} {cond}: {s.completion_time_s:.1f} s, pauses {s.pauses}, "
                  f"overrides {s.overrides}, rotation mode {rot:.1f} s, success {s.success}")
            per = collections.Counter((r.phase, r.executed.value) for r in res.records)
            for ph in sorted({r.phase for r in res.records}):
                parts = ", ".join(f"{mode} {per[(ph, mode)] * dt:.1f}" for mode in ("robot", "paused", "user", "idle")
                                  if per[(ph, mode)])
                print(f"    phase {ph}: {parts} [s]")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_common_args(ap, participants=2)
    args = ap.parse_args()
    torch.set_num_threads(1)
    for name in args.tasks.split(","):
        breakdown(name, args.participants, Path(args.cache))


if __name__ == "__main__":
    run_script(main)
