"""`ilsa-study analyze`: statistics, tables and figures from a study directory's logs."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Optional

import typer

from ilsa.exceptions import IlsaError
from study.cli import app, nonempty_path


@app.command()
def analyze(
    study_dir: Annotated[Path, typer.Argument(parser=nonempty_path, help="Study directory whose MCAP trial logs are analysed.")],
    out: Annotated[Path, typer.Option("--out", "-o", parser=nonempty_path, help="Output directory (created if missing).")],
    jobs: Annotated[int, typer.Option(help="Worker processes for reading logs (1: in this process).", min=1)] = 1,
    reference: Annotated[Optional[str], typer.Option(help="Ablation variant every other variant is tested against (paired Wilcoxon, trial 2 on; default: ilsa where present).")] = None,
) -> None:
    """Analyse a study from its MCAP logs alone: CSVs with codebooks, tests, report, tables, figures.

    Writes under OUT trials.csv, likert.csv, tests.csv, exclusions.csv, key_findings.csv, checks.csv and summary_*.csv (each with a JSON codebook), report.md, tables/*.tex and figures/*.png. Excluded or recovered log files are listed on stderr and in the report."""
    from analysis import analyze as run_analysis

    if (problem := _out_among_records(study_dir, out)) is not None:  # before the logs are read
        print(f"error: --out {str(out)!r} {problem}; give a folder of its own, e.g. {str(study_dir / 'analysis')!r}",
              file=sys.stderr)
        raise typer.Exit(2)
    try:
        result = run_analysis(study_dir, out, jobs=jobs, log=sys.stderr, ablation_reference=reference)
    except IlsaError as e:  # one line, exit 2, also when the app is invoked without `main()`
        print(f"error: {e}", file=sys.stderr)
        raise typer.Exit(2) from None
    except OSError as e:  # e.g. OUT not writable: a file-system refusal, exit 1 (README, conventions)
        print(f"error: cannot write the analysis to {str(out)!r}: {e.strerror or e}", file=sys.stderr)
        raise typer.Exit(1) from None
    t = result.trials
    n_missing = sum(e.reason.startswith("missing:") for e in result.exclusions)
    print(f"analysed {len(t)} trials ({t['participant'].nunique()} participants/experiments), {len(result.likert)} Likert answers; "
          f"{len(result.exclusions) - n_missing} excluded, {n_missing} missing")
    print(f"report: {result.files['report']}")
    print(f"tables: {result.out_dir / 'tables'}  figures: {result.out_dir / 'figures'}")


RECORD_FOLDERS = ("participants", "models", "private")
"""Folders of a study directory that hold its recorded data (`study.paths.StudyPaths`)."""


def _out_among_records(study_dir: Path, out: Path) -> str | None:
    """Why `out` would mix the analysis with the study's records (None: it does not): the study
    directory itself, or a folder in or under one of its record folders."""
    try:
        root, target = study_dir.resolve(), out.resolve()
    except (OSError, RuntimeError):  # a symlink loop: the write reports it
        return None
    if target == root:
        return "is the study directory itself, whose files are its records"
    for name in RECORD_FOLDERS:
        folder = root / name
        if target == folder or folder in target.parents:
            return f"is inside the study's {name}/ folder, which holds its recorded data"
    return None
