"""Progress displays shared by the commands."""

from __future__ import annotations

from pathlib import Path


class _PretrainWithBar:
    """A base-model maker for `study.management.init_study` that pretrains with the study's own
    protocol copy (`<study>/protocol.toml`, written before the base models) and shows a rich
    progress bar with the loss per task on stderr; `make_all` pretrains the tasks `jobs` at a time
    in separate processes (`study.pretraining`), one bar each."""

    def __init__(self, jobs: int = 1) -> None:
        self.jobs = jobs

    def __call__(self, task: str, out: Path) -> None:
        self.make_all([(task, out)])

    def make_all(self, todo: list[tuple[str, Path]]) -> None:
        from rich.console import Console
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        from study.paths import StudyPaths
        from study.pretraining import pretrain_base_models

        protocol = StudyPaths(Path(todo[0][1]).parents[2]).protocol  # out = <study>/models/base/<task>.pt
        with Progress(TextColumn("pretraining {task.description}"), BarColumn(),
                      TextColumn("{task.completed}/{task.total} batch loss {task.fields[loss]:.4f}"), TimeElapsedColumn(),
                      console=Console(stderr=True)) as bar:
            ids = {task: bar.add_task(task, total=None, loss=float("nan")) for task, _ in todo}

            def show(task: str, step: int, total: int, loss: float) -> None:
                bar.update(ids[task], completed=step, total=total, loss=float(loss))

            pretrain_base_models(protocol, todo, jobs=self.jobs, progress=show)


def pretrain_with_bar(jobs: int = 1) -> _PretrainWithBar:
    """The commands' base-model maker: pretraining with a progress bar, `jobs` tasks at a time."""
    return _PretrainWithBar(jobs)
