"""Benchmark of the MuJoCo robot (`ilsa.sim.MujocoRobot`): wall time per 50 ms control step, split
into IK, physics, contact reading and task progress, for a 60 s simulated closed-loop run of the
scripted route controller (`ilsa.sim.scripted`), against a plain baseline in the same run: bare
`mj_step(model, data, 25)` calls on the same model (physics alone, no Python around it).

    python bench/bench_sim.py                 # both tasks, 60 s, best of 3
    python bench/bench_sim.py --seconds 20 --repeats 1 --task cereal

The figures go to docs/bench/sim.md (written by hand from this output, with the machine named).
"""

from __future__ import annotations

import argparse
import os
import platform
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402

from _common import at_least, positive, run_script  # noqa: E402
from ilsa.sim import MujocoRobot, SimConfig  # noqa: E402
from ilsa.sim.scripted import run_route  # noqa: E402
from ilsa.tasks import get_task  # noqa: E402


def closed_loop(task_name: str, seconds: float, config: SimConfig, timing: bool) -> dict[str, float]:
    """Run the scripted controller over consecutive seeded layouts for `seconds` of simulated time.

    Returns wall seconds: total, per component (when `timing`), resets, plus step and trial counts.
    """
    task = get_task(task_name)
    robot = MujocoRobot(task, config)
    robot.timing_enabled = timing
    n_steps = int(round(seconds / config.control_dt))
    done = 0
    comp = {"ik": 0.0, "physics": 0.0, "contacts": 0.0, "progress": 0.0}
    reset_s = reset_cpu = 0.0
    trials = 0
    t0 = time.perf_counter()
    c0 = time.process_time()
    for layout in task.sample_layouts(2026, 1000):
        if done >= n_steps:
            break
        tr, cr = time.perf_counter(), time.process_time()
        robot.reset(layout)
        reset_s += time.perf_counter() - tr
        reset_cpu += time.process_time() - cr
        log = run_route(robot, layout, max_steps=n_steps - done, reset=False)
        done += log.steps
        trials += 1
        for k in comp:
            comp[k] += robot.timings[k]
    total = time.perf_counter() - t0
    out = {"wall_s": total, "cpu_s": time.process_time() - c0, "reset_cpu_s": reset_cpu, "steps": float(done), "trials": float(trials), "reset_s": reset_s}
    out.update({f"{k}_s": v for k, v in comp.items()})
    return out


def bare_physics(task_name: str, steps: int, config: SimConfig) -> tuple[float, float]:
    """(wall, process CPU) seconds for `steps` control periods of bare mj_step(model, data,
    substeps), arm holding its start pose."""
    task = get_task(task_name)
    robot = MujocoRobot(task, config)
    robot.reset(task.sample_layouts(2026, 1)[0])
    m, d = robot.model, robot.data
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        mujoco.mj_step(m, d, config.substeps)
    return time.perf_counter() - t0, time.process_time() - c0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", choices=["cereal", "pill", "both"], default="both")
    ap.add_argument("--seconds", type=positive, default=60.0, help="simulated seconds per run")
    ap.add_argument("--repeats", type=at_least(1), default=3, help="runs per figure; the best (least disturbed) is kept")
    args = ap.parse_args()
    tasks = ["cereal", "pill"] if args.task == "both" else [args.task]
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}; "
          f"mujoco {mujoco.__version__}; simulated {args.seconds:g} s per run, best of {args.repeats}")
    variants = {
        "default": SimConfig(),
        "no sleeping": SimConfig(sleep=False),
        "solver 100 iterations (MuJoCo default)": SimConfig(solver_iterations=100, ls_iterations=50),
        "contacts read once per step": SimConfig(checks_per_step=1),
    }
    for task_name in tasks:
        print(f"\n## {task_name}")
        n = int(args.seconds / 0.05)
        bw, bc = min(bare_physics(task_name, n, SimConfig()) for _ in range(args.repeats))
        print(f"baseline, bare mj_step x25 per control step (arm holding, objects at rest): "
              f"{1e3 * bc / n:.3f} ms/step CPU, {1e3 * bw / n:.3f} ms/step wall")
        # repeats interleaved across variants so that load changes hit them alike; best run kept
        runs: dict[str, list[dict[str, float]]] = {k: [] for k in variants}
        for _ in range(args.repeats):
            for name, cfg in variants.items():
                runs[name].append(closed_loop(task_name, args.seconds, cfg, timing=True))
        print("| variant | CPU ms/step | wall ms/step | wall per 60 s sim | IK | physics | contacts | progress | other |")
        print("|---|---|---|---|---|---|---|---|---|")
        for name in variants:
            best = min(runs[name], key=lambda r: r["cpu_s"] - r["reset_cpu_s"])
            steps = best["steps"]
            step_wall = best["wall_s"] - best["reset_s"]
            step_cpu = best["cpu_s"] - best["reset_cpu_s"]
            parts = {k: 1e3 * best[f"{k}_s"] / steps for k in ("ik", "physics", "contacts", "progress")}
            other = 1e3 * step_wall / steps - sum(parts.values())
            print(f"| {name} | {1e3 * step_cpu / steps:.3f} | {1e3 * step_wall / steps:.3f} | "
                  f"{step_wall / steps * (60.0 / 0.05):.2f} s | {parts['ik']:.3f} | {parts['physics']:.3f} | "
                  f"{parts['contacts']:.3f} | {parts['progress']:.3f} | {other:.3f} |")
        r = min((closed_loop(task_name, args.seconds, SimConfig(), timing=False) for _ in range(args.repeats)),
                key=lambda r: r["cpu_s"])
        print(f"default without the component timers: {1e3 * (r['cpu_s'] - r['reset_cpu_s']) / r['steps']:.3f} ms/step "
              f"CPU, {1e3 * (r['wall_s'] - r['reset_s']) / r['steps']:.3f} ms/step wall; reset (scene build, "
              f"compile, IK) {1e3 * r['reset_s'] / r['trials']:.1f} ms wall per trial; {int(r['trials'])} trials "
              f"in {args.seconds:g} s simulated")
        print("(component columns are wall ms/step from the robot's timers; 'other' = wall total minus them)")

if __name__ == "__main__":
    run_script(main)
