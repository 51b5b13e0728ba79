"""Pipeline commands: `ablation` (the simulated ablation study) and `demo` (the README's main job)."""

from __future__ import annotations

import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Annotated, Optional

import typer

from ilsa.exceptions import ConfigError
from study.cli import app, interrupted, nonempty_path
from study.commands.progress import pretrain_with_bar


@app.command()
def ablation(
    directory: Annotated[Path, typer.Argument(parser=nonempty_path, help="new study directory for the ablation")],
    task: Annotated[Optional[str], typer.Option(help="task of the ablation (default: the protocol's; the shipped protocol and the paper: cereal)")] = None,
    experiments: Annotated[Optional[int], typer.Option(help="experiments per variant (default: the protocol's; the paper: 5)", min=1, max=100)] = None,
    variants: Annotated[Optional[str], typer.Option(help="comma-separated variants to compare, e.g. ilsa,C2,static (default: the protocol's)")] = None,
    jobs: Annotated[int, typer.Option(help="experiments run in parallel processes", min=1)] = 1,
    protocol: Annotated[Optional[Path], typer.Option(parser=nonempty_path, help="ablation protocol (default: protocols/ablation.toml)")] = None,
    seed: Annotated[Optional[int], typer.Option(help="study seed (default: the protocol's)")] = None,
    base: Annotated[Optional[Path], typer.Option(parser=nonempty_path, help="reuse base checkpoints DIR/<task>.pt")] = None,
) -> None:
    """The ablation study of paper §IV-B in simulation, with one simulated researcher.

    Every variant runs the protocol's trials per block (the paper: 4) in each experiment, on the same
    layout sequence within an experiment."""
    from study.pipeline import run_ablation
    from study.session import SessionInterrupted

    t0 = time.monotonic()
    names = None
    if variants is not None:
        names = [v.strip() for v in variants.split(",") if v.strip()]
        if not names:
            raise ConfigError(f"--variants {variants!r} names no variant; give e.g. --variants ilsa,C2,static")
    try:
        ids = run_ablation(directory, protocol, task=task, experiments=experiments, jobs=jobs, seed=seed,
                           base=base, make_base_model=pretrain_with_bar(jobs), variants=names)
    except SessionInterrupted as e:  # Ctrl-C or SIGTERM during the sessions: what was kept, how to go on
        if e.exit_code == 130:
            raise interrupted(str(e)) from None
        raise
    typer.echo(f"ablation done: {len(ids)} experiments in {time.monotonic() - t0:.0f} s; "
               f"analyse with: ilsa-study analyze {directory} --out {directory}/analysis")


@app.command()
def demo(
    directory: Annotated[Optional[Path], typer.Argument(parser=nonempty_path, help="new directory for the demo study (default: data/demo-<time>)")] = None,
    participants: Annotated[int, typer.Option(help="simulated participants (4 = each group x order once)", min=1)] = 4,
    jobs: Annotated[int, typer.Option(help="sessions, and the pretraining of the tasks, run in parallel processes", min=1)] = 2,
    cache: Annotated[Path, typer.Option(parser=nonempty_path, help="where pretrained base models are cached between demos")] = Path("data/cache"),
    seed: Annotated[Optional[int], typer.Option(help="study seed (default: the protocol's)")] = None,
) -> None:
    """The main job, on embedded defaults: a small simulated user study, end to end.

    It pretrains (or reuses cached) base models, runs a small simulated user study of the paper's
    protocol, analyses it and prints the key tables."""
    from study.pipeline import run_demo

    if directory is None:
        directory = Path("data") / f"demo-{datetime.now(timezone.utc):%Y%m%d-%H%M%S}"
    t0 = time.monotonic()
    result = run_demo(directory, cache, participants=participants, jobs=jobs, seed=seed,
                      make_base_model=pretrain_with_bar(jobs))
    typer.echo(result.summary_text())
    typer.echo(f"\ndemo done in {time.monotonic() - t0:.0f} s")
    typer.echo(f"study:   {directory}   (ilsa-study status {directory}; ilsa-study verify {directory})")
    typer.echo(f"report:  {result.files['report']}")
    typer.echo(f"figures: {result.out_dir / 'figures'}   tables: {result.out_dir / 'tables'}")
    typer.echo(f"replay a trial: ilsa-study replay {next(iter(sorted(Path(directory).rglob('trial1.mcap'))), '<trial.mcap>')}")
