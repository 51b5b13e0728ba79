"""Learning commands: `ilsa-study pretrain`."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from study.cli import app, nonempty_path
from study.paths import check_output_file


@app.command()
def pretrain(
    task: Annotated[str, typer.Option(help="Task to pretrain: cereal or pill.")],
    out: Annotated[Path, typer.Option(parser=nonempty_path, help="Checkpoint file to write (atomically).")],
    config: Annotated[str, typer.Option(help="Model config: paper, released, default, default-linear or test (ilsa.model.MODEL_CONFIGS).")] = "default",
    seed: Annotated[int, typer.Option(help="Seed of the kinematic data and of the training.")] = 0,
    steps: Annotated[int | None, typer.Option(help="Gradient steps (default: the train recipe's).")] = None,
    epochs: Annotated[int | None, typer.Option(help="Released-style epochs of 100 steps (overrides --steps).")] = None,
    recipe: Annotated[str, typer.Option(help="Training recipe: default, released or test.")] = "default",
    data: Annotated[Path | None, typer.Option(parser=nonempty_path, help="Load kinematic trajectories from this .npz instead of generating them.")] = None,
    save_data: Annotated[Path | None, typer.Option(parser=nonempty_path, help="Also write the kinematic trajectories to this .npz.")] = None,
) -> None:
    """Pretrain the ILSA action model on kinematic trajectories and write a checkpoint."""
    from ilsa.checkpoint import save_checkpoint
    from ilsa.exceptions import ConfigError, DataError
    from ilsa.kinematic import TrajectorySet, generate_kinematic
    from ilsa.model import get_model_config
    from ilsa.tasks import get_task
    from ilsa.training import get_train_config, pretrain as run_pretrain
    from study.protocol import MAX_TORCH_SEED

    if not 0 <= seed <= MAX_TORCH_SEED:  # torch.manual_seed takes 64 bits: a larger one was a traceback
        raise ConfigError(f"--seed must be within 0..{MAX_TORCH_SEED} (2**64 - 1), got {seed}")
    check_output_file(out, "--out", f"{task}.pt")  # before any work: training must not end in a refused write
    if save_data is not None:
        check_output_file(save_data, "--save-data", f"{task}.npz")
    spec = get_task(task)
    mcfg = get_model_config(config)
    tcfg = get_train_config(recipe)
    if epochs is not None:
        steps = epochs * 100  # released code: robomimic epochs of 100 gradient steps
    if steps is not None:
        if steps < 1:
            raise ConfigError(f"--steps/--epochs must give >= 1 gradient step; got {steps}")
        tcfg = replace(tcfg, pretrain_steps=steps, warmup_steps=min(tcfg.warmup_steps, steps // 2))
    trajs = TrajectorySet.load(data) if data is not None else generate_kinematic(spec, seed=seed)
    if trajs.task != task:  # before the progress bar: the refusal is the only line on stderr
        raise DataError(f"--data {data}: the trajectories are for task {trajs.task!r}, not {task!r}")
    if save_data is not None:
        trajs.save(save_data)
    console = Console(stderr=True)
    with Progress(TextColumn(f"pretrain {task}"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("batch loss {task.fields[loss]:.4f}"), TimeElapsedColumn(), TimeRemainingColumn(),
                  console=console, transient=False) as bar:
        tid = bar.add_task("pretrain", total=tcfg.pretrain_steps, loss=float("nan"))

        def progress(step: int, total: int, loss: float) -> None:
            if step % 10 == 0 or step == total:
                bar.update(tid, completed=step, loss=loss)

        model, normalizer, stats = run_pretrain(task, mcfg, seed=seed, data=trajs, train_config=tcfg,
                                                progress=progress)
    meta = {"task": task, "seed": seed, "model_config_name": config, "recipe": recipe,
            "data_hash": stats["data_hash"], "n_trajectories": stats["n_trajectories"],
            "steps": stats["steps"], "loss_last": stats["loss_last"], "wall_s": stats["wall_s"]}
    digest = save_checkpoint(out, model, mcfg, normalizer, meta)
    console.print(f"wrote {out} (sha256 {digest[:12]}, data {stats['data_hash'][:12]}, "
                  f"{stats['steps']} steps in {stats['wall_s']:.1f} s, mean loss of the last tenth {stats['loss_last']:.4f})")
