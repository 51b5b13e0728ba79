"""Stopping sessions that run in parallel (`simulate`, `ablation`, `demo` with --jobs > 1): a pool
worker idle between sessions notes a stop instead of dying of it, and the parent stops once however
many times Ctrl-C is pressed, so its clean-up (waiting for the sessions to close their trials) and
its last message are not cut short."""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import time
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

import pytest

from ilsa.exceptions import DataError
from study import simulate as sim
from study.signals import stops_raised_once
from tests.study.test_session_hangup import _events, parallel_simulate_under_way

STOPS = [signal.SIGINT, signal.SIGTERM, signal.SIGHUP]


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
    # Before, a Ctrl-C that found a worker idle (its sessions done, the others still closing theirs)
    # killed it with a KeyboardInterrupt traceback, and the pool then took itself for broken and
    # terminated the workers still closing their sessions' trials
    ex = ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("spawn"), initializer=sim._worker_start)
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
    from tests.study.test_pretraining import all_gone

    d, proc, kids = parallel_simulate_under_way(tmp_path, participants=3)
    for _ in range(3):
        os.killpg(proc.pid, signal.SIGINT)
        time.sleep(0.05)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "Traceback" not in err, err
    last = err.strip().splitlines()[-1]
    assert last.startswith("interrupted: 3 of 3 sessions did not finish") and "--participants 0" in last, err
    assert all_gone(kids, within_s=30)
    ends = [e["data"] for e in _events(d) if e["type"] == "session_end"]
    assert len(ends) == 2 and all(e == {**e, "status": "interrupted", "cause": "SIGINT"} for e in ends), ends
    _assert_every_log_closed(d)


@pytest.mark.timeout(300)
def test_sessions_whose_parallel_simulate_was_killed_stop_and_their_workers_end(tmp_path):
    # `kill -9` (or the out-of-memory killer) on the parent leaves it no time to stop anything.
    # Before, its pool workers ran their sessions to the end and then waited forever for the next
    from tests.study.test_pretraining import all_gone

    d, proc, kids = parallel_simulate_under_way(tmp_path, participants=3)
    proc.kill()
    proc.communicate(timeout=30)
    assert all_gone(kids, within_s=30), "pool workers outlived their killed parent"
    ends = [e["data"] for e in _events(d) if e["type"] == "session_end"]
    assert len(ends) == 2 and all(e == {**e, "status": "interrupted", "cause": "SIGTERM"} for e in ends), ends
    _assert_every_log_closed(d)
