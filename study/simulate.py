"""`ilsa-study simulate`: a whole simulated study — enrolment, then every session with a simulated
participant, sessions in parallel processes.

Enrolment runs first, in order, in this process (IDs from a generator seeded by the study seed
and the enrolment index); each session's randomness comes from the participant's seed only
(`study.management.participant_seed`), so the data do not depend on `jobs`.
"""

from __future__ import annotations

import functools
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

import numpy as np

from ilsa.exceptions import ConfigError
from study.audit import EventType, withdrawal_of
from study.management import enroll, enrolled_ids, open_study, participant_states
from study.session import SessionInterrupted
from study.signals import (detach_from_terminal, interrupt_signals, is_hangup, start_resource_tracker_deaf_to_hangups,
                           stops_raised_once, tty_outputs)

SIM_STAFF = "SIM"
"""Staff initials recorded for simulated enrolments."""
SEED_DOMAIN_IDS = 37


_stopped_here = False
"""Set in a process once a session run there was stopped (or a stop came as it completed, or while
it waited for one): the process starts no further session. A pool's worker may hold a session
handed to it in advance, which `cancel_futures` cannot cancel; it is refused instead of run to its
end."""

_in_session = False
"""True in a pool worker while `_run_one` runs; between sessions the worker is idle."""


def _worker_start(stopped_idle_exit_s: float = 2.0) -> None:  # pragma: no cover - runs in a pool worker
    """A pool worker's first step: a stop signal (the terminal's Ctrl-C or hang-up, a SIGTERM the
    parent passes on) that finds the worker idle between sessions is noted, not raised. Raised
    there, it killed the worker with a KeyboardInterrupt traceback, and the pool, taking the dead
    worker for a broken pool, then terminated the workers still closing their sessions' trials.
    Within a session the session's own handlers take over (`study.session.run_session`). A thread
    ends the worker where nothing else would (`_watch`)."""
    outputs = tty_outputs()
    for sig in interrupt_signals():
        signal.signal(sig, functools.partial(_worker_signal, outputs))
    threading.Thread(target=_watch, args=(os.getppid(), stopped_idle_exit_s), daemon=True,
                     name="worker-watch").start()


WATCH_POLL_S = 0.1
"""[s] how often a pool worker checks on itself (`_watch`)."""


def _watch(parent: int, stopped_idle_exit_s: float) -> None:  # pragma: no cover - runs in a pool worker
    """End this pool worker where nothing else would:

    - its parent is gone (killed with SIGKILL, or out of memory, so it could not stop the
      sessions): a session under way is stopped as by SIGTERM (its trial closed as an aborted
      attempt, its end recorded), then the worker exits. Before, an orphaned worker ran its session
      to the end and then waited forever for the next one;
    - it saw a stop and has sat idle for `stopped_idle_exit_s` (it would refuse any further
      session): normally the pool's shut-down ends it first, but a pool that took itself for broken
      (a worker killed) terminates its workers and then waits for them, and a worker waiting for its
      next session on the queue's lock, which the killed one may hold, would never end."""
    idle_stopped_since = None
    while os.getppid() == parent:
        time.sleep(WATCH_POLL_S)
        if _stopped_here and not _in_session:
            idle_stopped_since = idle_stopped_since or time.monotonic()
            if time.monotonic() - idle_stopped_since >= stopped_idle_exit_s:
                os._exit(1)
        else:
            idle_stopped_since = None
    if _in_session:
        os.kill(os.getpid(), signal.SIGTERM)
        while _in_session:
            time.sleep(WATCH_POLL_S)
    os._exit(1)


def _worker_signal(outputs: tuple[int, ...], signum: int, frame: object) -> None:
    global _stopped_here
    _stopped_here = True
    if is_hangup(signum):
        detach_from_terminal(outputs)
    if _in_session:  # before the session's handlers are in place, or after they are gone
        raise KeyboardInterrupt


def _run_one(root: str, pid: str, resume: bool, rerun: bool | None) -> bool:
    """Run one simulated session to its end; True if a stop signal came as it finished (it was
    kept and completed: no other session should start)."""
    global _stopped_here, _in_session
    import torch

    from study.session import SessionOptions, run_session, stop_latched

    _in_session = True  # first: a stop from here on is raised, or seen by the check below
    try:
        if _stopped_here:
            raise SessionInterrupted(f"session of {pid} not started: a stop came before it")
        torch.set_num_threads(1)
        run_session(root, pid, SessionOptions(operator="sim", resume=resume, rerun=rerun, quiet=True))
    except BaseException:
        _stopped_here = True
        raise
    finally:
        _in_session = False
    if stop_latched():  # not `_stopped_here or stop_latched()`: a signal handled in that call sets the flag
        _stopped_here = True
    return _stopped_here


def simulate_study(root: str | Path, participants: int, jobs: int = 1, rerun: bool | None = None) -> list[str]:
    """Enrol `participants` simulated participants and run their sessions; returns their IDs.

    Participants already enrolled and unfinished (e.g. after a killed `simulate`) are resumed too;
    `participants=0` only finishes those. An interruption stops every session (none queued starts)
    and raises one `SessionInterrupted` naming all that did not finish.
    """
    study = open_study(root)
    before = len(enrolled_ids(study))
    left = len(study.table()) - len(study.audit.events(EventType.ALLOCATION_DRAW))
    if participants > left:  # checked before anyone is enrolled
        raise ConfigError(f"--participants {participants}: only {left} allocation slots are left in {root}; "
                          "enrol fewer (--participants 0 finishes the unfinished sessions)")
    new_ids = []
    for i in range(participants):
        rng = np.random.default_rng(np.random.SeedSequence([study.seed, SEED_DOMAIN_IDS, before + i]))
        new_ids.append(enroll(root, staff=SIM_STAFF, id_rng=rng, simulated=True)["participant"])
    trail = study.audit.events()
    states = participant_states(open_study(root))
    unfinished = [s for s in states
                  if s["status"] != "completed" and (s["participant"] in new_ids or s.get("simulated"))]
    withdrawn = [s["participant"] for s in unfinished if withdrawal_of(trail, s["participant"]) is not None]
    if withdrawn:  # no session runs for one who withdrew
        print(f"left out (withdrawn): {', '.join(withdrawn)}", file=sys.stderr)
    people = [s["participant"] for s in states if s["status"] == "in_progress" and not s.get("simulated")
              and s["participant"] not in new_ids and withdrawal_of(trail, s["participant"]) is None]
    if people:  # enrolled with `enroll`: a coordinator's session, which `simulate` never takes over
        print(f"left out (not enrolled by simulate; finish with `ilsa-study session {root} --participant ID "
              f"--resume`): {', '.join(people)}", file=sys.stderr)
    todo = [(s["participant"], s["status"] == "in_progress") for s in unfinished if s["participant"] not in withdrawn]
    resumed = [pid for pid, _ in todo if pid not in new_ids]
    if resumed:
        print(f"finishing the unfinished sessions of: {', '.join(resumed)}", file=sys.stderr)
    run_sessions(root, todo, jobs, rerun)
    return new_ids


UPDATE_COST_S, TRIAL_COST_S = 8.0, 2.0
"""[s] rough wall time of one model update and one simulated trial with the default model
(docs/benchmarks.md), to start the longest sessions first."""


def session_costs(root: str | Path, pids: list[str]) -> dict[str, float]:
    """The rough wall time [s] of what is left of each participant's session: its trials and model
    updates (`study.session.update_due`)."""
    from study.session import load_state, update_due

    study = open_study(root)
    costs = {}
    for pid in pids:
        cost = 0.0
        for block in load_state(study.paths, pid)["blocks"]:
            cost += TRIAL_COST_S * (block["trials"] - len(block["completed"]))
            cost += UPDATE_COST_S * sum(update_due(study.protocol, block, k) for k in range(1, block["trials"] + 1))
        costs[pid] = cost
    return costs


def run_sessions(root: str | Path, todo: list[tuple[str, bool]], jobs: int = 1, rerun: bool | None = None) -> None:
    """Run the simulated sessions `todo` = [(participant, resume)], `jobs` processes at a time.

    In parallel the sessions with the most left to do (trials and model updates) start first, so
    that no long session starts last while the other workers sit idle (longest processing time
    first); each session's data depend on its own seed only, so the order changes no result."""
    if jobs < 1:
        raise ConfigError(f"--jobs must be >= 1, got {jobs}")
    if jobs > 1 and len(todo) > jobs:
        cost = session_costs(root, [pid for pid, _ in todo])
        todo = sorted(todo, key=lambda item: -cost[item[0]])  # stable: ties keep the enrolment order
    global _stopped_here
    _stopped_here = False  # sessions run in this process (jobs 1); each pool worker starts afresh
    stopped: list[str] = []
    if jobs == 1 or len(todo) <= 1:
        for i, (pid, resume) in enumerate(todo):
            try:
                stop = _run_one(str(root), pid, resume, rerun)
            except (SessionInterrupted, KeyboardInterrupt):
                stopped += [p for p, _ in todo[i:]]  # this one and every one not started
                break
            if stop:  # a signal came as this one completed: none of the rest starts
                stopped += [p for p, _ in todo[i + 1:]]
                break
    else:
        ctx = mp.get_context("spawn")
        ex: ProcessPoolExecutor | None = None
        futures: dict[str, Future] = {}
        # installed before the first session process exists: a stop signal at any moment is passed
        # on (a Ctrl-C or hang-up from the terminal reaches them too: they stop once all the same)
        with stops_raised_once(pass_on=_pass_on_to_sessions):
            try:
                start_resource_tracker_deaf_to_hangups()
                ex = ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_worker_start)
                for pid, resume in todo:
                    futures[pid] = ex.submit(_run_one, str(root), pid, resume, rerun)
                by_future = {f: pid for pid, f in futures.items()}
                for f in as_completed(by_future):  # a stop in any session is seen as it ends
                    pid = by_future[f]
                    try:
                        stop = f.result()
                    except (SessionInterrupted, BrokenProcessPool):
                        stopped.append(pid)
                        stop = True
                    if stop:  # a session stopped, or a signal came as it completed: the others stop too
                        _pass_on_to_sessions(signal.SIGTERM)  # they may not have had it (`kill` of one of them)
                        raise KeyboardInterrupt from None
            except KeyboardInterrupt:  # Ctrl-C (the workers got it too): running sessions end, queued ones never start
                if ex is not None:
                    ex.shutdown(wait=True, cancel_futures=True)
                stopped += [pid for pid, _ in todo if pid not in stopped and (
                    pid not in futures or futures[pid].cancelled() or futures[pid].exception() is not None)]
            finally:
                if ex is not None:
                    ex.shutdown(wait=True, cancel_futures=True)
    if stopped:
        raise SessionInterrupted(f"{len(stopped)} of {len(todo)} sessions did not finish "
                                 f"({', '.join(sorted(set(stopped)))}); finish them with "
                                 f"`ilsa-study simulate {root} --participants 0 --jobs {jobs}`")


def _pass_on_to_sessions(signum: int) -> None:
    """A stop signal (SIGINT, SIGTERM, SIGHUP) to the process running sessions in parallel
    (`simulate`, `ablation`, `demo` with --jobs > 1), passed on to the session processes: each
    closes its trial and stops as on Ctrl-C, recording the signal as its cause; one that came from
    the terminal too stops a session once (`study.session`), and an idle worker only notes it
    (`_worker_start`). `study.signals.stops_raised_once` then stops this process once. Without it a
    SIGTERM or SIGHUP killed the parent at once and its session processes were left
    behind, never ending."""
    for p in mp.active_children():
        try:
            os.kill(p.pid, signum)
        except OSError:  # it ended meanwhile
            pass

