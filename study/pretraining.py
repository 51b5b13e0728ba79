"""A new study's base models: pretraining one task in this process, or several tasks at once in
separate processes (`jobs`), with one progress callback for all of them.

Each pretraining runs on the recipe's own torch thread count in its own process, so a base model
pretrained beside another has the same weights as one pretrained alone (`tests/study/
test_pretraining.py` checks it). Child processes ignore Ctrl-C and a hang-up; the parent stops them
and raises `KeyboardInterrupt`, so an interrupted `init` cleans up as before; SIGTERM and SIGHUP do
the same while children run, and a child whose parent was killed outright ends itself.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import pickle
import queue as queue_mod
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path

from study.signals import start_resource_tracker_deaf_to_hangups, stops_raised_once

TaskProgress = Callable[[str, int, int, float], None]
"""progress(task, step, total_steps, loss)."""
PROGRESS_EVERY_S = 0.2
"""[s] how often a child process reports its pretraining progress."""


def _orphan_watch(parent: int) -> None:  # pragma: no cover - runs in a child process
    """End this child when its parent is gone (killed with SIGKILL, so it could not stop us)."""
    while os.getppid() == parent:
        time.sleep(0.5)
    os._exit(1)


def _child(task: str, out: str, protocol_path: str, parent: int, q) -> None:  # pragma: no cover - runs in a child process
    for sig in _PARENT_DECIDES:  # the parent decides; it terminates us on Ctrl-C or a hang-up
        signal.signal(sig, signal.SIG_IGN)
    threading.Thread(target=_orphan_watch, args=(parent,), daemon=True).start()
    last = [0.0]

    def report(step: int, total: int, loss: float) -> None:
        now = time.monotonic()
        if step == total or now - last[0] >= PROGRESS_EVERY_S:
            last[0] = now
            q.put(("progress", task, step, total, float(loss)))

    try:
        from study.protocol import load_protocol
        from study.session import pretrain_base_model

        pretrain_base_model(load_protocol(protocol_path), task, Path(out), progress=report)
    except BaseException as e:  # sent back whole, so the parent raises what the pretraining raised
        try:
            pickle.dumps(e)
        except Exception:
            e = RuntimeError(f"pretraining {task}: {type(e).__name__}: {e}")
        q.put(("error", task, e))
        raise SystemExit(1) from None
    q.put(("done", task))


_PARENT_DECIDES = tuple(s for s in (signal.SIGINT, getattr(signal, "SIGHUP", None)) if s is not None)
"""The signals a pretraining child ignores, as the terminal sends them to the whole job (Ctrl-C,
a hang-up): the parent stops the children (SIGTERM) and cleans up."""


def _start_ignoring_interrupts(p: mp.process.BaseProcess) -> None:
    """Start `p` with SIGINT and SIGHUP ignored, so a Ctrl-C or hang-up while it boots (before
    `_child` runs) cannot break its start-up; the parent's own handlers are back before it returns."""
    main = threading.current_thread() is threading.main_thread()
    old = {sig: signal.signal(sig, signal.SIG_IGN) for sig in _PARENT_DECIDES} if main else {}
    try:
        p.start()
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def pretrain_base_models(protocol_path: str | Path, todo: list[tuple[str, Path]], jobs: int = 2,
                         progress: TaskProgress | None = None) -> None:
    """Pretrain the base model of every `(task, out)` in `todo` with the protocol at
    `protocol_path`, up to `jobs` at a time; each checkpoint is written atomically to its `out`.

    With `jobs == 1` or one task, in this process. Otherwise one spawned process per task; the first
    error raised in a child is raised here once every child has stopped. Either way a SIGTERM or
    SIGHUP (unless ignored: `nohup`) arriving meanwhile is raised as `KeyboardInterrupt`.
    """
    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    with stops_raised_once():  # the children are stopped in `_in_children`'s clean-up
        if jobs == 1 or len(todo) <= 1:
            _in_process(protocol_path, todo, progress)
        else:
            _in_children(protocol_path, todo, jobs, progress)


def _in_process(protocol_path: str | Path, todo: list[tuple[str, Path]], progress: TaskProgress | None) -> None:
    from study.protocol import load_protocol
    from study.session import pretrain_base_model

    proto = load_protocol(protocol_path)
    for task, out in todo:
        cb = (lambda s, n, loss, t=task: progress(t, s, n, loss)) if progress else None
        pretrain_base_model(proto, task, Path(out), progress=cb)


def _in_children(protocol_path: str | Path, todo: list[tuple[str, Path]], jobs: int,
                 progress: TaskProgress | None) -> None:
    ctx = mp.get_context("spawn")
    start_resource_tracker_deaf_to_hangups()  # before the queue starts it (`demo`'s later pool shares it)
    q = ctx.Queue()
    pending = list(todo)
    running: dict[str, mp.process.BaseProcess] = {}
    error: BaseException | None = None
    try:
        while (pending or running) and error is None:
            while pending and len(running) < jobs:
                task, out = pending.pop(0)
                p = ctx.Process(target=_child, args=(task, str(out), str(protocol_path), os.getpid(), q), daemon=True)
                _start_ignoring_interrupts(p)
                running[task] = p
            try:
                msg = q.get(timeout=0.1)
            except queue_mod.Empty:
                msg = None
            if msg is not None and msg[0] == "progress":
                if progress is not None:
                    progress(*msg[1:])
            elif msg is not None:  # "done" or "error": that child is ending
                running.pop(msg[1]).join()
                if msg[0] == "error":
                    error = msg[2]
            for task, p in list(running.items()):  # a child that died without a word (killed, out of memory)
                if not p.is_alive() and p.exitcode != 0 and q.empty():
                    running.pop(task)
                    error = RuntimeError(f"pretraining {task} stopped with exit code {p.exitcode}")
    finally:
        for p in running.values():  # Ctrl-C or an error: stop the others
            p.terminate()
        for p in running.values():
            p.join()
        q.close()
    if error is not None:
        raise error
