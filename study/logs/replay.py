"""`ilsa-study replay`: find (or rebuild from the MCAP log) a trial's Rerun recording."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

from ilsa.exceptions import DataError
from study.logs.mcap_log import read_trial
from study.logs.rerun_log import RerunTrialRecorder
from study.paths import rrd_for


def rebuild_rrd(mcap_path: Path, out: Path) -> Path:
    """Write a Rerun recording of a trial from its MCAP log (scene, actions, events)."""
    from ilsa.tasks import Layout, get_task
    from study.session import records_from_dicts

    log = read_trial(mcap_path, recover=True)
    obstacles = []
    try:
        layout = Layout.from_dict(log.metadata["layout"])
        obstacles = get_task(layout.task).obstacles(layout)
    except (KeyError, TypeError, ValueError):
        pass
    rec = RerunTrialRecorder(out, log.metadata, obstacles=obstacles)
    for r in records_from_dicts(log.steps):
        rec.on_step(r)
    return rec.flush(log.summary)


def recording_for(trial: Path, save: Path | None = None) -> Path:
    """The .rrd for `trial` (.rrd or .mcap); with `save`, a copy written there."""
    trial = Path(trial)
    if not trial.exists():
        raise DataError(f"no such trial file: {trial}")
    if trial.suffix == ".rrd":
        src = trial
    elif trial.suffix == ".mcap":
        src = rrd_for(trial)
        if not src.exists():
            out = save if save is not None else Path(tempfile.mkdtemp(prefix="ilsa-replay-")) / (trial.stem + ".rrd")
            return rebuild_rrd(trial, out)
    else:
        raise DataError(f"{trial} is neither a .mcap trial log nor a .rrd recording")
    if save is None:
        return src
    save.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, save)
    return save
