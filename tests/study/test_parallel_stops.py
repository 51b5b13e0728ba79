"""Stopping sessions that run in parallel (`simulate`, `ablation`, `demo` with --jobs > 1): a pool
worker idle between sessions notes a stop instead of dying of it, and the parent stops once however
many times Ctrl-C is pressed, so its clean-up (waiting for the sessions to close their trials) and
its last message are not cut short."""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

import pytest

from ilsa.exceptions import DataError
from study import simulate as sim
from study.signals import stops_raised_once
from tests.study.test_pretraining import all_gone
from tests.study.test_session_hangup import _events, parallel_simulate_under_way

STOPS = [signal.SIGINT, signal.SIGTERM, signal.SIGHUP]


def _assert_both_sessions_stopped(d, kids: list[int], cause: str) -> None:
    """The run's processes are gone, both sessions under way recorded an interrupted end with
    `cause`, and every trial log kept is closed."""
    assert all_gone(kids, within_s=30), "session processes outlived the run"
    ends = [e["data"] for e in _events(d) if e["type"] == "session_end"]
    assert len(ends) == 2 and all(e == {**e, "status": "interrupted", "cause": cause} for e in ends), ends
    _assert_every_log_closed(d)


def _assert_every_log_closed(d) -> None:
    """Every trial log kept in study `d` is closed: finished, or aborted with the stop."""
    from study.logs.mcap_log import iter_trial_logs, read_trial

    for p in iter_trial_logs(d):
        try:
            log = read_trial(p, recover=True)
        except DataError as e:  # the stop came as the file was made: no step was in it yet
            assert "before its first complete chunk" in str(e)
            continue
        assert log.summary is not None or log.aborted, p


def _worker_ignores(pid: int, sig: int) -> bool:
    """Whether /proc says process `pid` has a handler (or SIG_IGN) for `sig`, not the default."""
    with open(f"/proc/{pid}/status") as f:
        fields = dict(line.split(":\t", 1) for line in f.read().splitlines() if ":\t" in line)
    mask = int(fields["SigCgt"], 16) | int(fields["SigIgn"], 16)
    return bool(mask >> (sig - 1) & 1)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("sig", STOPS, ids=lambda s: signal.Signals(s).name)
def test_an_idle_pool_worker_notes_a_stop_and_refuses_its_next_session(tmp_path, capfd, sig):
    if signal.getsignal(sig) is signal.SIG_IGN:  # under `nohup`: the worker ignores SIGHUP as it should
        pytest.skip(f"{signal.Signals(sig).name} is ignored in this process")
    # Before, a Ctrl-C that found a worker idle (its sessions done, the others still closing theirs)
    # killed it with a KeyboardInterrupt traceback, and the pool then took itself for broken and
    # terminated the workers still closing their sessions' trials
    ex = ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("spawn"), initializer=sim._worker_start,
                             initargs=(60.0,))  # it would end itself after a minute idle (tested below)
    try:
        worker = ex.submit(os.getpid).result(timeout=60)
        assert _worker_ignores(worker, sig)  # the initializer ran: the signal cannot kill it
        os.kill(worker, sig)
        time.sleep(0.5)
        assert ex.submit(os.getpid).result(timeout=30) == worker  # the same worker, alive; the pool is not broken
        with pytest.raises(sim.SessionInterrupted, match="session of PXXXXXX not started: a stop came before it"):
            ex.submit(sim._run_one, str(tmp_path), "PXXXXXX", False, None).result(timeout=30)
    except BrokenProcessPool as e:  # pragma: no cover - the failure this test is for
        pytest.fail(f"the idle worker died of {signal.Signals(sig).name}: {e}")
    finally:
        ex.shutdown(wait=True)
    assert "Traceback" not in capfd.readouterr().err


@pytest.mark.timeout(120)
def test_a_pool_broken_by_a_killed_worker_ends_its_idle_workers_and_shuts_down(capfd):
    # A worker killed with SIGKILL (the out-of-memory killer) breaks the pool, which then terminates
    # the other workers (SIGTERM) and waits for them. An idle one only notes the stop, and waits on
    # the queue's lock, which the killed one held as it waited for the next session on the queue's
    # pipe: it ends itself once it has sat idle after a stop
    ex = ProcessPoolExecutor(max_workers=2, mp_context=mp.get_context("spawn"), initializer=sim._worker_start,
                             initargs=(0.5,))
    done = threading.Event()
    try:
        [f.result(timeout=60) for f in [ex.submit(time.sleep, 0.5), ex.submit(time.sleep, 0.5)]]
        workers = [p.pid for p in ex._processes.values()]
        assert len(workers) == 2
        time.sleep(0.5)  # both wait for work: one reads the pipe, holding the lock the other waits on
        reader = [w for w in workers if "pipe" in Path(f"/proc/{w}/wchan").read_text()]
        os.kill((reader or workers)[0], signal.SIGKILL)
        t0 = time.monotonic()
        while not ex._broken and time.monotonic() - t0 < 30:  # the pool saw it and terminated the rest
            time.sleep(0.05)
        assert ex._broken
    finally:
        threading.Thread(target=lambda: (ex.shutdown(wait=True), done.set()), daemon=True).start()
    assert done.wait(30), "the pool's shut-down hung on its idle worker"
    assert all_gone(workers, within_s=10)


def test_a_stop_raises_once_in_the_block_and_every_signal_is_passed_on():
    passed = []
    with pytest.raises(KeyboardInterrupt):
        with stops_raised_once(pass_on=passed.append):
            try:
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(1)  # the handler runs here
                pytest.fail("the first Ctrl-C was not raised")
            except KeyboardInterrupt:
                # the clean-up: a second Ctrl-C and a SIGTERM are passed on, not raised
                os.kill(os.getpid(), signal.SIGINT)
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(0.2)
                raise
    assert passed == [signal.SIGINT, signal.SIGINT, signal.SIGTERM]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored after the block


@pytest.mark.timeout(300)
def test_ctrl_c_pressed_again_while_a_parallel_simulate_stops_still_ends_with_how_to_go_on(tmp_path):
    # An impatient coordinator presses Ctrl-C three times: the terminal sends each to the whole job.
    # Before, the second cut the parent's wait for its sessions short, and the line saying how to
    # finish them was lost
    d, proc, kids = parallel_simulate_under_way(tmp_path, participants=3)
    for _ in range(3):
        os.killpg(proc.pid, signal.SIGINT)
        time.sleep(0.05)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "Traceback" not in err, err
    last = err.strip().splitlines()[-1]
    assert last.startswith("interrupted: 3 of 3 sessions did not finish") and "--participants 0" in last, err
    _assert_both_sessions_stopped(d, kids, "SIGINT")


@pytest.mark.timeout(300)
def test_sessions_whose_parallel_simulate_was_killed_stop_and_their_workers_end(tmp_path):
    # `kill -9` (or the out-of-memory killer) on the parent leaves it no time to stop anything.
    # Before, its pool workers ran their sessions to the end and then waited forever for the next
    d, proc, kids = parallel_simulate_under_way(tmp_path, participants=3)
    proc.kill()
    proc.communicate(timeout=30)
    assert all_gone(kids, within_s=30), "pool workers outlived their killed parent"
    ends = [e["data"] for e in _events(d) if e["type"] == "session_end"]
    stopped = [e for e in ends if e["status"] != "completed"]  # a fast session may have completed first
    assert stopped and all(e == {**e, "status": "interrupted", "cause": "SIGTERM"} for e in stopped), ends
    _assert_every_log_closed(d)


@pytest.mark.timeout(300)
def test_a_stop_of_one_session_process_stops_the_others_too(tmp_path):
    # `kill PID` of one of the session processes (found with ps): before, only that session
    # stopped, and the parent waited for the others to run to their end before it said so
    d, proc, kids = parallel_simulate_under_way(tmp_path, participants=2)
    sessions = [k for k in kids if "resource_tracker" not in Path(f"/proc/{k}/cmdline").read_text()]
    assert len(sessions) == 2
    os.kill(sessions[0], signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "Traceback" not in err, err
    assert err.strip().splitlines()[-1].startswith("interrupted: 2 of 2 sessions did not finish"), err
    _assert_both_sessions_stopped(d, kids, "SIGTERM")
