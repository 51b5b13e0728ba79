"""Benchmark: one 60 s simulated trial, closed loop (physics, IK, policy, arbitration, simulated
participant), against the issue's budget of <= 3 s wall (>= 20x real time), with a per-component
breakdown. Baseline in the same run: the robot alone replaying the trial's own commands (no
participant, no policy, no arbitration, no records), i.e. the floor the closed loop sits on.

    python bench/bench_trial.py [--task cereal] [--condition static] [--repeats 3] [--checkpoint PATH]

The policy is the `default` model configuration; without --checkpoint its weights are freshly
initialised (its cost per call does not depend on the weight values; the participant still drives
the trial through the arbitration). The trial runs to its time-out of 60 s simulated time, so every
repeat times exactly 1200 control steps whatever happens in it.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from _common import at_least, run_script  # noqa: E402

SIM_SECONDS = 60.0
BUDGET_S = 3.0


def build_policy(task_name: str, checkpoint: str | None):
    import torch

    from ilsa.kinematic import generate_kinematic
    from ilsa.model import ActionModel, get_model_config
    from ilsa.normalization import Normalizer
    from ilsa.policy import Policy
    from ilsa.tasks import get_task

    if checkpoint:
        return Policy.from_checkpoint(checkpoint), f"checkpoint {checkpoint}"
    data = generate_kinematic(get_task(task_name), seed=0)
    norm = Normalizer.fit(np.concatenate([t.states for t in data]))
    torch.manual_seed(0)
    return Policy(ActionModel(get_model_config("default")), norm), "default config, untrained weights"


def one_trial(task_name: str, condition: str, policy, seed: int) -> dict:
    from ilsa.operators import ParticipantProfile, SimulatedParticipant
    from ilsa.robot import Command
    from ilsa.sim import MujocoRobot
    from ilsa.state import action_to_delta
    from ilsa.tasks import get_task
    from ilsa.trial import run_trial

    task = get_task(task_name)
    layout = task.sample_layouts(seed, 1)[0]
    robot = MujocoRobot(task)
    robot.timing_enabled = True
    op = SimulatedParticipant(ParticipantProfile.sample(np.random.default_rng(seed)), np.random.default_rng(seed))
    t0 = time.perf_counter()
    res = run_trial(robot, task, layout, condition, op, policy=policy if condition != "teleop" else None,
                    seed=seed, max_time_s=SIM_SECONDS, timings=True)
    wall = time.perf_counter() - t0
    tm = dict(res.timings)
    sim_parts = dict(robot.timings)  # ik / physics / contacts / progress inside robot.step (incl. reset)
    # baseline: the same robot replaying the recorded commands, nothing else
    cmds = []
    for r in res.records:
        dpos, drpy = action_to_delta(np.asarray(r.executed_action))
        cmds.append(Command(dpos, drpy, r.gripper))
    robot.timing_enabled = False
    t1 = time.perf_counter()
    robot.reset(layout)
    for c in cmds:
        robot.step(c)
    base = time.perf_counter() - t1
    robot.close()
    return {"wall": wall, "steps": res.summary.steps, "sim_s": res.records[-1].t + robot.control_dt,
            "timings": tm, "sim_parts": sim_parts, "baseline": base,
            "summary": res.summary}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="cereal", choices=["cereal", "pill"])
    ap.add_argument("--condition", default="static", choices=["teleop", "ilsa", "static"])
    ap.add_argument("--repeats", type=at_least(1), default=3)
    ap.add_argument("--checkpoint", default=None)
    args = ap.parse_args()

    import torch

    policy, what = build_policy(args.task, args.checkpoint)
    runs = [one_trial(args.task, args.condition, policy, seed) for seed in range(args.repeats)]
    med = lambda xs: statistics.median(xs)  # noqa: E731
    wall = med([r["wall"] for r in runs])
    base = med([r["baseline"] for r in runs])
    print(f"# bench_trial: task={args.task} condition={args.condition} repeats={args.repeats}")
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores (2-core CPU sandbox, shared); "
          f"python {platform.python_version()}, torch {torch.__version__}, torch threads in policy: {policy.threads}")
    print(f"policy: {what}")
    print(f"simulated time per trial: {runs[0]['sim_s']:.2f} s ({runs[0]['steps']} control steps)")
    print()
    print("| component | wall s (median) | share |")
    print("|---|---|---|")
    parts = {
        "simulated participant (operator.act)": med([r["timings"]["operator"] for r in runs]),
        "policy (Policy.act)": med([r["timings"]["policy"] for r in runs]),
        "arbitration (Arbiter.step)": med([r["timings"]["arbitration"] for r in runs]),
        "robot.step: IK": med([r["sim_parts"]["ik"] for r in runs]),
        "robot.step: physics": med([r["sim_parts"]["physics"] for r in runs]),
        "robot.step: contacts": med([r["sim_parts"]["contacts"] for r in runs]),
        "robot.step: progress + observation": med([r["sim_parts"]["progress"] for r in runs]),
    }
    robot_total = med([r["timings"]["robot"] for r in runs])
    parts["robot.step: other (gripper, grasp, bookkeeping)"] = max(
        0.0, robot_total - sum(v for k, v in parts.items() if k.startswith("robot.step")))
    parts["trial loop (state, records, reset, rest)"] = max(0.0, wall - sum(parts.values()))
    for k, v in parts.items():
        print(f"| {k} | {v:.3f} | {100 * v / wall:.0f}% |")
    print(f"| **closed-loop trial, total** | **{wall:.3f}** | 100% |")
    print()
    print(f"baseline (robot alone replaying the same {runs[0]['steps']} commands): {base:.3f} s")
    print(f"closed loop: {wall:.3f} s wall for {SIM_SECONDS:.0f} s simulated = {SIM_SECONDS / wall:.1f}x real time; "
          f"budget {BUDGET_S:.1f} s: {'PASS' if wall <= BUDGET_S else 'FAIL'}; "
          f"overhead over the robot alone: {wall / base:.2f}x")
    print("per-repeat wall s:", ", ".join(f"{r['wall']:.3f}" for r in runs),
          "| summaries:", "; ".join(f"overrides {r['summary'].overrides}, pauses {r['summary'].pauses}, "
                                     f"contacts {r['summary'].contacts}" for r in runs))


if __name__ == "__main__":
    run_script(main)
