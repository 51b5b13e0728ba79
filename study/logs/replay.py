"""`ilsa-study replay`: find (or rebuild from the MCAP log) a trial's Rerun recording."""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace

from ilsa.exceptions import ConfigError, DataError
from study.logs.mcap_log import ABORTED_PREFIX, STEP_EVENT_TEXTS, SUCCESS_TEXT, read_trial
from study.logs.rerun_log import RerunTrialRecorder
from study.paths import check_output_folder, rrd_for


def rebuild_rrd(mcap_path: Path, out: Path, warn: Callable[[str], None] | None = None) -> Path:
    """Write a Rerun recording of a trial from its MCAP log (scene, arm, actions, events), as the
    session's own: the grasp, release, phase and success events come from the log's /events, the
    arm from the logged joints. A log cut by a crash or damaged is recorded as far as it is
    readable, and `warn` is told so."""
    from ilsa.tasks import Layout, get_task
    from study.session import records_from_dicts

    log = read_trial(mcap_path, recover=True)
    if warn is not None and (log.recovered or log.summary is None):
        stopped = _aborted_event(log.events)
        if stopped is not None:  # closed at an interruption (Ctrl-C, SIGTERM, q): no footer by design
            how = f"an interrupted attempt ({stopped})"
        else:
            how = "cut or damaged" if log.recovered else "without a trial summary (an aborted attempt)"
        warn(f"warning: {mcap_path} is {how}: the recording holds its {len(log.steps)} readable steps "
             f"{'and its summary' if log.summary is not None else 'and no summary'}")
    obstacles = []
    try:
        layout = Layout.from_dict(log.metadata["layout"])
        obstacles = get_task(layout.task).obstacles(layout)
    except (KeyError, TypeError, ValueError):
        pass
    records = records_from_dicts(log.steps)
    happened = step_events(log.events, records)
    arm = _arm_points()
    try:
        rec = RerunTrialRecorder(out, log.metadata, obstacles=obstacles, link_positions=arm)
        for i, r in enumerate(records):
            rec.on_step(r, None, happened.get(i))  # the arm is drawn from the record's own joints
        stopped = _aborted_event(log.events)
        if stopped is not None:  # the attempt's recording ends with its interruption, as the session's does
            rec.event(stopped, "ERROR")
        return rec.flush(log.summary)
    except RuntimeError as e:  # the Rerun SDK reports a file it cannot create this way
        raise DataError(f"cannot write the recording {str(out)!r}: {e}") from None


def _aborted_event(events: list[tuple[float, str]]) -> str | None:
    """The "trial aborted: REASON" text of an attempt closed at an interruption (None: there is none)."""
    return next((str(text) for _, text in events if str(text).startswith(ABORTED_PREFIX)), None)


def step_events(events: list[tuple[float, str]], records: list) -> dict[int, SimpleNamespace]:
    """The grasps, releases, completed phases and the success the log's /events hold (written by
    `TrialLogger` from each step's StepEvents at the step's time, `STEP_EVENT_TEXTS`), per step
    index, as the StepEvents fields the Rerun recorder reads; events at no step's time are left out."""
    at = {round(float(r.t) * 1e9): i for i, r in enumerate(records)}
    out: dict[int, SimpleNamespace] = {}
    for t, text in events:
        text = str(text)
        if text == SUCCESS_TEXT:
            field, value = "success", True
        else:
            for field, fmt in STEP_EVENT_TEXTS:
                head, tail = fmt.split("{}")
                if text.startswith(head) and text.endswith(tail) and len(text) > len(head) + len(tail):
                    value = text[len(head):len(text) - len(tail)]
                    break
            else:
                continue
        i = at.get(round(float(t) * 1e9))
        if i is not None:
            ev = out.setdefault(i, SimpleNamespace(grasped=None, released=None, phase_done=None, success=False))
            setattr(ev, field, value)
    return out


def _arm_points() -> Callable | None:
    """The arm polyline the session draws (`study.logs.rerun_log.Gen3ArmPoints`), from a step's
    logged joints, with the base where the simulated Gen3 stands (`ilsa.sim.env.SimConfig.base_pos`:
    the logs do not record it, and no protocol moves it)."""
    try:
        from ilsa.sim.env import SimConfig
    except ImportError:  # pragma: no cover - no simulator installed: no arm
        return None
    from study.logs.rerun_log import Gen3ArmPoints

    return Gen3ArmPoints(tuple(float(x) for x in SimConfig().base_pos))


def recording_complete(rrd: Path) -> bool:
    """Whether a Rerun recording was written to its end: the SDK closes a recording with an RRD
    footer, which one cut while it was being written (a kill at the end of a trial) lacks. True
    when the installed Rerun cannot tell (no footer check in its bindings)."""
    try:
        from rerun_bindings import check_for_rrd_footer
    except ImportError:  # pragma: no cover - a Rerun without the check: trust the file
        return True
    try:
        return bool(check_for_rrd_footer(str(rrd)))
    except Exception:  # noqa: BLE001 - an unreadable file is not a complete recording
        return False


def _check_save(save: Path, src: Path | None) -> None:
    if save.suffix != ".rrd":
        raise ConfigError(f"--save {str(save)!r} must name a .rrd file")
    if save.is_dir():
        raise ConfigError(f"--save {str(save)!r} is a folder; give a .rrd file name")
    if save.parent.exists() and not save.parent.is_dir():
        raise ConfigError(f"--save {str(save)!r}: {str(save.parent)!r} is a file, not a folder")
    if src is not None and save.exists() and save.resolve() == src.resolve():
        raise ConfigError(f"--save {str(save)!r} is the recording itself; give another file name")
    if save.exists():
        raise ConfigError(f"--save {str(save)!r} exists; give a new file name (replay never overwrites)")
    study = next((d for d in save.resolve().parents if (d / "study.json").is_file()), None)
    if study is not None:
        raise ConfigError(f"--save {str(save)!r} is inside the study {str(study)!r}, whose files are its records; "
                          "save the copy elsewhere")
    check_output_folder(save, "--save")  # before the recording is rebuilt (a refused write would end it)


def check_trial_path(trial: Path) -> Path:
    """`trial` if it names an existing .mcap trial log or .rrd recording; a DataError naming it if not."""
    trial = Path(trial)
    if not trial.exists():
        raise DataError(f"no such trial file: {trial}")
    if trial.is_dir():
        raise DataError(f"{trial} is a folder; give a trial's .mcap log or .rrd recording")
    if trial.suffix not in (".mcap", ".rrd"):
        raise DataError(f"{trial} is neither a .mcap trial log nor a .rrd recording")
    return trial


def recording_for(trial: Path, save: Path | None = None, warn: Callable[[str], None] | None = None) -> Path:
    """The .rrd for `trial` (.rrd or .mcap); with `save`, a copy written there. A recording beside
    the log that was cut while written (no RRD footer) is rebuilt from the log instead; that, a
    recording rebuilt from a cut or damaged log, and a cut .rrd given itself are reported through `warn`."""
    trial = check_trial_path(trial)
    if trial.suffix == ".rrd":
        src = trial
        if warn is not None and not recording_complete(src):
            warn(f"warning: {src} is incomplete (no RRD footer: cut while it was written); "
                 f"`replay` of the trial's .mcap log rebuilds it whole")
    elif trial.suffix == ".mcap":
        src = rrd_for(trial)
        cut = src.exists() and not recording_complete(src)  # rebuilt whole from the log, never passed on cut
        if cut and warn is not None:
            warn(f"warning: {src} is incomplete (no RRD footer: cut while it was written); rebuilt from {trial}")
        if cut or not src.exists():
            if save is None:  # for the viewer: a temporary file (the viewer reads it whole at start)
                return rebuild_rrd(trial, Path(tempfile.mkdtemp(prefix="ilsa-replay-")) / (trial.stem + ".rrd"), warn)
            _check_save(save, None)
            save.parent.mkdir(parents=True, exist_ok=True)
            part = save.with_name(f".{save.name}.part")  # an interrupted rebuild leaves no half file at --save
            try:
                rebuild_rrd(trial, part, warn)
                part.replace(save)
            finally:
                part.unlink(missing_ok=True)
            return save
    if save is None:
        return src
    _check_save(save, src)
    save.parent.mkdir(parents=True, exist_ok=True)
    part = save.with_name(f".{save.name}.part")
    try:
        shutil.copyfile(src, part)
        part.replace(save)
    finally:
        part.unlink(missing_ok=True)
    return save
