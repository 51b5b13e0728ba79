"""The signals that stop a session or a run of sessions, and what a lost terminal needs.

A session (`study.session`) and a parallel run of sessions (`study.simulate`: `simulate`,
`ablation`, `demo`) stop on SIGINT (Ctrl-C), SIGTERM (`kill`, `timeout`, a service manager) and
SIGHUP (the terminal hung up: a dropped ssh connection, a closed window) alike: the trial in flight
is closed as an aborted attempt and the stop is recorded. This module holds what both need: which
signals those are, how standard output and error are taken off a terminal that hung up, and how the
process pool's helper process is kept alive through a hang-up.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Callable, Iterator


def interrupt_signals() -> list[int]:
    """The signals a session stops on as on Ctrl-C: SIGINT, SIGTERM and SIGHUP, unless SIGHUP is
    ignored (`nohup`: the session was started to outlive its terminal) or absent (Windows)."""
    sigs = [signal.SIGINT, signal.SIGTERM]
    hup = getattr(signal, "SIGHUP", None)
    if hup is not None and signal.getsignal(hup) is not signal.SIG_IGN:
        sigs.append(hup)
    return sigs


def is_hangup(signum: int) -> bool:
    return signum == getattr(signal, "SIGHUP", None)


def tty_outputs() -> tuple[int, ...]:
    """Which of standard output and error (1, 2) are a terminal now. Taken before the terminal
    hangs up: on a hung-up terminal `isatty` fails (EIO) and says no."""
    out = []
    for fd in (1, 2):
        try:
            if os.isatty(fd):
                out.append(fd)
        except OSError:
            pass
    return tuple(out)


def detach_from_terminal(fds: tuple[int, ...]) -> None:
    """Point the file descriptors `fds` (those `tty_outputs` gave before the terminal hung up) at
    /dev/null, so that a last message written to a hung-up terminal does not fail with EIO. A file
    or pipe the output was redirected to is not among them, so it keeps its last message."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
    except OSError:
        return
    try:
        for fd in fds:
            try:
                os.dup2(devnull, fd)
            except OSError:
                pass
    finally:
        os.close(devnull)


def start_resource_tracker_deaf_to_hangups() -> None:
    """Start multiprocessing's resource tracker (the helper process that a spawned pool's queues and
    locks need) with SIGHUP blocked; it already ignores SIGINT and SIGTERM. A hang-up the shell
    relays to the whole job otherwise killed it mid-run, and the pool's clean-up then printed
    KeyError tracebacks. Blocked rather than ignored here, so that a SIGHUP arriving meanwhile is
    still delivered to this process once it is unblocked. To take effect it must run before the
    process's first pool or queue starts the tracker. Only POSIX has a resource tracker."""
    if os.name != "posix":
        return
    from multiprocessing import resource_tracker

    hup = getattr(signal, "SIGHUP", None)
    if hup is None or not hasattr(signal, "pthread_sigmask"):
        resource_tracker.ensure_running()
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {hup})
    try:
        resource_tracker.ensure_running()
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


@contextlib.contextmanager
def stops_raised_once(pass_on: Callable[[int], None] | None = None) -> Iterator[None]:
    """In the block, Ctrl-C (SIGINT), SIGTERM and SIGHUP (unless ignored: `nohup`) stop this process
    alike: the first is raised as KeyboardInterrupt, a later one is not, so the clean-up it starts
    (waiting for the children to close their work) is not cut short by a second Ctrl-C.
    `pass_on(signum)` runs for each (a hang-up relayed twice, by the shell and then again, counts
    once), before the raise: a parent passes the signal on to its children there, so that a signal
    sent to the parent alone (`kill -INT`) reaches them as the terminal's Ctrl-C does. On SIGHUP
    this process's output is first taken off the dead terminal (`detach_from_terminal`) so that its
    last message does not fail. Off the main thread no handler can be installed, and the block runs
    as it is."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    outputs = tty_outputs()
    seen = {"stopping": False, "hung_up": False}

    def handler(signum: int, frame: object) -> None:
        if is_hangup(signum):
            if seen["hung_up"]:
                return
            seen["hung_up"] = True
            detach_from_terminal(outputs)
        if pass_on is not None:
            pass_on(signum)
        if not seen["stopping"]:
            seen["stopping"] = True
            raise KeyboardInterrupt

    old = {sig: signal.signal(sig, handler) for sig in interrupt_signals()}
    try:
        yield
    finally:
        for sig, previous in old.items():
            signal.signal(sig, previous)
