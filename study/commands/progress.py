"""Progress displays shared by the commands."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path


def pretrain_with_bar() -> Callable[[str, Path], None]:
    """A base-model maker for `study.management.init_study` that pretrains with the study's own
    protocol copy (`<study>/protocol.toml`, written before the base models) and shows a rich
    progress bar with the loss per task on stderr."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from study.paths import StudyPaths
    from study.protocol import load_protocol
    from study.session import pretrain_base_model

    console = Console(stderr=True)

    def make(task: str, out: Path) -> None:
        proto = load_protocol(StudyPaths(out.parents[2]).protocol)  # out = <study>/models/base/<task>.pt
        with Progress(TextColumn(f"pretraining {task}"), BarColumn(),
                      TextColumn("{task.completed}/{task.total} loss {task.fields[loss]:.4f}"), TimeElapsedColumn(),
                      console=console) as bar:
            tid = bar.add_task(task, total=None, loss=float("nan"))
            pretrain_base_model(proto, task, out,
                                progress=lambda s, n, loss: bar.update(tid, completed=s, total=n, loss=float(loss)))

    return make
