"""Base models of a new study pretrained several tasks at a time (study.pretraining): the same
weights as one at a time, errors and signals handled in the parent, no child left behind."""

from __future__ import annotations

import multiprocessing
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from ilsa.exceptions import UnknownNameError
from study.pretraining import pretrain_base_models
from tests.study.conftest import TINY_USER_STUDY


def two_task_protocol(tmp: Path, steps: int = 40) -> Path:
    p = tmp / f"two-{steps}.toml"
    p.write_text(TINY_USER_STUDY.format(timeout=20.0, rerun="false")
                 .replace('names = ["cereal"]', 'names = ["cereal", "pill"]').replace("steps = 5", f"steps = {steps}"))
    return p


def weights(path: Path) -> dict:
    return torch.load(path, weights_only=False)["state_dict"]


def children_of(pid: int) -> list[int]:
    with open(f"/proc/{pid}/task/{pid}/children") as f:
        return [int(x) for x in f.read().split()]


def gone(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ")[-1].startswith("Z")  # a zombie has ended
    except FileNotFoundError:
        return True


def all_gone(pids: list[int], within_s: float = 10.0) -> bool:
    deadline = time.monotonic() + within_s
    while not all(gone(k) for k in pids) and time.monotonic() < deadline:
        time.sleep(0.2)
    return all(gone(k) for k in pids)


def test_two_tasks_in_parallel_give_the_weights_of_one_at_a_time_and_report_progress(tmp_path):
    proto = two_task_protocol(tmp_path)
    seen: dict[str, tuple[int, int]] = {}
    par = [(t, tmp_path / "par" / f"{t}.pt") for t in ("cereal", "pill")]
    seq = [(t, tmp_path / "seq" / f"{t}.pt") for t in ("cereal", "pill")]
    for _, out in par + seq:
        out.parent.mkdir(exist_ok=True)
    pretrain_base_models(proto, par, jobs=2, progress=lambda t, s, n, loss: seen.__setitem__(t, (s, n)))
    pretrain_base_models(proto, seq, jobs=1)
    assert seen == {"cereal": (40, 40), "pill": (40, 40)}  # the last step of each is always reported
    for (task, a), (_, b) in zip(par, seq):
        wa, wb = weights(a), weights(b)
        assert wa.keys() == wb.keys() and all(torch.equal(wa[k], wb[k]) for k in wa), task
    assert not any(torch.equal(weights(par[0][1])[k], weights(par[1][1])[k]) for k in weights(par[0][1])
                   if weights(par[0][1])[k].numel() > 8)  # two tasks, two models


def test_an_error_in_a_child_is_raised_in_the_parent_as_itself(tmp_path):
    proto = two_task_protocol(tmp_path)
    with pytest.raises(UnknownNameError, match="unknown task .nosuch.; valid: cereal, pill"):
        pretrain_base_models(proto, [("cereal", tmp_path / "c.pt"), ("nosuch", tmp_path / "n.pt")], jobs=2)
    assert not (tmp_path / "n.pt").exists()
    assert multiprocessing.active_children() == []  # the other child was stopped and reaped


def _start_init(tmp_path: Path, study: Path, jobs: int = 2) -> subprocess.Popen:
    proto = two_task_protocol(tmp_path, steps=500_000)  # far longer than the test waits
    proc = subprocess.Popen([sys.executable, "-m", "study.cli", "init", str(study), "--protocol", str(proto),
                             "--jobs", str(jobs)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)  # its own process group, as a shell's job
    deadline = time.monotonic() + 60
    if jobs == 1:  # pretraining in the process itself: it has begun once the model folder exists
        while not (study / "models" / "base").is_dir() and time.monotonic() < deadline:
            time.sleep(0.2)
    while jobs > 1 and len(children_of(proc.pid)) < 3 and time.monotonic() < deadline:  # both children
        time.sleep(0.2)  # and the resource tracker of multiprocessing started
    time.sleep(2.0)  # and pretraining
    return proc


@pytest.mark.parametrize("jobs", [1, 2])
@pytest.mark.parametrize("how", ["SIGTERM", "SIGHUP", "SIGHUP to the job"])
def test_sigterm_during_pretraining_stops_the_children_and_leaves_no_half_made_study(tmp_path, jobs, how):
    # SIGHUP: the terminal of `init` hung up (a dropped ssh connection); "to the job": as the shell
    # relays it, to the parent and its children at once (the children leave it to the parent)
    study = tmp_path / "s"
    proc = _start_init(tmp_path, study, jobs)
    kids = children_of(proc.pid)
    assert len(kids) == (3 if jobs > 1 else 0)
    if how == "SIGHUP to the job":
        os.killpg(proc.pid, signal.SIGHUP)
    else:
        proc.send_signal(getattr(signal, how))
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert not study.exists()  # cleaned up as after Ctrl-C, so the same command can run again
    assert all_gone(kids)


def test_children_end_themselves_when_the_parent_is_killed(tmp_path):
    proc = _start_init(tmp_path, tmp_path / "s")
    kids = children_of(proc.pid)
    proc.kill()
    proc.communicate(timeout=30)
    assert all_gone(kids)  # no orphan pretrains on for hours


def test_init_refuses_a_maker_that_left_a_task_without_its_base_model(tmp_path):
    from ilsa.exceptions import StudyError
    from study.management import init_study

    class Forgetful:
        def __call__(self, task, out):
            raise AssertionError("make_all is used")

        def make_all(self, todo):
            todo[0][1].write_bytes(b"one of two")

    with pytest.raises(StudyError, match="pretraining wrote no base model for pill"):
        init_study(tmp_path / "s", two_task_protocol(tmp_path), make_base_model=Forgetful())
    assert not (tmp_path / "s").exists()
