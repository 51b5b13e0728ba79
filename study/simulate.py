"""`ilsa-study simulate`: a whole simulated study — enrolment, then every session with a simulated
participant, sessions in parallel processes.

Enrolment runs first, in order, in this process (IDs from a generator seeded by the study seed
and the enrolment index); each session's randomness comes from the participant's seed only
(`study.management.participant_seed`), so the data do not depend on `jobs`.
"""

from __future__ import annotations

import multiprocessing as mp
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from study.management import enroll, enrolled_ids, open_study, participant_states

SIM_STAFF = "SIM"
"""Staff initials recorded for simulated enrolments."""
SEED_DOMAIN_IDS = 37


def _run_one(root: str, pid: str, resume: bool, rerun: bool | None) -> str:
    import torch

    from study.session import SessionOptions, run_session

    torch.set_num_threads(1)
    run_session(root, pid, SessionOptions(operator="sim", resume=resume, rerun=rerun, quiet=True))
    return pid


def simulate_study(root: str | Path, participants: int, jobs: int = 1, rerun: bool | None = None) -> list[str]:
    """Enrol `participants` simulated participants and run their sessions; returns their IDs.

    Participants already enrolled and unfinished (e.g. after a killed `simulate`) are resumed too.
    """
    study = open_study(root)
    before = len(enrolled_ids(study))
    new_ids = []
    for i in range(participants):
        rng = np.random.default_rng(np.random.SeedSequence([study.seed, SEED_DOMAIN_IDS, before + i]))
        new_ids.append(enroll(root, staff=SIM_STAFF, id_rng=rng, simulated=True)["participant"])
    todo = [(s["participant"], s["status"] == "in_progress") for s in participant_states(open_study(root))
            if s["status"] != "completed" and (s["participant"] in new_ids or s.get("simulated"))]
    run_sessions(root, todo, jobs, rerun)
    return new_ids


def run_sessions(root: str | Path, todo: list[tuple[str, bool]], jobs: int = 1, rerun: bool | None = None) -> None:
    """Run the simulated sessions `todo` = [(participant, resume)], `jobs` processes at a time."""
    if jobs < 1:
        from ilsa.exceptions import ConfigError

        raise ConfigError(f"--jobs must be >= 1, got {jobs}")
    if jobs == 1 or len(todo) <= 1:
        for pid, resume in todo:
            _run_one(str(root), pid, resume, rerun)
    else:
        ctx = mp.get_context("spawn")
        with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as ex:
            futures = [ex.submit(_run_one, str(root), pid, resume, rerun) for pid, resume in todo]
            for f in futures:
                f.result()
