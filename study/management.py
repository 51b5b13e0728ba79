"""Study management: `init` (directory, allocation table, base models), `enroll`, `status`,
`verify`, deviations. The session runner lives in `study.session`.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import secrets
import shutil
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any

import numpy as np

from ilsa.exceptions import DataError, StudyError
from study import allocation as alloc
from ilsa.atomic import sha256_file, write_bytes_atomic, write_json_atomic
from study.audit import AuditLog, DeviationKind, EventType, check_text, utc_now
from study.manifest import add_file, verify_manifest
from study.paths import PARTICIPANT_ID_RE, StudyPaths, half_made_note, study_paths
from study.protocol import Protocol, load_protocol

ID_ALPHABET = "0123456789ABCDEFGHJKLMNPQRSTUVWXYZ"
"""Characters of pseudonymous IDs (no I or O, which read as 1 and 0)."""
ID_LENGTH = 6
PARTICIPANT_ID_FORM = ("P + 6 characters, each a digit 0-9 or an upper-case letter A-Z other than I and O "
                       "(e.g. P7K2M9Q)")
"""What a participant ID looks like (`PARTICIPANT_ID_RE`), as the errors say it."""
SEED_DOMAIN_PARTICIPANT = 7
"""Spawn key separating participant seeds from other seeds derived from the study seed."""


def software_version() -> str:
    """The installed ilsa-study version."""
    try:
        return importlib_metadata.version("ilsa-study")
    except importlib_metadata.PackageNotFoundError:
        return "unknown"


def run_environment() -> dict[str, str]:
    """What a trial's numbers depend on beyond the code and the seed: the versions of python,
    numpy, torch and mujoco, the CPU instruction set torch's kernels use, and the machine. The
    same seed gives the same trials only where all of these match (a physics or kernel change
    moves a trial by rounding, and the closed loop carries it on)."""
    import platform

    import mujoco
    import numpy
    import torch

    return {"python": platform.python_version(), "numpy": numpy.__version__, "torch": torch.__version__,
            "mujoco": mujoco.__version__, "cpu": str(torch.backends.cpu.get_cpu_capability()),
            "machine": platform.machine()}


@dataclass
class Study:
    """An opened study directory: its paths, protocol, study record and audit trail."""

    paths: StudyPaths
    protocol: Protocol
    record: dict
    audit: AuditLog

    @property
    def seed(self) -> int:
        return int(self.record["seed"])

    def table(self) -> list[alloc.Slot]:
        return alloc.load_table(self.paths.allocation, self.record["allocation_sha256"])


STUDY_RECORD_KEYS: dict[str, type | tuple[type, ...]] = {
    "seed": int, "allocation_sha256": str, "protocol_sha256": str, "kind": str}
"""Keys of study.json that every command reads, with their types."""


def _record_problem(record: Any) -> str | None:
    if not isinstance(record, dict):
        return f"holds {json.dumps(record)[:40]}, not a JSON object"
    return _keys_problem(record, STUDY_RECORD_KEYS, "")


def open_study(root: str | Path) -> Study:
    """Open an initialised study directory (StudyError if it is not one)."""
    paths = study_paths(root)
    try:
        record = json.loads(paths.study.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:  # ValueError: not JSON, or not UTF-8
        raise DataError(f"cannot read {paths.study}: {e}") from None
    problem = _record_problem(record)
    if problem is not None:
        raise DataError(f"{paths.study} is damaged: it {problem}; restore it from a backup (its seed and hashes "
                        "are also in audit.jsonl's study_created and allocation_generated events)")
    protocol = load_protocol(paths.protocol, new_study=False)  # valid when the study was made: it must still open
    return Study(paths, protocol, record, AuditLog(paths.audit))


@contextlib.contextmanager
def study_lock(paths: StudyPaths) -> Iterator[None]:
    """An exclusive lock on the study (enrolment draws must be serialised across processes)."""
    paths.root.mkdir(parents=True, exist_ok=True)
    with open(paths.lock, "a+b") as f:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f.fileno(), fcntl.LOCK_UN)


# ------------------------------------------------------------------------------------------- init
BaseModelMaker = Callable[[str, Path], None]
"""make(task, out_path): write a base checkpoint for `task` to `out_path` atomically. A maker with a
`make_all([(task, out_path), ...])` method is handed every task to pretrain at once instead (the
CLI's, which pretrains them in parallel processes: `study.pretraining`)."""


def init_study(root: str | Path, protocol_path: str | Path, seed: int | None = None,
               checkpoints: dict[str, Path] | None = None, base_dir: str | Path | None = None,
               make_base_model: BaseModelMaker | None = None) -> Study:
    """Create a study directory: protocol copy, allocation table (SHA-256 recorded), base models.

    Base model per task, first that applies: `checkpoints[task]`, `base_dir/<task>.pt`, else
    `make_base_model(task, path)` (pretraining; see `study.session.pretrain_base_model`).
    """
    paths = StudyPaths(Path(root))
    if paths.root.exists() and not paths.root.is_dir():
        raise StudyError(f"{root} is a file; a new study needs a new or empty directory")
    if paths.study.exists():
        raise StudyError(f"{root} already holds a study (study.json exists); choose a new directory")
    if paths.root.exists() and any(p for p in paths.root.iterdir() if p.name != ".study.lock"):
        raise StudyError(f"{root} is not empty{half_made_note(root)}; a new study needs a new or empty directory")
    protocol = load_protocol(protocol_path)
    seed = protocol.seeds.study if seed is None else int(seed)
    if seed < 0:
        raise StudyError(f"--seed must be >= 0, got {seed}")
    if base_dir is not None and Path(base_dir).exists() and not Path(base_dir).is_dir():
        raise StudyError(f"--base {base_dir} is a file; give the folder that holds <task>.pt (e.g. another study's models/base)")
    sources: dict[str, Path | None] = {}  # every base model's source checked before anything is written
    for task in protocol.tasks.names:
        src = Path(checkpoints[task]) if checkpoints and task in checkpoints else (
            Path(base_dir) / f"{task}.pt" if base_dir is not None else None)
        if src is not None and src.is_dir():
            raise StudyError(f"base checkpoint for {task}: {src} is a folder; give its .pt file")
        if src is not None and not src.is_file():
            raise StudyError(f"base checkpoint for {task} not found: {src}")
        if src is not None and _uses_policy(protocol):
            check_base_checkpoint(src, task, protocol)
        if src is None and make_base_model is None:
            raise StudyError(f"no base model for {task}: give --checkpoint-{task}, --base DIR, or let init pretrain")
        sources[task] = src
    created = not paths.root.exists()
    paths.root.mkdir(parents=True, exist_ok=True)
    try:
        return _write_new_study(paths, protocol, protocol_path, seed, sources, make_base_model)
    except BaseException:  # a failed or interrupted init leaves no half-made study to block the retry
        if created:
            shutil.rmtree(paths.root, ignore_errors=True)
        else:
            for p in paths.root.iterdir():
                if p.name != ".study.lock":
                    shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)
        raise


def _uses_policy(protocol: Protocol) -> bool:
    """Whether any trial of the protocol runs a policy (teleoperation-only studies need no model)."""
    from ilsa.conditions import get_condition

    if protocol.study.kind == "ablation":
        return True
    return any(get_condition(c).uses_policy for g in protocol.groups.values() for c in g.conditions)


def check_base_checkpoint(src: Path, task: str, protocol: Protocol) -> None:
    """Refuse, in one line, a base checkpoint the study could not run: unreadable, trained for
    another task, or of another model configuration than the protocol's `[model] config`."""
    from ilsa.checkpoint import load_checkpoint
    from ilsa.model import get_model_config

    try:
        ck = load_checkpoint(src)
    except DataError as e:
        raise StudyError(f"base checkpoint for {task} is not usable: {str(e).splitlines()[0]}") from None
    trained_for = ck.meta.get("task")
    if trained_for not in (None, task):
        raise StudyError(f"base checkpoint {src} was pretrained for {trained_for!r}, not {task!r}; "
                         f"give the {task} model")
    want = get_model_config(protocol.model.config)
    if ck.config.to_dict() != want.to_dict():
        raise StudyError(f"base checkpoint {src} has another model configuration than the protocol's "
                         f"[model] config = {protocol.model.config!r}; pretrain with it or change the protocol")


def _write_new_study(paths: StudyPaths, protocol: Any, protocol_path: str | Path, seed: int,
                     sources: dict[str, Path | None], make_base_model: BaseModelMaker | None) -> Study:
    audit = AuditLog(paths.audit)
    proto_bytes = Path(protocol_path).read_bytes()
    write_bytes_atomic(paths.protocol, proto_bytes)
    cells = protocol.allocation_cells()
    # an ablation enrols one run per experiment: its table holds at least that many slots
    slots = (protocol.allocation.slots if protocol.study.kind == "user_study"
             else max(1, protocol.allocation.slots, protocol.ablation.experiments))  # type: ignore[union-attr]
    block = protocol.allocation.block_size if protocol.study.kind == "user_study" else 1
    table = alloc.generate_table(cells, slots, block, seed)
    doc = alloc.table_to_json(table, seed, block)
    table_sha = alloc.table_sha256(doc)
    write_json_atomic(paths.allocation, doc)
    audit.append(EventType.STUDY_CREATED, {"protocol_sha256": sha256_file(paths.protocol), "seed": seed,
                                           "kind": protocol.study.kind, "protocol_version": protocol.study.version,
                                           "software_version": software_version(),
                                           "protocol_source": Path(protocol_path).name})
    audit.append(EventType.ALLOCATION_GENERATED, {"sha256": table_sha, "slots": len(table), "block_size": block,
                                                  "seed": seed, "cells": [[g, list(o)] for g, o in cells]})
    add_file(paths, paths.protocol, "protocol", audit)
    add_file(paths, paths.allocation, "allocation", audit)
    base: dict[str, dict] = {}
    for task in protocol.tasks.names:
        paths.base_model(task).parent.mkdir(parents=True, exist_ok=True)
    todo = [(task, paths.base_model(task)) for task in protocol.tasks.names if sources[task] is None]
    if todo:  # every task to pretrain at once: a maker with make_all runs them in parallel (study.pretraining)
        assert make_base_model is not None  # checked by init_study
        make_all = getattr(make_base_model, "make_all", None)
        if make_all is not None:
            make_all(todo)
        else:
            for task, out in todo:
                make_base_model(task, out)
        missing = [task for task, out in todo if not out.is_file()]
        if missing:
            raise StudyError(f"pretraining wrote no base model for {', '.join(missing)}")
    for task in protocol.tasks.names:
        out = paths.base_model(task)
        src = sources[task]
        if src is not None:
            write_bytes_atomic(out, src.read_bytes())
            how = f"copied from {src.name}"
        else:
            how = "pretrained"
        sha = sha256_file(out)
        base[task] = {"path": paths.rel(out), "sha256": sha, "how": how}
        audit.append(EventType.BASE_MODEL, {"task": task, **base[task]})
        add_file(paths, out, "base_model", audit)
    record = {"protocol_sha256": sha256_file(paths.protocol), "seed": seed, "kind": protocol.study.kind,
              "allocation_sha256": table_sha, "created_utc": utc_now(), "software_version": software_version(),
              "base_models": base, "name": protocol.study.name}
    write_json_atomic(paths.study, record)
    return Study(paths, protocol, record, audit)


# ----------------------------------------------------------------------------------------- enroll
def participant_seed(study_seed: int, index: int) -> int:
    """The seed of the participant enrolled `index`-th (0-based): independent of names and jobs."""
    return int(np.random.SeedSequence([study_seed, SEED_DOMAIN_PARTICIPANT, index]).generate_state(1)[0])


def new_participant_id(rng: np.random.Generator | None = None) -> str:
    """A random pseudonymous ID "P" + 6 characters (never derived from a name).

    `rng`: a seeded generator for reproducible simulated studies; None uses the OS's entropy.
    """
    if rng is None:
        return "P" + "".join(secrets.choice(ID_ALPHABET) for _ in range(ID_LENGTH))
    return "P" + "".join(ID_ALPHABET[int(i)] for i in rng.integers(0, len(ID_ALPHABET), ID_LENGTH))


def enrolled_ids(study: Study) -> list[str]:
    """The IDs the trail's enrolments name, in order; an enrolment naming none (a damaged event) is
    a one-line DataError (every command that asks who is enrolled would otherwise crash)."""
    ids = []
    for e in study.audit.events(EventType.ENROLMENT):
        pid = e["data"].get("participant")
        if not isinstance(pid, str):
            raise DataError(f"{study.paths.audit}: event {e['seq']} (enrolment) names no participant ID "
                            f"(participant {pid!r}; a damaged event); run `ilsa-study verify`")
        ids.append(pid)
    return ids


def enroll(root: str | Path, staff: str, consent_form_version: str | None = None,
           participant_id: str | None = None, id_rng: np.random.Generator | None = None,
           simulated: bool = False, experiments: list[int] | None = None) -> dict:
    """Enrol one participant: new ID, consent event, next allocation slot, session plan.

    Returns the participant's initial state (see `study.session.initial_state`).
    """
    from study.session import initial_state, save_state

    if not staff.strip():
        raise StudyError("enrolment needs the staff member's initials (--staff)")
    if consent_form_version is not None and not consent_form_version.strip():
        raise StudyError("--consent-form is empty; give the consent form's version, or leave it out for the protocol's")
    check_text(staff, "--staff")  # every text of the enrolment's events checked before the first is written
    check_text(consent_form_version, "--consent-form")
    check_text(participant_id, "--id")
    study = open_study(root)
    if study.protocol.study.kind == "ablation" and experiments is None:  # it would run experiment 1 again
        raise StudyError(f"{root} is an ablation: `ilsa-study ablation` enrols its runs, one per experiment "
                         f"(an interrupted one is finished with `ilsa-study simulate {root} --participants 0`); "
                         "for more experiments make a new ablation")
    with study_lock(study.paths):
        ids = enrolled_ids(study)
        if participant_id is not None:
            check_participant_id(participant_id)
            if participant_id in ids or study.paths.participant(participant_id).exists():
                raise StudyError(f"{participant_id} is already enrolled; an ID is never enrolled twice")
            pid = participant_id
        else:
            for _ in range(1000):
                pid = new_participant_id(id_rng)
                if pid not in ids and not study.paths.participant(pid).exists():
                    break
            else:  # pragma: no cover - 34^6 IDs
                raise StudyError("could not draw a fresh participant ID")
        table = study.table()
        draws = study.audit.events(EventType.ALLOCATION_DRAW)
        slot = alloc.next_slot(table, len(draws))
        holder = _slot_holder(study.paths, slot.index)
        if holder is not None:
            raise StudyError(f"allocation slot {slot.index} is already held by {holder} (its state file), although the "
                             f"audit trail records only {len(draws)} allocation draws: the trail has lost events; "
                             "restore audit.jsonl from a backup (`ilsa-study verify`)")
        form = consent_form_version or study.protocol.study.consent_form_version
        pseed = participant_seed(study.seed, slot.index)
        enrolment = {"participant": pid, "index": slot.index, "simulated": simulated}
        if experiments is not None:
            enrolment["experiments"] = [int(e) for e in experiments]
        study.audit.append(EventType.ENROLMENT, enrolment)
        study.audit.append(EventType.CONSENT, {"participant": pid, "form_version": form, "staff": staff,
                                               "time_utc": utc_now()})
        study.audit.append(EventType.ALLOCATION_DRAW, {"participant": pid, **slot.to_dict(),
                                                       "table_sha256": study.record["allocation_sha256"]})
        state = initial_state(study, pid, slot, pseed, simulated=simulated, experiments=experiments)
        save_state(study.paths, state)
    return state


def _slot_holder(paths: StudyPaths, index: int) -> str | None:
    """The participant whose state file holds allocation slot `index` (None: none does)."""
    root = paths.participants
    for d in sorted(root.iterdir()) if root.is_dir() else []:
        try:
            state = json.loads(paths.state(d.name).read_text(encoding="utf-8")) if PARTICIPANT_ID_RE.match(d.name) else None
        except (OSError, ValueError):  # no or a damaged state file: `status` and `verify` report it
            continue
        if isinstance(state, dict) and state.get("slot") == index:
            return d.name
    return None


# ----------------------------------------------------------------------------------------- status
STATE_KEYS: dict[str, type | tuple[type, ...]] = {
    "participant": str, "group": str, "order": list, "seed": int, "status": str, "blocks": list}
"""Keys every participant state file must have (what `status` and the session runner read), with their types."""
BLOCK_KEYS: dict[str, type | tuple[type, ...]] = {
    "key": str, "condition": str, "task": str, "dir_name": str, "layout_seed": int, "trials": int,
    "completed": list, "updates_done": int, "questionnaire_done": bool, "aborted_attempts": dict,
    "variant": (str, type(None)), "experiment": (int, type(None)), "checkpoint": (str, type(None))}
"""Keys every block of a state file must have, with their types."""
STATE_STATUSES = ("enrolled", "in_progress", "completed")


def _keys_problem(d: dict, keys: dict[str, type | tuple[type, ...]], where: str) -> str | None:
    """The first key of `keys` that `d` lacks or holds with another type (a bool is no int)."""
    for key, kind in keys.items():
        if key not in d:
            return f"{where}has no {key!r} key"
        if not isinstance(d[key], kind) or (kind is int and isinstance(d[key], bool)):
            return f"{where}has a {key!r} of type {type(d[key]).__name__}"
    return None


def _state_problem(state: Any, pid: str) -> str | None:
    """What is wrong with a parsed state file's content (None when it is usable)."""
    if not isinstance(state, dict):
        return f"holds a JSON {type(state).__name__}, not an object"
    if (problem := _keys_problem(state, STATE_KEYS, "")) is not None:
        return problem
    if state["participant"] != pid:
        return f"belongs to participant {state['participant']!r}, not {pid!r}"
    if state["status"] not in STATE_STATUSES:
        return f"has status {state['status']!r}; allowed: {', '.join(STATE_STATUSES)}"
    for i, block in enumerate(state["blocks"]):
        if not isinstance(block, dict):
            return f"block {i} is not an object"
        if (problem := _keys_problem(block, BLOCK_KEYS, f"block {i} ")) is not None:
            return problem
        us = block.get("update_seed")
        if us is not None and (not isinstance(us, int) or isinstance(us, bool)):
            return f"block {i} has an 'update_seed' of type {type(us).__name__}"
        if us is not None and us < 0:
            return f"block {i} has a negative 'update_seed' ({us}); seeds are >= 0"
        if not all(isinstance(k, int) and not isinstance(k, bool) for k in block["completed"]):
            return f"block {i} has a 'completed' list that is not trial numbers"
        if block["trials"] < 1:  # the session took the block for done and skipped its trials
            return f"block {i} has {block['trials']} 'trials'; a block has at least 1"
        if not all(1 <= k <= block["trials"] for k in block["completed"]):
            return f"block {i} has a 'completed' list with trial numbers outside 1..{block['trials']}"
    return None


def check_participant_id(pid: str) -> None:
    """A one-line StudyError unless `pid` has the form of a participant ID (`PARTICIPANT_ID_FORM`)."""
    if not PARTICIPANT_ID_RE.match(pid):
        raise StudyError(f"participant ID {pid!r} is not of the form {PARTICIPANT_ID_FORM}")


def read_participant_state(paths: StudyPaths, pid: str, enrolled: bool | None = None, rebuild: bool = True) -> dict:
    """Participant `pid`'s state file, checked; a one-line StudyError/DataError naming the file if it
    is missing, unreadable, not JSON or lacks a key the session needs.

    `enrolled`: whether the audit trail records the participant's enrolment (None: read it here), so
    a missing file of an enrolled participant is told apart from an unknown participant.
    `rebuild`: a missing file whose enrolment was cut by a crash before it was written (no session
    began) is rebuilt (`_rebuild_unstarted_state`); `verify` only reports it.
    """
    check_participant_id(pid)  # a mistyped ID (an O for a 0) told what is allowed
    p = paths.state(pid)
    if not p.exists():
        if enrolled is None:
            try:
                enrolled = pid in [e["data"].get("participant") for e in AuditLog(paths.audit).events(EventType.ENROLMENT)]
            except (DataError, AttributeError, KeyError, TypeError):
                enrolled = False
        if enrolled:
            rebuilt = _rebuild_unstarted_state(paths, pid, write=rebuild)
            if rebuilt is not None and rebuild:
                return rebuilt
            if rebuilt is not None:
                raise DataError(f"{p} is missing: the enrolment of {pid} was cut by a crash before its state file "
                                "was written (no session began); `ilsa-study status` rebuilds it")
            raise DataError(f"{p} is missing, although the audit trail records the enrolment of "
                            f"{pid}; restore the state file from a backup (its session cannot run without it)")
        raise StudyError(f"unknown participant {pid!r} (no {p.relative_to(paths.root)}); enrol with `ilsa-study enroll`")
    try:
        state = json.loads(p.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DataError(f"{p} is damaged (not JSON: {e})") from None
    except OSError as e:
        raise DataError(f"{p} cannot be read ({e.strerror or e})") from None
    problem = _state_problem(state, pid)
    if problem is not None:
        raise DataError(f"{p} is damaged: {'its' if problem.startswith('block') else 'it'} {problem}")
    return state


def _rebuild_unstarted_state(paths: StudyPaths, pid: str, write: bool = True) -> dict | None:
    """The state file of a participant whose enrolment was cut by a crash after its audit events
    and before its state file: rebuilt, exactly as `enroll` would have written it, from the
    allocation draw and the study seed (the plan is deterministic), saved (with `write`) and
    returned. Only while the trail holds the whole enrolment and no session event of the
    participant (a session's progress lives in the state file alone); otherwise None."""
    from study.allocation import Slot
    from study.session import initial_state, save_state

    study = open_study(paths.root)
    with study_lock(paths):
        if paths.state(pid).exists():  # an enrolment still running has just written it
            return read_participant_state(paths, pid, enrolled=True)
        mine = [e for e in study.audit.events() if (e.get("data") or {}).get("participant") == pid]
        kinds = {e["type"] for e in mine}
        if not {EventType.ENROLMENT.value, EventType.CONSENT.value, EventType.ALLOCATION_DRAW.value} <= kinds:
            return None
        if kinds & {EventType.SESSION_START.value, EventType.SESSION_RESUME.value, EventType.TRIAL_START.value}:
            return None
        enrolment = next(e["data"] for e in mine if e["type"] == EventType.ENROLMENT.value)
        draw = next(e["data"] for e in mine if e["type"] == EventType.ALLOCATION_DRAW.value)
        slot = Slot(int(draw["index"]), int(draw["block"]), str(draw["group"]), tuple(draw["order"]))
        state = initial_state(study, pid, slot, participant_seed(study.seed, slot.index),
                              simulated=bool(enrolment.get("simulated", False)), experiments=enrolment.get("experiments"))
        if not write:
            return state
        save_state(paths, state)
        study.audit.deviation(DeviationKind.TECHNICAL, "state file rebuilt: the enrolment was cut by a crash "
                              "after its audit events, before its state file", participant=pid)
    return state


@dataclass
class ParticipantRecord:
    """One enrolled participant as `status` and `verify` see it: the state, or why it cannot be read."""

    participant: str
    state: dict | None
    problem: str | None


def participant_records(study: Study) -> list[ParticipantRecord]:
    """Every enrolled participant, in enrolment order; a missing or damaged state file is reported
    in its record (`problem`) instead of stopping the others."""
    out = []
    for pid in dict.fromkeys(enrolled_ids(study)):
        try:
            out.append(ParticipantRecord(pid, read_participant_state(study.paths, pid, enrolled=True), None))
        except (DataError, StudyError) as e:
            out.append(ParticipantRecord(pid, None, str(e)))
    return out


def participant_states(study: Study, problems: list[str] | None = None) -> list[dict]:
    """Every readable participant's session state, in enrolment order.

    A participant whose state file is missing or damaged is left out (so the others can still be
    seen and run): its one-line problem is appended to `problems`, or, when no list is given,
    printed to stderr as a warning.
    """
    import sys

    states = []
    for rec in participant_records(study):
        if rec.state is not None:
            states.append(rec.state)
        elif problems is not None:
            problems.append(rec.problem or f"{rec.participant}: state unreadable")
        else:
            print(f"warning: {rec.participant} left out: {rec.problem}", file=sys.stderr)
    return states


def next_step(state: dict, protocol: Protocol, paths: StudyPaths | None = None) -> str:
    """What a resumed session of `state` does first, in the session runner's order (see
    `study.session.run_session`): a trial, a model update left unfinished, or a questionnaire
    (with `paths`, also how many of its answers an interrupted attempt already holds)."""
    from study.session import answers_kept, update_due

    if state.get("status") == "completed":
        return "-"
    for block in state["blocks"]:
        for k in range(1, block["trials"] + 1):
            if k not in block["completed"]:
                return f"{block['key']} trial {k}"
            if update_due(protocol, block, k):
                return f"{block['key']} model update after trial {k}"
            if (protocol.study.kind == "user_study" and k == protocol.questionnaire.after_trial
                    and not block["questionnaire_done"]):
                items = list(protocol.questionnaire.items)
                n = answers_kept(paths, state["participant"], block, items) if paths is not None else 0
                return f"{block['key']} questionnaire" + (f" ({n} of {len(items)} answered)" if n else "")
    return "-"


def progress_of(state: dict) -> tuple[int, int]:
    """(completed trials, planned trials) of a participant."""
    done = sum(len(b["completed"]) for b in state["blocks"])
    total = sum(b["trials"] for b in state["blocks"])
    return done, total


# ----------------------------------------------------------------------------------------- verify
@dataclass
class VerifyReport:
    files_checked: int
    audit_events: int
    problems: list[str]
    notes: list[str] = field(default_factory=list)  # what could not be checked (not problems)

    @property
    def ok(self) -> bool:
        return not self.problems


def verify_study(root: str | Path) -> VerifyReport:
    """Check the audit chain, every manifest hash, the allocation table and the protocol copy."""
    study = open_study(root)
    problems = list(study.audit.verify())
    events = study.audit.events() if not problems else []
    n, mp = verify_manifest(study.paths, events if events else None)
    problems += mp
    try:
        alloc.load_table(study.paths.allocation, study.record["allocation_sha256"])
    except DataError as e:
        problems.append(str(e))
    if sha256_file(study.paths.protocol) != study.record["protocol_sha256"]:
        problems.append("protocol.toml does not match the SHA-256 recorded in study.json")
    made = [e["data"] for e in events if e["type"] == EventType.STUDY_CREATED.value]
    for key in ("seed", "protocol_sha256", "kind"):
        if made and key in made[0] and made[0][key] != study.record.get(key):
            problems.append(f"study.json's {key} {study.record.get(key)!r} differs from the audit trail's "
                            f"{made[0][key]!r} (study_created)")
    created = [e for e in events if e["type"] == EventType.ALLOCATION_GENERATED.value]
    if created and created[0]["data"]["sha256"] != study.record["allocation_sha256"]:
        problems.append("study.json's allocation SHA-256 differs from the audit trail's")
    problems += _state_file_problems(study, events)
    notes = [] if study.audit.head_path.exists() else [
        f"{study.paths.audit.name} has no {study.audit.head_path.name} (a study made before it was kept): events cut "
        "from the end of the trail cannot be detected; the next recorded event writes it"]
    return VerifyReport(n, len(study.audit.events()) if not study.audit.verify() else 0, problems, notes)


def _state_file_problems(study: Study, events: list[dict]) -> list[str]:
    """Every enrolled participant's state file must exist and be readable (`read_participant_state`).
    With a broken audit chain (`events` empty) the state files present on disk are checked instead."""
    if events:
        ids = list(dict.fromkeys(e["data"].get("participant") for e in events
                                 if e["type"] == EventType.ENROLMENT.value and isinstance(e.get("data"), dict)))
        enrolled = True
    else:
        root = study.paths.participants
        ids = sorted(d.name for d in root.iterdir() if PARTICIPANT_ID_RE.match(d.name)) if root.is_dir() else []
        enrolled = None
    problems = []
    root = study.paths.participants
    if events and root.is_dir():  # a participant folder no enrolment accounts for (copied in from elsewhere?)
        problems += [f"participants/{d.name}: a participant folder without an enrolment in the audit trail"
                     for d in sorted(root.iterdir()) if d.is_dir() and d.name not in ids]
    for pid in ids:
        if not isinstance(pid, str) or not PARTICIPANT_ID_RE.match(pid):
            problems.append(f"{study.paths.audit.name}: an enrolment names participant {pid!r}, not an ID")
            continue
        try:
            read_participant_state(study.paths, pid, enrolled=enrolled, rebuild=False)
        except (DataError, StudyError) as e:
            problems.append(str(e))
    return problems


def record_deviation(root: str | Path, participant: str | None, note: str, kind: str = "other",
                     staff: str | None = None) -> dict:
    """A typed deviation event (any time, from any terminal: appends are locked)."""
    if staff is not None and not staff.strip():
        raise StudyError("--staff is empty; give the staff member's initials, or leave it out")
    study = open_study(root)
    if participant is not None and participant not in enrolled_ids(study):
        raise StudyError(f"unknown participant {participant!r}; enrolled: {', '.join(enrolled_ids(study)) or '(none)'}")
    return study.audit.deviation(kind, note, participant=participant, staff=staff)


def copy_file_atomic(src: Path, dst: Path) -> None:
    """Copy `src` to `dst` atomically (used for checkpoints)."""
    tmp = dst.with_name(f".{dst.name}.copy.tmp")
    shutil.copyfile(src, tmp)
    from ilsa.atomic import replace_atomic

    replace_atomic(tmp, dst)


def as_jsonable(obj: Any) -> Any:
    """Numpy scalars/arrays -> Python (for audit payloads)."""
    if isinstance(obj, dict):
        return {str(k): as_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [as_jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return obj
