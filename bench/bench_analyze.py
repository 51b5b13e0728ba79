"""Benchmark: `ilsa-study analyze` on a synthetic 20-participant study of real MCAP logs.

The issue's budget is <= 10 s for 20 participants. The study (10 per group, 2 conditions x 2 tasks
x 4 trials = 320 trial logs plus 80 questionnaire files) is written with the platform's own
writers, one step record per 0.1 s of completion time (realistic file sizes). Measured:

- `cli`: the whole command as a user runs it (`ilsa-study analyze DIR --out OUT` in a fresh
  interpreter: imports, reading, statistics, CSVs, tables, figures, report);
- `in_process`: `analysis.analyze()` with the libraries already imported;
- baseline `full_read`: reading every trial log with the platform's full reader
  (`study.logs.mcap_log.read_trial`, every step decoded), which is what a plain analysis would do
  before any statistics.

Usage: python bench/bench_analyze.py [--participants 20] [--repeats 3] [--dir DIR]
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _common import at_least, run_script  # noqa: E402

BUDGET_S = 10.0
"""Issue 5: `analyze` alone <= 10 s for 20 participants."""


def _median_time(fn, repeats: int) -> tuple[float, list[float]]:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--participants", type=at_least(1), default=20)
    ap.add_argument("--repeats", type=at_least(1), default=3)
    ap.add_argument("--dir", type=Path, default=None, help="reuse (or create) the synthetic study here")
    args = ap.parse_args()

    from analysis import analyze
    from analysis.synthetic import write_synthetic_study
    from study.logs.mcap_log import iter_trial_logs, read_trial

    tmp = Path(tempfile.mkdtemp(prefix="bench_analyze_"))
    study = args.dir or tmp / "study"
    if not (study / "participants").is_dir():
        t0 = time.perf_counter()
        write_synthetic_study(study, participants=args.participants, steps_per_trial=None, seed=0)
        print(f"wrote synthetic study in {time.perf_counter() - t0:.1f} s: {study}")
    files = list(iter_trial_logs(study))
    size_mb = sum(p.stat().st_size for p in study.rglob("*.mcap")) / 1e6
    print(f"{len(files)} trial logs, {size_mb:.1f} MB of MCAP")

    out = tmp / "out"
    cli = [sys.executable, "-c", "from study.cli import main; main()", "analyze", str(study), "--out", str(out)]
    env = dict(os.environ, PYTHONPATH=str(ROOT))

    cli_cpu: list[float] = []

    def run_cli() -> None:
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        subprocess.run(cli, check=True, capture_output=True, env=env)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cli_cpu.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)

    def run_in_process() -> None:
        analyze(study, out, log=None)

    def full_read() -> None:
        for p in files:
            read_trial(p, recover=True)

    run_in_process()  # warm the imports and the page cache once
    load0 = f"{os.getloadavg()[0]:.2f}"
    t_cli, all_cli = _median_time(run_cli, args.repeats)
    t_in, all_in = _median_time(run_in_process, args.repeats)
    t_base, all_base = _median_time(full_read, args.repeats)

    print(f"machine: {platform.platform()}, {os.cpu_count()} CPUs visible, python {platform.python_version()}")
    print(f"load average before/after: {load0} / {os.getloadavg()[0]:.2f}")
    print(f"cli         median {t_cli:6.2f} s  runs {', '.join(f'{t:.2f}' for t in all_cli)}  (budget {BUDGET_S:.0f} s: {'OK' if t_cli <= BUDGET_S else 'OVER'})")
    print(f"cli CPU     median {statistics.median(cli_cpu):6.2f} s  runs {', '.join(f'{t:.2f}' for t in cli_cpu)}  (user + sys of the process)")
    print(f"in_process  median {t_in:6.2f} s  runs {', '.join(f'{t:.2f}' for t in all_in)}")
    print(f"baseline full_read (read_trial of every log, no statistics) median {t_base:6.2f} s  runs {', '.join(f'{t:.2f}' for t in all_base)}")
    if args.dir is None:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    run_script(main)
