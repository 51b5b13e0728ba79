"""Study commands: init, enroll, session, deviation, status, audit, verify, replay, simulate, correction.

Each parses its options and hands off to `study.management`, `study.session`, `study.simulate`,
`study.audit` or `study.logs.replay`.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Annotated, Optional

import typer

from ilsa.exceptions import ConfigError, StudyError
from study.cli import app, interrupted, nonempty_path


@app.command()
def init(
    directory: Annotated[Path, typer.Argument(parser=nonempty_path, help="new study directory")],
    protocol: Annotated[Path, typer.Option(parser=nonempty_path, help="protocol TOML (protocols/user_study.toml, protocols/ablation.toml)")],
    seed: Annotated[Optional[int], typer.Option(help="study seed (default: the protocol's seeds.study)")] = None,
    checkpoint_cereal: Annotated[Optional[Path], typer.Option(parser=nonempty_path, help="reuse this base checkpoint for the cereal task")] = None,
    checkpoint_pill: Annotated[Optional[Path], typer.Option(parser=nonempty_path, help="reuse this base checkpoint for the pill task")] = None,
    base: Annotated[Optional[Path], typer.Option(parser=nonempty_path, help="reuse base checkpoints DIR/<task>.pt (e.g. another study's models/base)")] = None,
    jobs: Annotated[int, typer.Option(help="tasks pretrained in parallel processes (the same models as one at a time)", min=1)] = 2,
) -> None:
    """Create a study directory: protocol copy, seeded allocation table (SHA-256 recorded), base models."""
    from study.commands.progress import pretrain_with_bar
    from study.management import init_study
    from study.protocol import load_protocol

    proto = load_protocol(protocol)
    checkpoints = {k: v for k, v in (("cereal", checkpoint_cereal), ("pill", checkpoint_pill)) if v is not None}
    for task in checkpoints:
        if task not in proto.tasks.names:
            raise ConfigError(f"--checkpoint-{task} given, but the protocol's tasks are {', '.join(proto.tasks.names)}")
    try:
        study = init_study(directory, protocol, seed=seed, checkpoints=checkpoints, base_dir=base,
                           make_base_model=pretrain_with_bar(jobs))
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM; Typer would turn it into a silent exit 130
        raise interrupted(f"init of {directory} stopped; nothing of it was kept, run init again") from None
    typer.echo(f"study initialised at {directory} (seed {study.seed}, allocation sha256 "
               f"{study.record['allocation_sha256'][:12]}...)")


@app.command()
def enroll(
    directory: Annotated[Path, typer.Argument(parser=nonempty_path, help="study directory")],
    staff: Annotated[str, typer.Option(help="initials of the staff member taking consent")] = "NA",
    consent_form: Annotated[Optional[str], typer.Option(help="consent form version (default: the protocol's)")] = None,
    participant_id: Annotated[Optional[str], typer.Option("--id", help="use this pre-assigned pseudonymous ID (P + 6 characters)")] = None,
    identity: Annotated[Optional[str], typer.Option(help="store a name for the ID in the owner-only identity file (never logged)")] = None,
) -> None:
    """Enrol a participant: a random pseudonymous ID, consent event, the next allocation drawn in order.

    The new ID is the last line of standard output.
    """
    from study.audit import EventType
    from study.identity import store_identity
    from study.management import enroll as do_enroll
    from study.management import open_study

    from study.audit import check_text

    check_text(identity, "--identity")  # before the enrolment is recorded
    if identity is not None and not identity.strip():
        raise ConfigError("--identity is empty; give the participant's name, or leave it out")
    state = do_enroll(directory, staff=staff, consent_form_version=consent_form, participant_id=participant_id)
    pid = state["participant"]
    if identity is not None:
        study = open_study(directory)
        store_identity(study.paths, pid, identity)
        study.audit.append(EventType.IDENTITY_STORED, {"participant": pid})
    typer.echo(f"group {state['group']}, order {' -> '.join(state['order'])}")
    typer.echo(pid)


@app.command()
def session(
    directory: Annotated[Path, typer.Argument(parser=nonempty_path, help="study directory")],
    participant: Annotated[str, typer.Option(help="participant ID (from `enroll`)")],
    operator: Annotated[Optional[str], typer.Option(help="sim, keyboard or gamepad (default: sim; with --resume, the operator the session was started with)")] = None,
    resume: Annotated[bool, typer.Option("--resume", help="continue at the first trial not completed")] = False,
    rerun: Annotated[Optional[bool], typer.Option("--rerun/--no-rerun", help="write Rerun recordings (default: protocol)")] = None,
    max_trials: Annotated[Optional[int], typer.Option(help="stop after this many trials (pilots; resume later)")] = None,
    pace: Annotated[Optional[float], typer.Option(help="simulated operator: hold the simulation to this many x real time (watch it live)")] = None,
    view: Annotated[Optional[str], typer.Option(help="show each trial live: auto, rerun or mujoco (the MuJoCo viewer needs a display; default: no live view)")] = None,
    view_url: Annotated[Optional[str], typer.Option(help="a running Rerun viewer to stream the live view to, e.g. rerun+http://HOST:9876/proxy (implies --view rerun)")] = None,
) -> None:
    """Run a participant's whole session per protocol (or continue it with --resume).

    A participant at the keyboard or gamepad watches the simulated robot in a live view: the MuJoCo
    viewer on this machine's display (--view mujoco), or a Rerun viewer, started with `rerun` on
    the participant's screen (--view-url)."""
    from study.session import OPERATOR_CHOICES, SessionOptions, run_session

    if operator is not None and operator not in OPERATOR_CHOICES:
        raise ConfigError(f"unknown operator {operator!r}; valid: {', '.join(OPERATOR_CHOICES)}")
    if max_trials is not None and max_trials < 1:
        raise ConfigError(f"--max-trials must be >= 1, got {max_trials}")
    from study.session import SessionInterrupted

    try:
        run_session(directory, participant, SessionOptions(operator=operator, resume=resume, rerun=rerun,
                                                           max_trials=max_trials, pace=pace, view=view,
                                                           view_url=view_url))
    except SessionInterrupted as e:  # exit 0 for a stop asked for (--max-trials), 130 for Ctrl-C
        if e.exit_code == 0:
            typer.echo(str(e))
            return
        if e.exit_code == 130:
            raise interrupted(str(e)) from None
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(e.exit_code) from None


@app.command()
def deviation(
    directory: Annotated[Path, typer.Argument(parser=nonempty_path, help="study directory")],
    note: Annotated[str, typer.Option(help="what happened")],
    participant: Annotated[Optional[str], typer.Option(help="participant ID, if it concerns one")] = None,
    kind: Annotated[str, typer.Option(help="protocol, technical, participant, withdrawal, adverse_event, other")] = "other",
    staff: Annotated[Optional[str], typer.Option(help="initials of the staff member")] = None,
) -> None:
    """Record a typed protocol deviation with a note (any time, also while a session runs)."""
    from study.management import record_deviation

    ev = record_deviation(directory, participant, note, kind=kind, staff=staff)
    typer.echo(f"deviation recorded (audit event {ev['seq']})")


@app.command()
def status(directory: Annotated[Path, typer.Argument(parser=nonempty_path, help="study directory")]) -> None:
    """Participants, groups, condition orders and progress."""
    from rich.console import Console
    from rich.table import Table

    from ilsa.exceptions import IlsaError
    from study.management import next_step, open_study, participant_records, progress_of

    from study.audit import withdrawal_of

    study = open_study(directory)
    records = participant_records(study)
    trail = study.audit.events()
    table = Table(title=f"{study.protocol.study.name} ({study.paths.root})")
    for col in ("participant", "group", "order", "status", "trials", "next"):
        table.add_column(col)
    for rec in records:
        s = rec.state
        if s is None:  # a missing or damaged state file: shown, and the others still listed
            table.add_row(rec.participant, "?", "?", "[red]state missing[/]" if " is missing, " in (rec.problem or "")
                          else "[red]damaged[/]", "?", "-")
            continue
        done, total = progress_of(s)
        try:
            nxt = next_step(s, study.protocol, study.paths)
        except IlsaError as e:  # e.g. a block variant this software does not know
            nxt = f"? ({str(e).splitlines()[0]})"
        shown = s["status"]
        w = withdrawal_of(trail, s["participant"])
        if w is not None:  # no session runs for them any more
            shown, nxt = f"withdrawn (event {w['seq']})", "-"
        table.add_row(s["participant"], s["group"], " -> ".join(map(str, s["order"]))
                      if study.protocol.study.kind == "user_study" else f"{len(s['order'])} variants",
                      shown, f"{done}/{total}", nxt)
    Console().print(table)
    for rec in records:
        if rec.problem is not None:
            typer.echo(f"{rec.participant}: {rec.problem}")
    if study.protocol.study.kind == "user_study":
        slots = len(study.table())
        typer.echo(f"{len(records)} enrolled, {slots - len(records)} allocation slots left")
    else:  # an ablation enrols its experiments itself, all at its start: no slots to fill
        planned = study.protocol.ablation.experiments  # type: ignore[union-attr]
        typer.echo(f"{len(records)} of {planned} experiment(s) enrolled (an ablation enrols them itself)")


AUDIT_SHOWN_KEYS = ("kind", "note", "reason", "operator", "block", "trial", "status", "after_trial", "task", "staff",
                    "corrects_seq")
"""Data keys `audit` shows in its summary column, in this order (the rest is in audit.jsonl)."""


@app.command()
def audit(
    directory: Annotated[Path, typer.Argument(parser=nonempty_path, help="study directory")],
    participant: Annotated[Optional[str], typer.Option(help="only this participant's events")] = None,
    type_: Annotated[Optional[str], typer.Option("--type", help="only events of this type, e.g. deviation, correction")] = None,
    last: Annotated[Optional[int], typer.Option(help="only the last N of the events selected", min=1)] = None,
) -> None:
    """The audit trail, readable; it reads audit.jsonl and changes nothing.

    One line per event: seq, time, type, participant and a summary (deviations, corrections,
    sessions, trials, updates...)."""
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    from study.audit import EventType
    from study.management import enrolled_ids, open_study

    if type_ is not None and type_ not in {t.value for t in EventType}:
        raise ConfigError(f"--type {type_!r} is not an event type; valid: {', '.join(t.value for t in EventType)}")
    study = open_study(directory)
    if participant is not None and participant not in enrolled_ids(study):
        raise ConfigError(f"--participant {participant!r} is not enrolled in {directory}")
    trail = study.audit.events()
    events = [e for e in study.audit.events(type_) if participant is None or participant in _concerns(e, trail)]
    if last is not None:
        events = events[-last:]
    table = Table(title=f"audit trail of {study.paths.root} ({len(events)} event{'' if len(events) == 1 else 's'})")
    for col in ("seq", "time (UTC)", "type", "participant", "summary"):
        table.add_column(col, overflow="fold")
    for e in events:
        data = e.get("data") or {}
        summary = "; ".join(f"{k}={data[k]}" for k in AUDIT_SHOWN_KEYS if data.get(k) not in (None, ""))
        if e["type"] == EventType.CORRECTION.value:
            summary += f"; changes={data.get('changes')}"
        kept = data.get("kept_from")
        if e["type"] == EventType.QUESTIONNAIRE.value and isinstance(kept, dict):
            summary += f"; kept {len(kept.get('items') or [])} answer(s) from {kept.get('path')}"
        shown = summary.encode("unicode_escape").decode("ascii") if any(ord(c) < 32 for c in summary) else summary
        table.add_row(str(e["seq"]), str(e.get("time_utc", ""))[:19], e["type"], ", ".join(_concerns(e, trail)) or "-",
                      escape(shown[:300] + ("..." if len(shown) > 300 else "")))
    Console().print(table)


def _concerns(event: dict, trail: list[dict]) -> list[str]:
    """The participants an audit event concerns: its own `participant`; for a correction, which
    carries none, the participant of the event it corrects and any it sets instead."""
    data = event.get("data") if isinstance(event.get("data"), dict) else {}
    found = [data.get("participant")]
    if event.get("type") == "correction":
        seq = data.get("corrects_seq")
        if isinstance(seq, int) and 0 <= seq < len(trail) and isinstance(trail[seq].get("data"), dict):
            found.append(trail[seq]["data"].get("participant"))
        changes = data.get("changes")
        if isinstance(changes, dict):
            found.append(changes.get("participant"))
    return list(dict.fromkeys(str(p) for p in found if p not in (None, "")))  # str first: a damaged event's list


@app.command()
def verify(directory: Annotated[Path, typer.Argument(parser=nonempty_path, help="study directory")]) -> None:
    """Check the audit chain and every manifest hash; exit code 1 on any problem."""
    from study.management import verify_study

    rep = verify_study(directory)
    if rep.ok:
        typer.echo(f"ok: audit chain of {rep.audit_events} events intact, {rep.files_checked} files match the manifest")
    for p in rep.problems:
        typer.echo(f"FAIL {p}")
    for note in rep.notes:
        typer.echo(f"note: {note}")
    if not rep.ok:
        typer.echo(f"{len(rep.problems)} problem(s)")
        raise typer.Exit(1)


@app.command()
def replay(
    trial: Annotated[Path, typer.Argument(parser=nonempty_path, help="a trial's .mcap or .rrd")],
    save: Annotated[Optional[Path], typer.Option(parser=nonempty_path, help="write the recording here instead of opening the viewer")] = None,
) -> None:
    """Open a trial's Rerun recording in the viewer, or save it (rebuilt from the MCAP if needed)."""
    from study.logs.replay import check_trial_path, recording_for

    check_trial_path(trial)  # a wrong path is named before what the viewer lacks
    exe = None
    if save is None:  # the viewer's needs checked before any recording is rebuilt
        exe = shutil.which("rerun")
        if exe is None:
            raise StudyError("the rerun viewer is not on PATH; use --save FILE.rrd and open it elsewhere")
        if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            raise StudyError("no display to open the Rerun viewer on (DISPLAY and WAYLAND_DISPLAY unset); "
                             "use --save FILE.rrd and open it elsewhere")
    rrd = recording_for(trial, save, warn=lambda text: typer.echo(text, err=True))
    if save is not None:
        typer.echo(f"saved {rrd}")
        return
    sys.exit(subprocess.call([exe, str(rrd)]))


@app.command()
def simulate(
    directory: Annotated[Path, typer.Argument(parser=nonempty_path, help="study directory (initialised with `init`)")],
    participants: Annotated[int, typer.Option(help="number of simulated participants to enrol and run; 0: only finish the unfinished sessions of simulated participants (after a kill or Ctrl-C)")],
    jobs: Annotated[int, typer.Option(help="sessions run in parallel processes", min=1)] = 1,
    rerun: Annotated[Optional[bool], typer.Option("--rerun/--no-rerun", help="write Rerun recordings (default: protocol)")] = None,
) -> None:
    """A whole simulated study: enrolment and sessions of simulated participants, in parallel."""
    from study.simulate import simulate_study

    from study.session import SessionInterrupted

    if participants < 0:
        raise ConfigError(f"--participants must be >= 0 (0: finish the unfinished sessions only), got {participants}")
    try:
        ids = simulate_study(directory, participants, jobs=jobs, rerun=rerun)
    except SessionInterrupted as e:
        if e.exit_code == 130:
            raise interrupted(str(e)) from None
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(e.exit_code) from None
    typer.echo(f"simulated {len(ids)} participants")
    for pid in ids:
        typer.echo(pid)


@app.command()
def correction(
    directory: Annotated[Path, typer.Argument(parser=nonempty_path, help="study directory")],
    event: Annotated[int, typer.Option(help="seq number of the audit event to correct")],
    reason: Annotated[str, typer.Option(help="why the event is corrected")],
    set_: Annotated[list[str], typer.Option("--set", help="KEY=VALUE: the corrected value (repeatable)")],
    staff: Annotated[Optional[str], typer.Option(help="initials of the staff member")] = None,
) -> None:
    """Correct an audit event: a new `correction` event pointing at the old one (never a rewrite)."""
    from study.audit import check_correctable, deviation_kind
    from study.management import enrolled_ids, open_study

    if not reason.strip():
        raise ConfigError("a correction needs a non-empty --reason")
    if staff is not None and not staff.strip():  # as `deviation` refuses it
        raise ConfigError("--staff is empty; give the staff member's initials, or leave it out")
    study = open_study(directory)
    audit = study.audit
    events = audit.events()
    if not 0 <= event < len(events):
        raise ConfigError(f"no audit event {event}; valid: 0..{len(events) - 1}")
    check_correctable(events[event])
    data = events[event].get("data")
    data = data if isinstance(data, dict) else {}
    allowed = ", ".join(sorted(data)) or "(none: the event has no data)"
    changes = {}
    for item in set_:
        if "=" not in item:
            raise ConfigError(f"--set {item!r} is not KEY=VALUE")
        k, v = item.split("=", 1)
        k = k.strip()
        if not k:
            raise ConfigError(f"--set {item!r} has an empty KEY; allowed keys of event {event} "
                              f"({events[event].get('type')}): {allowed}")
        if not _has_key(data, k):
            raise ConfigError(f"--set {item!r}: event {event} ({events[event].get('type')}) has no key {k!r}; "
                              f"allowed: {allowed} (a nested key as KEY.SUBKEY)")
        if k in changes:
            raise ConfigError(f"--set {k}=... is given twice; give each key once")
        value = _typed_like(_get_key(data, k), v, item)
        if k == "kind" and events[event].get("type") == "deviation":
            value = deviation_kind(str(value)).value
        if k == "participant" and value not in enrolled_ids(study):
            raise ConfigError(f"--set {item!r}: {value!r} is not an enrolled participant")
        if k == "group" and study.protocol.study.kind == "user_study" and value not in study.protocol.groups:
            raise ConfigError(f"--set {item!r}: {value!r} is not a group of the protocol; valid: {', '.join(study.protocol.groups)}")
        changes[k] = value
    ev = audit.correction(event, reason, changes, staff=staff)
    typer.echo(f"correction recorded (audit event {ev['seq']} corrects {event})")


def _get_key(data: dict, key: str):
    """The value at a dotted key of `data` (present: `_has_key`)."""
    for part in key.split("."):
        data = data[part]
    return data


def _typed_like(old, text: str, item: str):
    """`text` as the type of the value it corrects (a number stays a number), or a one-line error."""
    if isinstance(old, bool):
        if text.strip().lower() not in ("true", "false"):
            raise ConfigError(f"--set {item!r}: the value corrected is true/false; give true or false")
        return text.strip().lower() == "true"
    for kind, name in ((int, "an integer"), (float, "a number")):
        if isinstance(old, kind):
            try:
                value = kind(text)
            except ValueError:
                raise ConfigError(f"--set {item!r}: the value corrected is {name} ({old!r}); got {text!r}") from None
            if not math.isfinite(value):  # nan/inf would be written to the trail as NaN/Infinity, which is no JSON
                raise ConfigError(f"--set {item!r}: the value corrected is {name} ({old!r}); give a finite one, "
                                  f"got {text!r}")
            return value
    if isinstance(old, (dict, list)):
        raise ConfigError(f"--set {item!r}: the value corrected is a {type(old).__name__}; correct its keys as KEY.SUBKEY")
    return text


def _has_key(data: dict, key: str) -> bool:
    """Whether the `--set` KEY names a value of an audit event's data: a top-level key, or a dotted
    path into nested objects (`summary.success` of a trial_end event)."""
    if key in data:
        return True
    node: object = data
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return False
        node = node[part]
    return True
