"""Benchmark of the study platform's logging (issue 4 performance targets).

1. Logging overhead: the same closed-loop trial (MuJoCo robot, simulated participant, static
   policy, the core's arbitration; identical seeds, so identical steps) run alternately without
   any `on_step` sink (the baseline) and with the MCAP `TrialLogger` plus the Rerun
   `RerunTrialRecorder` drawing the arm as a session's does (their per-step cost *and* the
   finish/flush at the end). Target: <= 5 %.
2. MCAP size per simulated minute of trial. Target: <= 2 MB.
3. Peak memory (max RSS) of a whole `ilsa-study session` process. Target: < 2 GB.

    python bench/bench_logging.py            # full: 60 s trials, 5 repeats, a 16-trial session
    python bench/bench_logging.py --quick    # smaller, for a smoke run

Prints a Markdown table (paste into docs/bench/logging.md).
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _common import run_script  # noqa: E402


def make_checkpoint(tmp: Path, model_config: str) -> Path:
    """A briefly pretrained model (the weights only change what the policy says, not its cost)."""
    import torch

    from ilsa.checkpoint import save_checkpoint
    from ilsa.kinematic import generate_kinematic
    from ilsa.model import get_model_config
    from ilsa.tasks import get_task
    from ilsa.training import clone_config, get_train_config, pretrain

    torch.set_num_threads(1)
    cfg = get_model_config(model_config)
    data = generate_kinematic(get_task("cereal"), n=10, seed=0)
    model, norm, stats = pretrain("cereal", cfg, seed=0, data=data,
                                  train_config=clone_config(get_train_config("default"), pretrain_steps=50))
    out = tmp / "cereal.pt"
    save_checkpoint(out, model, cfg, norm, stats)
    return out


def one_trial(ckpt: Path, seconds: float, seed: int, log_dir: Path | None):
    """(CPU seconds of run_trial incl. logger finish (all threads of this process), steps,
    simulated seconds, mcap bytes, CPU seconds spent inside the loggers)."""
    from ilsa.arbitration import Arbiter
    from ilsa.operators.simulated import ParticipantProfile, SimulatedParticipant
    from ilsa.policy import Policy
    from ilsa.sim import MujocoRobot, SimConfig
    from ilsa.tasks import get_task
    from ilsa.trial import run_trial
    from study.logs.mcap_log import TrialLogger
    from study.logs.rerun_log import RerunTrialRecorder
    from study.session import _arm_points_for

    task = get_task("cereal")
    layout = task.sample_layouts(seed, 1)[0]
    robot = MujocoRobot(task, SimConfig())
    policy = Policy.from_checkpoint(ckpt)
    rng = np.random.default_rng(seed)
    op = SimulatedParticipant(ParticipantProfile.sample(rng), rng=rng)
    meta = {"participant": "PBENCH1", "group": "G2", "condition": "static", "task": "cereal", "trial": 1,
            "layout": layout.to_dict(), "seed": layout.seed, "model_hash": "0" * 64, "software_version": "bench",
            "variant": "static", "study_kind": "user_study", "experiment": None, "operator_kind": "simulated"}
    sink = None
    logger = recorder = None
    if log_dir is not None:
        obstacles = task.obstacles(layout)
        logger = TrialLogger(log_dir / f"trial{seed}.mcap", meta, obstacles=obstacles)
        recorder = RerunTrialRecorder(log_dir / f"trial{seed}.rrd", meta, obstacles=obstacles,
                                      link_positions=_arm_points_for(robot))  # the arm, as a session draws it

        def sink(rec, obs, ev):
            c = time.process_time()
            logger.on_step(rec, obs, ev)
            recorder.on_step(rec, obs, ev)
            inside[0] += time.process_time() - c

    inside = [0.0]
    w0 = time.perf_counter()
    t0 = time.process_time()
    res = run_trial(robot, task, layout, "static", op, policy=policy, seed=seed, max_time_s=seconds,
                    on_step=sink, arbiter=Arbiter(None, robot.control_dt))
    if logger is not None:
        c = time.process_time()
        logger.finish(res.summary)
        recorder.flush(res.summary)
        inside[0] += time.process_time() - c
    cpu = time.process_time() - t0
    wall = time.perf_counter() - w0
    robot.close()
    size = (log_dir / f"trial{seed}.mcap").stat().st_size if log_dir is not None else 0
    sim_s = res.records[-1].t + robot.control_dt if res.records else 0.0
    return cpu, len(res.records), sim_s, size, inside[0], wall


def session_peak_rss(tmp: Path, ckpt: Path, trials_per_block: int, timeout_s: float, model_config: str) -> tuple[float, float, int]:
    """Run a G1 session (ilsa + teleop, both tasks) in a child process; (max RSS [MiB], wall [s], trials)."""
    proto = tmp / "bench_session.toml"
    proto.write_text(f"""
[study]
kind = "user_study"
name = "logging benchmark session"
[tasks]
names = ["cereal", "pill"]
trials_per_block = {trials_per_block}
timeout_s = {timeout_s}
[groups.G1]
conditions = ["ilsa", "teleop"]
[allocation]
block_size = 2
slots = 2
[questionnaire]
after_trial = {trials_per_block}
[model]
config = "{model_config}"
[pretrain]
n_trajectories = 10
""")
    d = tmp / "study"
    cli = [sys.executable, "-c", "from study.cli import main; main()"]
    subprocess.run([*cli, "init", str(d), "--protocol", str(proto), "--checkpoint-cereal", str(ckpt),
                    "--checkpoint-pill", str(make_pill_checkpoint(tmp, model_config))], check=True,
                   capture_output=True)
    pid = subprocess.run([*cli, "enroll", str(d)], check=True, capture_output=True, text=True).stdout.split()[-1]
    t0 = time.perf_counter()
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    subprocess.run([*cli, "session", str(d), "--participant", pid, "--operator", "sim"], check=True,
                   capture_output=True)
    wall = time.perf_counter() - t0
    peak_kib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return max(peak_kib, before) / 1024.0, wall, 4 * trials_per_block


def make_pill_checkpoint(tmp: Path, model_config: str) -> Path:
    from ilsa.checkpoint import save_checkpoint
    from ilsa.kinematic import generate_kinematic
    from ilsa.model import get_model_config
    from ilsa.tasks import get_task
    from ilsa.training import clone_config, get_train_config, pretrain

    out = tmp / "pill.pt"
    if out.exists():
        return out
    cfg = get_model_config(model_config)
    data = generate_kinematic(get_task("pill"), n=10, seed=0)
    model, norm, stats = pretrain("pill", cfg, seed=0, data=data,
                                  train_config=clone_config(get_train_config("default"), pretrain_steps=50))
    save_checkpoint(out, model, cfg, norm, stats)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="20 s trials, 3 repeats, 2 trials per block")
    ap.add_argument("--model-config", default="default")
    ap.add_argument("--no-session", action="store_true", help="skip the peak-memory session run")
    args = ap.parse_args()
    seconds, repeats, tpb, tmo = (20.0, 3, 2, 20.0) if args.quick else (60.0, 7, 4, 60.0)
    with tempfile.TemporaryDirectory(prefix="bench-logging-") as t:
        tmp = Path(t)
        ckpt = make_checkpoint(tmp, args.model_config)
        one_trial(ckpt, 2.0, 0, None)  # warm-up (imports, first MuJoCo compile)
        one_trial(ckpt, 2.0, 0, tmp)
        base, logged, sizes, steps, sims, inside, wb, wl = [], [], [], [], [], [], [], []
        for _ in range(repeats):  # alternate so machine noise hits both alike
            w0, n0, s0, _, _, x0 = one_trial(ckpt, seconds, 100, None)
            w1, n1, s1, b1, i1, x1 = one_trial(ckpt, seconds, 100, tmp)
            wb.append(x0)
            wl.append(x1)
            assert n0 == n1, "the same seeded trial must take the same steps with and without logging"
            base.append(w0)
            logged.append(w1)
            sizes.append(b1)
            steps.append(n1)
            sims.append(s1)
            inside.append(i1)
        b, lg = float(np.median(base)), float(np.median(logged))
        overhead = (lg - b) / b * 100.0
        share = float(np.median(inside)) / b * 100.0
        wall_b, wall_l = float(np.median(wb)), float(np.median(wl))
        wall_over = (wall_l - wall_b) / wall_b * 100.0
        best_over = (min(logged) - min(base)) / min(base) * 100.0  # best-of-N: least disturbed by other load
        mb_per_min = float(np.median(sizes)) / 1e6 / (float(np.median(sims)) / 60.0)
        rss = swall = strials = None
        if not args.no_session:
            rss, swall, strials = session_peak_rss(tmp, ckpt, tpb, tmo, args.model_config)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}")
    print(f"trial: cereal, static policy ({args.model_config} config), simulated participant, "
          f"{int(np.median(steps))} steps = {np.median(sims):.1f} s simulated, {repeats} repeats (median)\n")
    print("| measure | value | target |")
    print("|---|---|---|")
    print(f"| trial loop without logging (wall) | {wall_b:.3f} s | baseline |")
    print(f"| trial loop with MCAP + Rerun logging (wall, incl. finish/flush) | {wall_l:.3f} s | |")
    print(f"| logging overhead, wall A/B | {wall_over:+.1f} % | <= 5 % |")
    print(f"| trial loop without logging (CPU time, all threads) | {b:.3f} s | baseline |")
    print(f"| trial loop with logging (CPU time, all threads) | {lg:.3f} s | |")
    print(f"| logging overhead, CPU A/B median (includes the writer thread) | {overhead:+.1f} % | <= 5 % |")
    print(f"| logging overhead, CPU A/B best of {repeats} | {best_over:+.1f} % | <= 5 % |")
    print(f"| logging CPU time in the control loop's thread / baseline loop | {share:.1f} % | <= 5 % |")
    print(f"| MCAP size per simulated minute | {mb_per_min:.2f} MB | <= 2 MB |")
    if rss is not None:
        print(f"| peak RSS of an `ilsa-study session` ({strials} trials, {tmo:.0f} s time-out, {swall:.0f} s wall) "
              f"| {rss:.0f} MiB | < 2048 MiB |")


if __name__ == "__main__":
    run_script(main)
