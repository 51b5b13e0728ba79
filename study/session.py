"""The session runner: one participant's whole session per protocol, crash-safe and resumable.

Plan (fixed at enrolment, stored in the participant's state file):
- user study: the participant's conditions in the allocated order; under each, every task
  (`tasks.order = "condition_major"`; "task_major" swaps the loops); each condition x task is a
  *block* of `trials_per_block` trials on layouts `task.sample_layouts(block_seed, n)`, where
  `block_seed` comes from the participant's seed (or the study seed with `seeds.layouts = "shared"`);
- ablation: experiments 1..E; in each, every variant in a seeded random order, all variants of an
  experiment on the same layouts (from the study seed and the experiment number), the same
  simulated researcher noise per trial and the same seed per model update (common random numbers).

Per trial: the policy is the base model (trial 1, and always under `static`) or the checkpoint of
the last completed update; the trial streams into its MCAP log (and a Rerun recording); when it
ends the log is finished, hashed into the manifest, the audit trail gets `trial_end`, and the state
file is rewritten atomically. Under an updating condition the model is then updated on every
trajectory of the block so far (`Variant.prepare` of each trial's records, read back from the
logs) and the checkpoint written atomically; after the block's last trial only when the protocol
says so (`update_due`). After trial `questionnaire.after_trial` the Likert
items are asked.

Resume: the first trial not completed runs again, unless its log was finished and audited
(`trial_end` with its SHA-256) before the state save was lost: then it counts as completed
(`trial_recovered`). A partial log left by a kill is renamed
`trial<k>.aborted<n>.mcap` (kept, hashed, audited as `trial_aborted`); an update that did not
finish is redone from the logs; the model is the checkpoint of the last completed update. A
questionnaire keeps every answer as it is given; a resumed one asks only the items not yet answered.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from ilsa.exceptions import ConfigError, DataError, OperatorError, StudyError, TerminalHungUp
from ilsa.questionnaire import LIKERT_MAX, LIKERT_MIN, LIKERT_PROMPTS, parse_likert
from ilsa.records import Executed, StepRecord, TrialSummary
from ilsa.atomic import sha256_file, write_json_atomic
from study.audit import EventType, utc_now
from study.logs.mcap_log import QuestionnaireLogger, TrialLogger, aborted_text, read_trial
from study.manifest import add_file
from study.paths import StudyPaths, rrd_for
from study.signals import detach_from_terminal, interrupt_signals, is_hangup, tty_outputs

OPERATOR_CHOICES = ("sim", "keyboard", "gamepad")
"""`--operator` values (the CLI's names; the simulated operator's own kind is "simulated")."""


class SessionInterrupted(StudyError):
    """The session stopped before the end (operator quit, Ctrl-C); continue with --resume.

    `exit_code` is what the CLI exits with: 130 for an interruption (Ctrl-C, SIGTERM, the operator
    or coordinator quitting), 0 for a stop that was asked for (`--max-trials`), 2 for a session
    that cannot go on here (no terminal input), 1 for an input device that failed in a trial."""

    def __init__(self, message: str, exit_code: int = 130) -> None:
        super().__init__(message)
        self.exit_code = exit_code


# ------------------------------------------------------------------------------------------ plan
def _seed(*parts: int) -> int:
    return int(np.random.SeedSequence([int(p) for p in parts]).generate_state(1)[0])


def plan_blocks(protocol: Any, study_seed: int, pseed: int, order: tuple[str, ...],
                experiments: list[int] | None = None) -> list[dict]:
    """The blocks of a session (see the module docstring). Each block is a JSON-able dict.

    `experiments` (ablation only): run just these experiment numbers in this session (an ablation
    split across parallel sessions, one per experiment); None runs them all.
    """
    n = protocol.tasks.trials_per_block
    blocks: list[dict] = []
    if protocol.study.kind == "ablation":
        ab = protocol.ablation
        wanted = range(1, ab.experiments + 1) if experiments is None else experiments
        for e in wanted:
            if not 1 <= int(e) <= ab.experiments:
                raise ConfigError(f"experiment {e} is out of range; the protocol has experiments 1..{ab.experiments}")
            variants = list(order)
            if ab.interleave == "random":
                rng = np.random.default_rng(np.random.SeedSequence([pseed, 11, e]))
                variants = [variants[int(i)] for i in rng.permutation(len(variants))]
            for task_i, task in enumerate(protocol.tasks.names):
                lseed = _seed(study_seed if protocol.seeds.layouts == "shared" else pseed, 13, e, task_i)
                for v in variants:
                    cond = "static" if v == "static" else "ilsa"
                    blocks.append({**_block(cond, task, n, lseed, variant=v, experiment=e), "update_seed": _seed(lseed, 29)})
        return blocks
    pairs = [(c, t) for c in order for t in protocol.tasks.names]
    if protocol.tasks.order == "task_major":
        pairs = [(c, t) for t in protocol.tasks.names for c in order]
    for c, t in pairs:
        base = study_seed if protocol.seeds.layouts == "shared" else pseed
        lseed = _seed(base, 17, sorted(protocol.tasks.names).index(t), _cond_code(c))
        variant = protocol.model.update_variant if c == "ilsa" else ("static" if c == "static" else None)
        blocks.append(_block(c, t, n, lseed, variant=variant, experiment=None))
    return blocks


def _cond_code(c: str) -> int:
    return sum((i + 1) * ord(ch) for i, ch in enumerate(c))


def _block(cond: str, task: str, n: int, lseed: int, variant: str | None, experiment: int | None) -> dict:
    name = variant if experiment is not None else cond
    key = f"exp{experiment}/{name}/{task}" if experiment is not None else f"{cond}/{task}"
    return {"key": key, "condition": cond, "task": task, "variant": variant, "experiment": experiment,
            "dir_name": name, "layout_seed": lseed, "trials": n, "completed": [], "updates_done": 0,
            "checkpoint": None, "checkpoint_sha256": None, "questionnaire_done": False, "aborted_attempts": {}}


def initial_state(study: Any, pid: str, slot: Any, pseed: int, simulated: bool = False,
                  experiments: list[int] | None = None) -> dict:
    """A new participant's state (written by `enroll`); `experiments` see `plan_blocks`."""
    return {"participant": pid, "group": slot.group, "order": list(slot.order), "slot": slot.index,
            "seed": pseed, "simulated": simulated, "status": "enrolled", "enrolled_utc": utc_now(),
            "started_utc": None, "completed_utc": None, "operator": None,
            "blocks": plan_blocks(study.protocol, study.seed, pseed, tuple(slot.order), experiments)}


def save_state(paths: StudyPaths, state: dict) -> None:
    """Rewrite the state file atomically."""
    write_json_atomic(paths.state(state["participant"]), state)


def load_state(paths: StudyPaths, pid: str) -> dict:
    """The participant's state file, checked (`study.management.read_participant_state`): a missing,
    damaged or incomplete file is a one-line error naming it."""
    from study.management import read_participant_state

    return read_participant_state(paths, pid)


# -------------------------------------------------------------------------------- learning adapters
def protocol_train_config(protocol: Any, **override: Any) -> Any:
    """The training recipe the protocol names (`[model] train_config`), with any non-None keyword
    overriding its field of the same name (the session's updates and pretraining, and the replay
    tools that redo them, all read it here)."""
    from ilsa.training import clone_config, get_train_config

    cfg = get_train_config(protocol.model.train_config)
    changes = {k: v for k, v in override.items() if v is not None}
    return clone_config(cfg, **changes) if changes else cfg


def kinematic_data(protocol: Any, task_name: str) -> Any:
    """The pretraining trajectories of `task_name` (regenerated from the protocol's seed)."""
    from ilsa.kinematic import generate_kinematic
    from ilsa.tasks import get_task

    return generate_kinematic(get_task(task_name), n=protocol.pretrain.n_trajectories, seed=protocol.pretrain.seed)


def pretrain_base_model(protocol: Any, task: str, out: Path, progress: Callable[[int, int, float], None] | None = None) -> None:
    """Pretrain the base model of `task` per the protocol and write the checkpoint atomically."""
    from ilsa.checkpoint import save_checkpoint
    from ilsa.model import get_model_config
    from ilsa.training import pretrain

    cfg = protocol_train_config(protocol, pretrain_steps=protocol.pretrain.steps, batch_size=protocol.pretrain.batch_size)
    mcfg = get_model_config(protocol.model.config)
    model, normalizer, stats = pretrain(task, mcfg, seed=protocol.pretrain.seed,
                                        data=kinematic_data(protocol, task), train_config=cfg, progress=progress)
    save_checkpoint(out, model, mcfg, normalizer, {**stats, "protocol_model_config": protocol.model.config})


def records_from_dicts(steps: list[dict]) -> list[StepRecord]:
    """StepRecords rebuilt from `TrialLog.steps`."""
    out = []
    for d in steps:
        d = dict(d)
        d["executed"] = Executed(d["executed"])
        out.append(StepRecord(**d))
    return out


# ------------------------------------------------------------------------------------- operators
def make_operator(kind: str, pseed: int) -> Any:
    """The operator for `--operator`; the simulated participant's profile comes from `pseed`."""
    if kind not in OPERATOR_CHOICES:
        raise ConfigError(f"unknown operator {kind!r}; valid: {', '.join(OPERATOR_CHOICES)}")
    if kind == "sim":
        from ilsa.operators.simulated import ParticipantProfile, SimulatedParticipant

        rng = np.random.default_rng(np.random.SeedSequence([pseed, 19]))
        return SimulatedParticipant(ParticipantProfile.sample(rng), rng=rng)
    from ilsa.operators import OPERATORS  # type: ignore[attr-defined]

    return OPERATORS.get(kind)()


def make_robot(protocol: Any, task_name: str) -> Any:
    from ilsa.sim import MujocoRobot, SimConfig
    from ilsa.tasks import get_task

    return MujocoRobot(get_task(task_name), SimConfig(physics_dt=protocol.sim.physics_dt,
                                                      control_dt=protocol.sim.control_dt))


# ---------------------------------------------------------------------------------- questionnaires
LikertSource = Callable[[str, str], str]
"""ask(item, prompt) -> the raw answer typed by the participant."""


def ask_likert_terminal(items: list[str], ask: LikertSource, tell: Callable[[str], None],
                        on_answer: Callable[[str, int], None] | None = None) -> dict[str, int]:
    """Ask every item until a valid answer (1..7) is given; invalid answers are re-asked. Each
    valid answer goes to `on_answer(item, value)` as soon as it is given (so that it is recorded
    before the next item is asked)."""
    out: dict[str, int] = {}
    for item in items:
        while True:
            raw = ask(item, LIKERT_PROMPTS.get(item, item))
            try:
                out[item] = parse_likert(item, raw)
                break
            except ConfigError:  # the participant reads this: the range in words, not the item's key
                tell(f"{str(raw).strip()!r} is not an answer here: type a whole number from {LIKERT_MIN} (strongly "
                     f"disagree) to {LIKERT_MAX} (strongly agree), then Enter")
        if on_answer is not None:
            on_answer(item, out[item])
    return out


def _input_ask(item: str, prompt: str) -> str:
    return _terminal_input(f"{prompt} [{LIKERT_MIN} = strongly disagree .. {LIKERT_MAX} = strongly agree]: ",
                           "no terminal input for the questionnaire; resume with --resume")


def _terminal_input(text: str, no_input: str) -> str:
    """A line typed at the coordinator's or participant's prompt. End of input is Ctrl-D (a
    SessionInterrupted saying `no_input`, exit 2) or, when the newline after it cannot be written
    (EIO), the terminal hanging up (`TerminalHungUp`, its SIGHUP perhaps still on its way). An
    interrupt latched before the prompt stops the session here, not after the answer."""
    _check_interrupt()
    try:
        return input(text)
    except EOFError:
        try:
            print()  # the message goes on a line of its own, not after the prompt
        except OSError:  # EIO: the terminal hung up, not Ctrl-D
            _lost_terminal("terminal hung up")
            raise TerminalHungUp("the terminal hung up at a prompt") from None
        raise SessionInterrupted(no_input, exit_code=2) from None
    except KeyboardInterrupt:  # Ctrl-C: the same
        try:
            print()
        except OSError:
            pass
        raise


# --------------------------------------------------------------------------------------- runner
PACE_RANGE = (0.01, 1000.0)
"""`--pace` bounds: from 100 x slower than real time (a 60 s trial in under 2 hours) to 1000 x faster."""


@dataclass
class SessionOptions:
    """How `run_session` behaves (the CLI fills these)."""

    operator: str | None = None  # None: the operator the session was started with (sim for a new one)
    resume: bool = False
    rerun: bool | None = None  # None: the protocol's logging.rerun
    max_trials: int | None = None  # stop (as an interruption) after this many trials; for tests/pilots
    likert_ask: LikertSource | None = None  # None: input() at the terminal
    prompt: Callable[[str], str] | None = None  # between-trial prompt for human operators; None: input()
    quiet: bool = False
    pace: float | None = None  # simulated seconds per wall second (None: as fast as possible)
    view: str | None = None  # live view of each trial (ilsa.liveview kinds: auto, rerun, mujoco); None: none
    view_url: str | None = None  # a running Rerun viewer's address for the live view (implies view "rerun")

    def __post_init__(self) -> None:
        from ilsa.liveview import LIVE_VIEW_KINDS

        if self.view_url is not None and not self.view_url.strip():  # `--view-url "$VIEWER"`, unset
            raise ConfigError("--view-url is empty; give a running Rerun viewer's address, e.g. "
                              "rerun+http://HOST:9876/proxy, or leave --view-url out")
        if self.view_url is not None and self.view is None:
            self.view = "rerun"
        if self.view is not None and self.view not in LIVE_VIEW_KINDS:
            raise ConfigError(f"unknown live view {self.view!r} for --view; valid: {', '.join(LIVE_VIEW_KINDS)} "
                              "(leave it out for none)")
        if self.view_url is not None and self.view == "mujoco":
            raise ConfigError(f"--view-url {self.view_url!r} is a Rerun viewer's address, but --view is mujoco; "
                              "give --view rerun (or auto) with it, or leave --view-url out")
        if self.pace is not None and not PACE_RANGE[0] <= self.pace <= PACE_RANGE[1]:
            raise ConfigError(f"--pace must be within {PACE_RANGE[0]:g}..{PACE_RANGE[1]:g} (simulated seconds per "
                              f"wall second; leave it out to run as fast as possible), got {self.pace}")


class _Console:
    def __init__(self, quiet: bool) -> None:
        from rich.console import Console

        self.c = Console(stderr=True, quiet=quiet)

    def print(self, *a: Any, **k: Any) -> None:
        self.c.print(*a, **k)


SESSION_LOCK = ".session.lock"
"""In a participant's folder: held (flock) by the process running that participant's session."""


@contextlib.contextmanager
def participant_lock(paths: StudyPaths, pid: str) -> Iterator[None]:
    """Hold `pid`'s session lock, or refuse in one line while another process holds it: two
    sessions of one participant would rename each other's in-flight logs and break the resume."""
    lock = paths.participant(pid) / SESSION_LOCK
    with open(lock, "a+") as f:
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.seek(0)
            holder = f.read().strip() or "unknown"
            raise StudyError(f"the session of {pid} is already running (process {holder}); "
                             "wait for it to end or stop it, then --resume") from None
        try:
            f.seek(0)
            f.truncate()
            f.write(str(os.getpid()))
            f.flush()
            yield
        finally:
            f.seek(0)
            f.truncate()
            fcntl.flock(f.fileno(), fcntl.LOCK_UN)


def run_session(root: str | Path, pid: str, opts: SessionOptions | None = None) -> dict:
    """Run (or resume) participant `pid`'s session; returns the final state. One process at a
    time per participant (`participant_lock`)."""
    from study.management import open_study

    from study.management import enrolled_ids

    opts = opts or SessionOptions()
    study = open_study(root)
    load_state(study.paths, pid)  # an unknown participant: one line, before any lock file is made
    if pid not in enrolled_ids(study):  # a folder copied in from elsewhere: not this study's participant
        raise StudyError(f"{pid} has a folder in {study.paths.root} but the audit trail records no enrolment "
                         "of it in this study; enrol participants with `ilsa-study enroll`")
    with participant_lock(study.paths, pid):
        return _run_session(study, pid, opts)


def _run_session(study: Any, pid: str, opts: SessionOptions) -> dict:
    paths, protocol, audit = study.paths, study.protocol, study.audit
    state = load_state(paths, pid)
    con = _Console(opts.quiet)
    if state["status"] == "completed":
        raise StudyError(f"the session of {pid} is complete; nothing to " + ("resume" if opts.resume else
                                                                            "run (every trial is done)"))
    if state["status"] == "in_progress" and not opts.resume:
        raise StudyError(f"the session of {pid} was started before; continue it with --resume")
    if state["status"] == "enrolled" and opts.resume:
        raise StudyError(f"the session of {pid} has not started; run it without --resume")
    _refuse_withdrawn(study, pid)
    op_name = session_operator(state, opts)
    check_study_files(study, state)
    if opts.view is not None:  # no display and no viewer: one line now, not an aborted first trial
        from ilsa.liveview import check_live_view

        check_live_view(opts.view, opts.view_url)
    use_rerun = protocol.logging.rerun if opts.rerun is None else opts.rerun
    # An ablation is one researcher's work (paper §IV-B): however many sessions it is split into,
    # the simulated researcher is the same person, drawn from the study seed.
    operator = make_operator(op_name, study.seed if protocol.study.kind == "ablation" else state["seed"])
    ev = EventType.SESSION_RESUME if opts.resume else EventType.SESSION_START
    audit.append(ev, {"participant": pid, "operator": op_name, "pid_os": os.getpid()})
    if state["status"] == "enrolled":
        state["status"], state["started_utc"] = "in_progress", utc_now()
    state["operator"] = op_name
    save_state(paths, state)
    robots: dict[str, Any] = {}
    kinematic: dict[str, Any] = {}
    trials_run = 0
    # SIGTERM and SIGHUP (the terminal hung up: a dropped ssh connection, a closed window) behave
    # like Ctrl-C: the partial log is closed (a "trial aborted" event, no summary, no footer:
    # `TrialLogger.close_aborted`) and kept, and the session's end is recorded. A signal the
    # session was started to ignore (`nohup`: SIGHUP) stays ignored. All are latched
    # (`_interrupted`), so an interrupt that some library code catches and drops still stops the
    # session at the next control step or between trials
    global _interrupted, _interrupt_cause, _terminal_outputs, _hung_up, _raised
    _interrupted, _interrupt_cause, _hung_up, _raised = False, None, False, False
    _terminal_outputs = tty_outputs()
    main = threading.current_thread() is threading.main_thread()
    old_handlers = {sig: signal.signal(sig, _raise_interrupt) for sig in interrupt_signals()} if main else {}
    try:
        for bi, block in enumerate(state["blocks"]):
            for k in range(1, block["trials"] + 1):
                _check_interrupt()
                if k not in block["completed"] and not _adopt_finished_trial(study, state, block, k, con):
                    if opts.max_trials is not None and trials_run >= opts.max_trials:
                        raise SessionInterrupted(f"stopped after {trials_run} trial{'' if trials_run == 1 else 's'} (--max-trials); "
                                                 "continue with --resume", exit_code=0)
                    if op_name != "sim":
                        _between_trials(study, state, block, k, operator, opts, con)
                    _run_one_trial(study, state, bi, k, operator, robots, use_rerun, con, opts.pace,
                                   view=None if opts.view is None else (opts.view, opts.view_url))
                    trials_run += 1
                # the model after a block's last trial is never used again (no later trial or
                # session starts from it): that update runs only if the protocol asks for it
                if update_due(protocol, block, k):
                    _update_model(study, state, bi, k, kinematic, con)
                if (protocol.study.kind == "user_study" and k == protocol.questionnaire.after_trial
                        and not block["questionnaire_done"]):
                    if op_name != "sim":  # a withdrawal recorded during the trial: no questions asked
                        _stop_if_withdrawn(study, state)
                    _questionnaire(study, state, bi, operator, opts, con)
        _check_interrupt()
        with _interrupts_deferred():  # the state and the audit trail agree, whatever signal comes
            state["status"], state["completed_utc"] = "completed", utc_now()
            save_state(paths, state)
            audit.append(EventType.SESSION_END, {"participant": pid, "status": "completed"})
            con.print(f"[bold green]session of {pid} complete[/]")
        return state
    except KeyboardInterrupt as e:
        with _interrupts_deferred():  # the session's end is recorded whatever signal comes next
            if isinstance(e, TerminalHungUp):
                _lost_terminal("terminal hung up")
            audit.append(EventType.SESSION_END, _interrupted_end(pid))
            if _withdrawal(study, pid) is not None:  # no --resume to advise: it would be refused
                raise SessionInterrupted(f"session of {pid} interrupted; {pid} has withdrawn, so no session runs "
                                         "for them again (everything recorded is kept)") from None
            raise SessionInterrupted(f"session of {pid} interrupted; continue with "
                                     f"`ilsa-study session {paths.root} --participant {pid} --resume`") from None
    except SessionInterrupted:
        with _interrupts_deferred():
            audit.append(EventType.SESSION_END, _interrupted_end(pid))
        raise
    except OperatorError as e:  # the input device failed in a trial (a gamepad unplugged)
        with _interrupts_deferred():
            audit.append(EventType.SESSION_END, _interrupted_end(pid, f"operator failed: {e}"))
            raise SessionInterrupted(f"{e}; the trial in flight is kept as an aborted attempt; continue with "
                                     f"`ilsa-study session {paths.root} --participant {pid} --resume`",
                                     exit_code=1) from None
    finally:
        with _interrupts_deferred():
            _close_session(robots, operator)
        for sig, old in old_handlers.items():  # last: until here a signal is only latched
            signal.signal(sig, old)


def _close_session(robots: dict, operator: Any) -> None:
    """Close the session's robots and operator; a failure to close must not hide the real error."""
    for r in robots.values():
        try:
            r.close()
        except Exception:  # noqa: BLE001 - closing must not hide the real error
            pass
    try:
        operator.close()
    except Exception:  # noqa: BLE001
        pass


def _withdrawal(study: Any, pid: str) -> dict | None:
    """`pid`'s withdrawal deviation as the audit trail now holds it (`study.audit.withdrawal_of`)."""
    from study.audit import withdrawal_of

    return withdrawal_of(study.audit.events(), pid)


def _refuse_withdrawn(study: Any, pid: str) -> None:
    """No session runs for a participant who withdrew (a `withdrawal` deviation in the audit trail)."""
    w = _withdrawal(study, pid)
    if w is not None:
        raise StudyError(f"{pid} withdrew from the study (deviation {w['seq']}, {str(w['time_utc'])[:19]} UTC: "
                         f"{w['note']}); no session runs for them. Their recorded data are kept as they are; "
                         f"a withdrawal recorded by mistake is undone with `ilsa-study correction "
                         f"{study.paths.root} --event {w['seq']} --set kind=KIND --reason ...`")


def session_operator(state: dict, opts: SessionOptions) -> str:
    """The `--operator` a session runs with: the one given, else the one the session was started
    with (sim for a new session); a resume with another operator than the session's is refused."""
    started = state.get("operator") if state["status"] != "enrolled" else None
    name = opts.operator or started or "sim"
    if name not in OPERATOR_CHOICES:
        raise ConfigError(f"unknown operator {name!r}; valid: {', '.join(OPERATOR_CHOICES)}")
    if started is not None and name != started:
        raise StudyError(f"the session of {state['participant']} was started with --operator {started}, not {name}; "
                         f"resume it with --operator {started} (or leave --operator out)")
    return name


def check_study_files(study: Any, state: dict) -> None:
    """Before the first trial: protocol.toml and the base models the session's blocks run must be
    the files recorded at init (study.json's SHA-256, else the manifest's), or a one-line refusal
    naming the file (its logs would record a protocol or model the session did not use)."""
    from ilsa.conditions import get_condition
    from study.manifest import read_manifest

    paths, record = study.paths, study.record
    if sha256_file(paths.protocol) != record["protocol_sha256"]:
        raise StudyError(f"{paths.protocol} differs from the protocol the study was initialised with (its SHA-256 is "
                         "not the one in study.json); restore the study's protocol.toml before running a session")
    tasks = dict.fromkeys(b["task"] for b in state["blocks"] if get_condition(b["condition"]).uses_policy)
    base_models = record.get("base_models") if isinstance(record.get("base_models"), dict) else {}
    for task in tasks:
        path = paths.base_model(task)
        rel = paths.rel(path)
        entry = base_models.get(task)
        want = entry.get("sha256") if isinstance(entry, dict) else None
        if want is None:  # a study.json without it: the manifest's entry
            want = next((e["sha256"] for e in read_manifest(paths) if e["path"] == rel), None)
        if want is None:  # no hash to check it against
            continue
        if not path.is_file():
            raise StudyError(f"the base model {rel} is missing; restore it from a backup before running a session")
        if sha256_file(path) != want:
            raise StudyError(f"the base model {rel} differs from the one recorded at init (swapped, changed or cut); "
                             "restore it from a backup before running a session")


_interrupted = False
"""True once an interrupt (Ctrl-C, SIGTERM, SIGHUP) arrived, so it is remembered even if the
KeyboardInterrupt raised for it was caught and dropped by code the session does not own (a library's
cleanup). A plain flag, not a threading.Event: the signal handler must not take a lock the
interrupted code may hold."""

_interrupt_cause: str | None = None
"""What first interrupted the session: a signal's name (SIGINT, SIGTERM, SIGHUP) or "terminal hung
up" (the keyboard's or the prompt's input failed before the SIGHUP came), recorded as the `cause`
of its `session_end` event; None for a stop without one (the operator's `q`, a withdrawal)."""

_deferred = 0
"""While > 0 (`_interrupts_deferred`), an interrupt is recorded (latched) but not raised: where a
KeyboardInterrupt would cut short what keeps the data (a trial log being created, an aborted
trial being closed, the session's end being recorded). Python-level, not a signal mask: a process
signal is delivered to whichever thread does not block it (Rerun's and tokio's threads block
none), and Python then runs the handler in the main thread at once."""

_hung_up = False
"""True once the session's terminal hung up (`_lost_terminal`)."""

_raised = False
"""True once the handler raised KeyboardInterrupt: a later signal is only latched. The latch makes
the next control step or trial boundary raise again should some library code drop the first."""

_terminal_outputs: tuple[int, ...] = ()
"""Which of standard output and error were a terminal when the session started (`tty_outputs`)."""


def stop_latched() -> bool:
    """Whether a stop (Ctrl-C, SIGTERM, a hang-up) came as the last session run in this process
    finished and was only latched (it came in a deferred block, and the session completed): a caller running
    sessions one after another (`simulate`) starts no next one."""
    return _interrupted and not _raised


def _interrupted_end(pid: str, cause: str | None = None) -> dict:
    """The `session_end` payload of an interrupted session, with its cause: `cause`, else the
    signal or the terminal's loss that stopped it."""
    end = {"participant": pid, "status": "interrupted"}
    cause = cause or _interrupt_cause
    if cause is not None:
        end["cause"] = cause
    return end


def _check_interrupt() -> None:
    """Raise KeyboardInterrupt if an interrupt arrived since the session started (a later signal is
    then only latched, as after the handler's own raise)."""
    global _raised
    if _interrupted:
        _raised = True
        raise KeyboardInterrupt


def _raise_interrupt(signum: int, frame: Any) -> None:
    global _interrupted, _interrupt_cause, _raised
    _interrupted = True
    if _interrupt_cause is None:
        _interrupt_cause = signal.Signals(signum).name
    if is_hangup(signum):
        if _hung_up:  # the terminal already went (its input failed, or this hang-up relayed again by the
            return    # shell and by `simulate`): one stop
        _lost_terminal("SIGHUP")
    if _deferred or _raised:  # latched: `_check_interrupt` raises it where the data are safe, or
        return                # the stop already under way, whose clean-up a second one must not cut
    _raised = True
    raise KeyboardInterrupt


@contextlib.contextmanager
def _interrupts_deferred() -> Iterator[None]:
    """A block no interrupt cuts short: one arriving in it is latched (`_check_interrupt` raises it
    afterwards), not raised."""
    global _deferred
    _deferred += 1
    try:
        yield
    finally:
        _deferred -= 1


def _lost_terminal(cause: str) -> None:
    """The session's terminal hung up (`cause`: SIGHUP, or its input failing first): the stop is
    latched, and standard output and error are pointed away from the terminal (a write there fails
    with EIO), so the trial's clean-up, the audit event and the exit go on; the last message, which
    nobody can read, goes to /dev/null. A file or pipe they were redirected to is kept."""
    global _interrupted, _interrupt_cause, _hung_up
    _interrupted = _hung_up = True
    if _interrupt_cause is None:
        _interrupt_cause = cause
    detach_from_terminal(_terminal_outputs)


def _between_trials(study: Any, state: dict, block: dict, k: int, operator: Any, opts: SessionOptions,
                    con: _Console) -> None:
    """For a person: wait until the coordinator starts the trial; `d` records a deviation, `q` stops."""
    from study.audit import deviation_kind

    ask = opts.prompt or _input_prompt
    try:
        operator.close()  # give the terminal back (the keyboard operator re-enters cbreak mode per trial)
    except Exception:  # noqa: BLE001
        pass
    while True:
        _stop_if_withdrawn(study, state)  # recorded here or, while the session waited, from another terminal
        ans = ask(f"{block['key']} trial {k}/{block['trials']}: Enter = start, d = record a deviation, q = stop > ")
        ans = ans.strip().lower()
        if ans == "":
            # a withdrawal recorded from another terminal while this prompt waited: no trial starts
            _stop_if_withdrawn(study, state)
            return
        if ans == "q":
            raise SessionInterrupted(f"stopped by the coordinator before {block['key']} trial {k}; continue with --resume")
        if ans == "d":
            kind = ask("deviation kind (protocol, technical, participant, withdrawal, adverse_event, other) > ").strip()
            try:
                deviation_kind(kind or "other")
            except ConfigError as e:
                con.print(f"[red]{e}[/]")
                continue
            note = ask("note > ").strip()
            if not note:
                con.print("[red]a deviation needs a note[/]")
                continue
            study.audit.deviation(kind or "other", note, participant=state["participant"], block=block["key"], trial=k)
            con.print("deviation recorded")
            continue
        con.print(f"[red]unknown answer {ans!r}; press Enter, d or q[/]")


def _stop_if_withdrawn(study: Any, state: dict) -> None:
    pid = state["participant"]
    w = _withdrawal(study, pid)
    if w is not None:
        raise SessionInterrupted(f"{pid} withdrew from the study (deviation {w['seq']}); session stopped, "
                                 "everything recorded so far is kept", exit_code=0)


def _input_prompt(text: str) -> str:
    return _terminal_input(text, "no terminal input; resume with --resume")


def update_due(protocol: Any, block: dict, k: int) -> bool:
    """Whether the session runs a model update after trial k of `block` (not yet done): after every
    trial of an updating block, but its last when the protocol skips that one."""
    if not updates_model(block) or block["updates_done"] >= k:
        return False
    return k < block["trials"] or protocol.updates_after_last_trial()


def updates_model(block: dict) -> bool:
    """Whether a block's model is updated after its trials (ILSA and the updating ablation variants).
    A name that is not built in is a protocol's own variant, which always updates (its base does)."""
    if block["condition"] == "teleop" or block["variant"] in (None, "static"):
        return False
    from ilsa.variants import VARIANTS

    return VARIANTS.get(block["variant"]).updates if block["variant"] in VARIANTS else True


def variant_definition(protocol: Any, name: str) -> dict:
    """A protocol's own variant as recorded in its trials' logs: base, description, the design
    choices it changes and its epochs per update."""
    spec = protocol.variants[name]
    variant, epochs = block_variant(protocol, name)
    return {"base": spec.base, "description": variant.description, "changes": spec.changes(), "epochs": epochs}


def block_variant(protocol: Any, name: str) -> tuple[Any, int]:
    """The variant called `name` in a study with this protocol and its epochs per update: a
    built-in one (`ilsa.variants`) with `[finetune] epochs`, or the protocol's own
    `[variants.NAME]`, derived from its base, with its own epochs when it sets them."""
    from ilsa.variants import derive_variant, get_variant

    spec = protocol.variants.get(name)
    if spec is None:
        return get_variant(name), protocol.finetune.epochs
    epochs = spec.epochs if spec.epochs is not None else protocol.finetune.epochs
    what = [f"{k}={v}" for k, v in spec.changes().items()] + ([f"{epochs} epochs per update"] if spec.epochs else [])
    description = spec.description or f"{spec.base} with {', '.join(what) or 'nothing changed'}"
    return derive_variant(name, spec.base, description, **spec.changes()), epochs


def _trial_path(paths: StudyPaths, pid: str, block: dict, k: int) -> Path:
    return paths.trial_mcap(pid, block["dir_name"], block["task"], k, block["experiment"])


def _adopt_finished_trial(study: Any, state: dict, block: dict, k: int, con: _Console) -> bool:
    """A trial whose log was finished and audited (`trial_end` with the log's SHA-256) before the
    process died, but whose state save was lost: counted as completed (`trial_recovered` in the
    audit trail), not renamed aborted and run again. False (nothing done) in every other case."""
    pid = state["participant"]
    path = _trial_path(study.paths, pid, block, k)
    if not path.is_file():
        return False
    ends = [e["data"] for e in study.audit.events(EventType.TRIAL_END)
            if e["data"].get("participant") == pid and e["data"].get("block") == block["key"]
            and e["data"].get("trial") == k]
    if not ends or ends[-1].get("sha256") != sha256_file(path):
        return False
    with _interrupts_deferred():  # audited and counted together
        block["completed"].append(k)
        study.audit.append(EventType.TRIAL_RECOVERED, {
            "participant": pid, "block": block["key"], "trial": k, "sha256": ends[-1]["sha256"],
            "path": study.paths.rel(path), "note": "finished and audited before the session stopped; "
                                                 "its state save was lost"})
        save_state(study.paths, state)
    con.print(f"{pid} {block['key']} trial {k}: finished before the session stopped; kept, not run again")
    _check_interrupt()
    return True


def _keep_aborted(study: Any, state: dict, block: dict, k: int, con: _Console | None = None) -> None:
    """A trial log left behind by an interruption: rename to .aborted<n>, hash, audit (and, with
    `con`, say so before the trial runs again)."""
    paths = study.paths
    path = _trial_path(paths, state["participant"], block, k)
    if not path.exists():
        return
    with _interrupts_deferred():  # renamed, hashed, audited and counted together
        dst, steps = _keep_aborted_file(study, state, block, k, path)
    if con is not None:
        con.print(f"{state['participant']} {block['key']} trial {k}: the interrupted attempt is kept as "
                  f"{dst.name} ({steps} steps); the trial runs again")
    _check_interrupt()


def _keep_aborted_file(study: Any, state: dict, block: dict, k: int, path: Path) -> tuple[Path, int]:
    """`_keep_aborted`'s work on the log at `path`: its new path and the steps it kept."""
    paths = study.paths
    n = int(block["aborted_attempts"].get(str(k), 0)) + 1
    dst = path.with_name(f"trial{k}.aborted{n}.mcap")
    os.replace(path, dst)
    rrd = rrd_for(path)
    if rrd.exists():
        os.replace(rrd, rrd_for(dst))
    try:
        log = read_trial(dst, recover=True)
        steps = len(log.steps)
    except DataError:
        steps = 0
    entry = add_file(paths, dst, "trial_aborted", study.audit)
    study.audit.append(EventType.TRIAL_ABORTED, {"participant": state["participant"], "block": block["key"],
                                                 "trial": k, "path": entry["path"], "steps_kept": steps})
    block["aborted_attempts"][str(k)] = n
    save_state(paths, state)
    return dst, steps


def _policy_for(study: Any, block: dict) -> tuple[Any, str | None]:
    if block["condition"] == "teleop":
        return None, None
    from ilsa.policy import Policy

    if block["checkpoint"] and block["condition"] != "static":
        path = study.paths.root / block["checkpoint"]
    else:
        path = study.paths.base_model(block["task"])
    policy = Policy.from_checkpoint(path)
    return policy, policy.model_hash


def trial_seed_of(state: dict, bi: int, k: int) -> int:
    """The seed of trial k of block bi of a participant's `state` (the operator's noise, the trial's rng)."""
    block = state["blocks"][bi]
    if block["experiment"] is not None:
        # ablation: common random numbers. Trial k of an experiment gives the simulated researcher the
        # same noise under every variant (the layouts are shared too), so variants differ only by
        # their models; trial 1, before any update, is then the same trial for all of them.
        return _seed(block["layout_seed"], 23, k)
    return _seed(state["seed"], 23, bi, k)


def update_seed_of(state: dict, bi: int, k: int) -> int:
    """The seed of the model update after trial k of block bi of a participant's `state`.

    An ablation block planned with an "update_seed" (every one since that key came in) draws its
    updates from it: the same seed for every variant of an experiment and task (common random
    numbers, as for the trials), whatever the variants' number and order. Other blocks, and
    ablation states planned before, seed from the block's position in the session."""
    block = state["blocks"][bi]
    if block.get("update_seed") is not None:
        return _seed(block["update_seed"], k)
    return _seed(state["seed"], 29, bi, k)


def model_dir_name(block: dict) -> str:
    """The name of the directory holding a block's updated checkpoints (`StudyPaths.update_checkpoint`)."""
    return block["dir_name"] if block["experiment"] is None else f"exp{block['experiment']}-{block['dir_name']}"


def _run_one_trial(study: Any, state: dict, bi: int, k: int, operator: Any, robots: dict, use_rerun: bool,
                   con: _Console, pace: float | None = None, view: tuple[str, str | None] | None = None) -> None:
    from ilsa.tasks import get_task
    from ilsa.trial import run_trial
    from study.logs.rerun_log import RerunTrialRecorder
    from study.management import run_environment, software_version

    paths, protocol, audit = study.paths, study.protocol, study.audit
    block = state["blocks"][bi]
    pid = state["participant"]
    _keep_aborted(study, state, block, k, con)
    task = get_task(block["task"])
    layout = task.sample_layouts(block["layout_seed"], block["trials"])[k - 1]
    if block["task"] not in robots:
        robots[block["task"]] = make_robot(protocol, block["task"])
    robot = robots[block["task"]]
    policy, model_hash = _policy_for(study, block)
    meta = {"participant": pid, "group": state["group"], "condition": block["condition"], "task": block["task"],
            "trial": k, "layout": layout.to_dict(), "seed": layout.seed, "model_hash": model_hash,
            "software_version": software_version(), "variant": block["variant"], "study_kind": protocol.study.kind,
            "experiment": block["experiment"], "operator_kind": getattr(operator, "kind", state["operator"]),
            "simulated": getattr(operator, "kind", "") == "simulated", "started_utc": utc_now(),
            "protocol_sha256": study.record["protocol_sha256"], "environment": run_environment()}
    if block["variant"] in protocol.variants:  # a protocol's own variant: its definition travels with the log
        meta["variant_definition"] = variant_definition(protocol, block["variant"])
    path = _trial_path(paths, pid, block, k)
    obstacles = task.obstacles(layout)
    trial_seed = trial_seed_of(state, bi, k)
    arbiter = None
    if policy is not None:
        from ilsa.arbitration import Arbiter

        arbiter = Arbiter(None, float(robot.control_dt))  # the paper's rule with the core's defaults
    logger: TrialLogger | None = None
    recorder = None
    wall0 = time.monotonic()
    live: list[Any] = []  # the trial's live view, opened at its first step (after the robot's reset)

    def on_step(rec: StepRecord, obs: Any, events: Any) -> None:
        _check_interrupt()
        logger.on_step(rec, obs, events)
        if recorder is not None:
            recorder.on_step(rec, obs, events)
        if view is not None:
            if not live:
                from ilsa.liveview import open_live_view

                live.append(open_live_view(robot, task, layout, *view))
            live[0](rec, obs, events)
        if pace is not None:  # hold the simulation to `pace` x real time (to watch it, or to interrupt it)
            ahead = wall0 + rec.t / pace - time.monotonic()
            if ahead > 0:
                time.sleep(ahead)

    try:
        # the log is made with interrupts deferred, inside the `try` that closes it as an aborted
        # attempt: a signal as the file is created leaves a closed log, not an unreadable stub
        with _interrupts_deferred():
            logger = TrialLogger(path, meta, obstacles=obstacles, flush_interval_s=protocol.logging.flush_interval_s,
                                 compression=protocol.logging.compression)
        _check_interrupt()  # one that came meanwhile
        if use_rerun:
            recorder = RerunTrialRecorder(rrd_for(path), meta, obstacles=obstacles,
                                          link_positions=_arm_points_for(robot))
        audit.append(EventType.TRIAL_START, {"participant": pid, "block": block["key"], "trial": k,
                                             "layout_seed": layout.seed, "model_hash": model_hash,
                                             "path": paths.rel(path)})
        con.print(f"{pid} [bold]{block['key']}[/] trial {k}/{block['trials']} ...")
        result = run_trial(robot, task, layout, block["condition"], operator, policy=policy, seed=trial_seed,
                           max_time_s=protocol.tasks.timeout_s, on_step=on_step, arbiter=arbiter)
    except BaseException as e:
        if logger is None:  # the log could not be made (the file system refused): nothing to close
            raise
        with _interrupts_deferred():  # a second signal must not cut the closing short
            if isinstance(e, TerminalHungUp):  # its input went first; the SIGHUP may be on its way
                _lost_terminal("terminal hung up")
            reason = type(e).__name__
            if isinstance(e, KeyboardInterrupt) and _interrupt_cause is not None:
                reason += f" ({_interrupt_cause})"
            elif isinstance(e, OperatorError):
                reason += f" ({e})"
            logger.close_aborted(reason)
            if recorder is not None:
                recorder.event(aborted_text(reason), "ERROR")
                recorder.flush()
        raise
    finally:
        for v in live:
            try:
                v.close()
            except Exception as e:  # noqa: BLE001 - a viewer closed by hand must not cost the trial
                from rich.markup import escape

                con.print(f"[yellow]live view: {escape(str(e))}[/]", highlight=False)
    end_line = getattr(operator, "end_status_line", None)
    if end_line is not None:  # the keyboard's live status line ends before the trial's summary
        end_line()
    # a trial that ran to its end is finished, hashed, audited and counted whatever signal comes
    # meanwhile (one is latched, and raised once the trial is safe)
    if result.summary.aborted:  # the operator quit: keep the log as an aborted attempt, stop
        with _interrupts_deferred():
            logger.finish(result.summary)
            if recorder is not None:
                recorder.flush(result.summary)
            _keep_aborted(study, state, block, k)
        raise SessionInterrupted(f"the operator quit during {block['key']} trial {k}; continue with --resume")
    with _interrupts_deferred():
        logger.finish(result.summary)
        entry = add_file(paths, path, "trial", audit)
        if recorder is not None:
            recorder.flush(result.summary)
            add_file(paths, rrd_for(path), "trial_rrd", audit)
        s = result.summary
        audit.append(EventType.TRIAL_END, {"participant": pid, "block": block["key"], "trial": k,
                                           "sha256": entry["sha256"], "summary": s.to_dict()})
        block["completed"].append(k)
        save_state(paths, state)
    con.print(f"  done: {s.completion_time_s:.1f} s, success={s.success}, overrides={s.overrides}, "
              f"pauses={s.pauses}, contacts={s.contacts}")
    _check_interrupt()


def _arm_points_for(robot: Any) -> Any:
    """The arm polyline for the Rerun scene (`study.logs.rerun_log.Gen3ArmPoints`: base, joints,
    flange, TCP [m] from a pose's joint angles by the Gen3 forward kinematics); None when the robot
    has no base pose."""
    from study.logs.rerun_log import Gen3ArmPoints

    base = getattr(getattr(robot, "config", None), "base_pos", None)
    return None if base is None else Gen3ArmPoints(tuple(float(x) for x in base))


def _block_trials(study: Any, state: dict, block: dict, upto: int) -> list[Any]:
    """Trial results (records + summary + layout) of trials 1..upto, read back from the logs."""
    from ilsa.tasks import Layout

    out = []
    for j in range(1, upto + 1):
        log = read_trial(_trial_path(study.paths, state["participant"], block, j), recover=False)
        summ = TrialSummary(**{k: v for k, v in (log.summary or {}).items()
                               if k in TrialSummary.__dataclass_fields__})
        out.append(SimpleNamespace(records=records_from_dicts(log.steps), summary=summ,
                                   layout=Layout.from_dict(log.metadata["layout"])))
    return out


def _update_model(study: Any, state: dict, bi: int, k: int, kinematic: dict, con: _Console) -> None:
    """The update after trial k of block bi (on trials 1..k), written atomically."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from ilsa.checkpoint import load_checkpoint, save_checkpoint
    from ilsa.tasks import get_task
    from ilsa.training import incremental_update

    paths, protocol, audit = study.paths, study.protocol, study.audit
    block = state["blocks"][bi]
    pid = state["participant"]
    task = get_task(block["task"])
    variant, epochs = block_variant(protocol, block["variant"])
    prev = paths.root / block["checkpoint"] if block["checkpoint"] else paths.base_model(block["task"])
    ck = load_checkpoint(prev)
    if block["task"] not in kinematic:
        kinematic[block["task"]] = kinematic_data(protocol, block["task"])
    trials = _block_trials(study, state, block, k)
    new = [variant.prepare(t.records, task, t.layout) for t in trials]
    useed = update_seed_of(state, bi, k)
    with Progress(TextColumn(f"  updating ({variant.name}) after trial {k}"), BarColumn(),
                  TextColumn("{task.completed}/{task.total} steps, loss {task.fields[loss]:.4f}"),
                  TimeElapsedColumn(), console=con.c, transient=True) as bar:
        tid = bar.add_task("update", total=None, loss=float("nan"))

        def progress(step: int, total: int, loss: float) -> None:
            bar.update(tid, completed=step, total=total, loss=float(loss))

        model, stats = incremental_update(ck.model, ck.normalizer, kinematic[block["task"]], new, variant,
                                          seed=useed, epochs=epochs, progress=progress,
                                          train_config=protocol_train_config(protocol))
    out = paths.update_checkpoint(pid, model_dir_name(block), block["task"], k)
    out.parent.mkdir(parents=True, exist_ok=True)
    with _interrupts_deferred():  # the checkpoint, its manifest entry, the audit event and the state agree
        save_checkpoint(out, model, ck.config, ck.normalizer, {**ck.meta, "update": _jsonable(stats),
                                                               "after_trial": k, "block": block["key"]})
        entry = add_file(paths, out, "checkpoint", audit)
        audit.append(EventType.MODEL_UPDATE, {"participant": pid, "block": block["key"], "after_trial": k,
                                              "variant": variant.name, "from_sha256": sha256_file(prev),
                                              "sha256": entry["sha256"], "path": entry["path"],
                                              "stats": _jsonable(stats)})
        block["updates_done"] = k
        block["checkpoint"], block["checkpoint_sha256"] = entry["path"], entry["sha256"]
        save_state(paths, state)
    con.print(f"  model updated after trial {k} ({stats.get('wall_s', 0.0):.1f} s)")
    _check_interrupt()


def _questionnaire(study: Any, state: dict, bi: int, operator: Any, opts: SessionOptions, con: _Console) -> None:
    """Ask (or, for the simulated participant, answer) the block's Likert items into its
    questionnaire log. A person's answers are written and flushed one by one as they are given; a
    questionnaire interrupted part-way keeps them: its file is set aside (renamed
    `<condition>-<task>.aborted<n>.mcap.partial`, hashed into the manifest), its valid answers are
    carried into the new file with their original times, and only the other items are asked."""
    from ilsa.operators.simulated import Experience

    paths, protocol, audit = study.paths, study.protocol, study.audit
    block = state["blocks"][bi]
    pid = state["participant"]
    items = list(protocol.questionnaire.items)
    simulated = getattr(operator, "kind", "") == "simulated"
    condition = block["variant"] if block["experiment"] is not None else block["condition"]
    qpath = questionnaire_path(paths, pid, block)
    attempt = _read_attempt(qpath)
    if attempt is not None and _adopt_finished_questionnaire(study, state, block, qpath, items, attempt, con):
        return
    kept, aborted_rel = _set_aside_questionnaire(study, state, block, qpath, items, condition, simulated,
                                                 attempt[0] if attempt is not None else [])
    ql = QuestionnaireLogger(qpath, compression=protocol.logging.compression)

    def record(item: str, value: int, when: str) -> None:
        ql.answer(pid, state["group"], condition, block["task"], item, value, simulated,
                  LIKERT_PROMPTS.get(item, ""), when)

    try:
        for item in items:  # the kept answers first, in the protocol's order, as first given
            if item in kept:
                record(item, *kept[item])
        if simulated:
            trials = _block_trials(study, state, block, block["trials"])
            rng = np.random.default_rng(np.random.SeedSequence([state["seed"], 31, bi]))
            answers_all = operator.answer_likert(Experience.from_results(block["condition"], trials), rng)
            now = utc_now()
            for item in items:
                record(item, answers_all[item], now)
            answers = {i: answers_all[i] for i in items}
        else:
            try:
                operator.close()  # the terminal back to line mode for the answers
            except Exception:  # noqa: BLE001
                pass
            remaining = [i for i in items if i not in kept]
            if not remaining:
                con.print(f"[bold]Questionnaire[/] ({block['key']}): all {len(kept)} answers kept from the "
                          "interrupted questionnaire; nothing to ask")
            else:
                con.print(f"[bold]Questionnaire[/] ({block['key']}): answer 1..7")
            if kept and remaining:
                con.print(f"{len(kept)} answer{'' if len(kept) == 1 else 's'} kept from the interrupted "
                          f"questionnaire ({', '.join(i for i in items if i in kept)}); "
                          f"{len(remaining)} to go")
            new = ask_likert_terminal(remaining, opts.likert_ask or _input_ask, lambda m: con.print(f"[red]{m}[/]"),
                                      on_answer=lambda item, value: record(item, value, utc_now()))
            answers = {i: (kept[i][0] if i in kept else new[i]) for i in items}
    except BaseException:
        with _interrupts_deferred():
            ql.close_unfinished()  # the answers given so far stay in the file (no footer: cut, not finished)
        raise
    with _interrupts_deferred():  # the answers' file, its manifest entry, the audit event and the state agree
        ql.finish()
        entry = add_file(paths, qpath, "questionnaire", audit)
        data: dict[str, Any] = {"participant": pid, "block": block["key"], "answers": answers,
                                "simulated": simulated, "sha256": entry["sha256"]}
        if kept:
            data["kept_from"] = {"path": aborted_rel, "items": [i for i in items if i in kept]}
        audit.append(EventType.QUESTIONNAIRE, data)
        block["questionnaire_done"] = True
        save_state(paths, state)
    _check_interrupt()


def questionnaire_path(paths: StudyPaths, pid: str, block: dict) -> Path:
    """The questionnaire file of participant `pid`'s `block`."""
    return paths.questionnaire(pid, block["dir_name"] if block["experiment"] is None
                               else f"exp{block['experiment']}-{block['dir_name']}", block["task"])


def _read_attempt(qpath: Path) -> tuple[list[dict], bool] | None:
    """The answers in a questionnaire file left by an earlier attempt, and whether it was cut; None
    when there is no file or it cannot be read."""
    from study.logs.mcap_log import read_questionnaire_log

    if not qpath.is_file():
        return None
    try:
        return read_questionnaire_log(qpath)
    except (DataError, OSError):
        return None


def answers_kept(paths: StudyPaths, pid: str, block: dict, items: list[str]) -> int:
    """How many of `items` an unfinished questionnaire of the block already holds (0 without one):
    what a resumed session will not ask again."""
    found, _cut = _read_attempt(questionnaire_path(paths, pid, block)) or ([], False)
    return len({a["item"] for a in found if a["participant"] == pid and a["item"] in items})


def _adopt_finished_questionnaire(study: Any, state: dict, block: dict, qpath: Path, items: list[str],
                                  attempt: tuple[list[dict], bool], con: _Console) -> bool:
    """A questionnaire file (`attempt`: its answers and whether it was cut) finished and hashed into
    the manifest before the process died, but whose state save (or audit event) was lost: counted
    as done, not set aside and asked again (which would leave the manifest's entry naming a file
    that is gone). False (nothing done) otherwise."""
    from study.manifest import read_manifest

    paths, audit, pid = study.paths, study.audit, state["participant"]
    found, cut = attempt
    answers = {a["item"]: a["response"] for a in found if a["participant"] == pid}
    if cut or set(items) - set(answers):
        return False
    digest = sha256_file(qpath)
    if not any(e.get("path") == paths.rel(qpath) and e.get("sha256") == digest for e in read_manifest(paths)):
        return False
    if not any(e["data"].get("sha256") == digest for e in audit.events(EventType.QUESTIONNAIRE)):
        audit.append(EventType.QUESTIONNAIRE, {
            "participant": pid, "block": block["key"], "answers": {i: answers[i] for i in items},
            "simulated": bool(found[0]["simulated"]), "sha256": digest,
            "note": "finished before the session stopped; its audit event was lost"})
    block["questionnaire_done"] = True
    save_state(paths, state)
    con.print(f"{pid} {block['key']} questionnaire: finished before the session stopped; kept, not asked again")
    return True


def _set_aside_questionnaire(study: Any, state: dict, block: dict, qpath: Path, items: list[str], condition: str,
                             simulated: bool, found: list[dict]) -> tuple[dict[str, tuple[int, str]], str | None]:
    """An earlier, interrupted attempt's questionnaire file (`found`: its readable answers, [] when
    unreadable): renamed aside and hashed into the manifest (kept for the record). Returns its
    answers that the new attempt keeps (item -> (response, answered_utc): this participant, block
    and kind of operator, a protocol item, a valid response, the first answer per item; none for
    the simulated participant, who answers again from the same seed) and the renamed file's
    study-relative path."""
    if not qpath.exists():
        return {}, None
    n = 1
    while (dst := qpath.with_name(f"{qpath.stem}.aborted{n}.mcap.partial")).exists():
        n += 1
    os.replace(qpath, dst)
    entry = add_file(study.paths, dst, "questionnaire_aborted", study.audit)
    if simulated:
        return {}, entry["path"]
    kept: dict[str, tuple[int, str]] = {}
    for a in found:
        if (a["participant"] != state["participant"] or a["condition"] != condition or a["task"] != block["task"]
                or a["simulated"] or a["item"] not in items or a["item"] in kept):
            continue
        try:
            kept[a["item"]] = (parse_likert(a["item"], str(a["response"])), a["answered_utc"] or utc_now())
        except ConfigError:
            continue
    return kept, entry["path"]


def _jsonable(obj: Any) -> Any:
    from study.management import as_jsonable

    try:
        return json.loads(json.dumps(as_jsonable(obj), default=str))
    except (TypeError, ValueError):
        return str(obj)


def iter_blocks(state: dict) -> Iterator[dict]:
    yield from state["blocks"]


if __name__ == "__main__":  # pragma: no cover
    sys.exit("use `ilsa-study session`")
