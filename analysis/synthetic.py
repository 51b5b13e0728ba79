"""A synthetic study directory of real MCAP logs, for tests and the `analyze` benchmark.

The logs are written with the study platform's own writers (`study.logs.mcap_log.TrialLogger`,
`QuestionnaireLogger`) into the platform's layout (`study.paths.StudyPaths`), so the analysis
reads them exactly as it reads a real study. Completion times come from a simple generative
model (below), not from the simulator: this is test data, never a result.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ilsa.questionnaire import LIKERT_ITEMS
from ilsa.records import Executed, StepRecord, TrialSummary

SYNTHETIC_CONTROL_DT = 0.05
"""Control period of the synthetic steps [s]: 20 Hz, protocols/user_study.toml [sim] control_dt."""

SWITCH_PROBABILITY = 0.02
"""Per-step probability that who is in control changes (runs of ~50 steps, i.e. ~2.5 s at 20 Hz)."""

STATE_DIM = 23
"""Length of the raw state vector (ilsa.state layout)."""


@dataclass(frozen=True)
class SyntheticModel:
    """Generative model of the synthetic completion times [s] and Likert answers."""

    teleop_mean_s: float = 90.0  # teleoperation, every trial
    static_mean_s: float = 80.0  # static shared autonomy, every trial
    ilsa_trial1_s: float = 90.0  # ILSA at trial 1 ...
    ilsa_gain_per_trial_s: float = 12.0  # ... minus this per later trial
    noise_sd_s: float = 8.0  # trial-to-trial noise
    participant_sd_s: float = 5.0  # participant random effect
    ablation_trial1_s: float = 55.0  # ablation trial 1, every variant
    ablation_ilsa_gain_s: float = 6.5  # ILSA's gain per trial in the ablation
    ablation_other_gain_s: float = 2.5  # every other variant's gain per trial
    ablation_noise_sd_s: float = 3.0


def _trial_time(model: SyntheticModel, condition: str, trial: int, offset: float, rng: np.random.Generator) -> float:
    base = {
        "teleop": model.teleop_mean_s,
        "static": model.static_mean_s,
        "ilsa": model.ilsa_trial1_s - model.ilsa_gain_per_trial_s * (trial - 1),
    }[condition]
    return float(max(5.0, base + offset + rng.normal(0.0, model.noise_sd_s)))


def _write_trial(path: Path, meta: dict, t_s: float, n_steps: int, rng: np.random.Generator) -> Path:
    from study.logs.mcap_log import TrialLogger

    path.parent.mkdir(parents=True, exist_ok=True)
    logger = TrialLogger(path, meta, start_ns=1_700_000_000_000_000_000)
    n = max(1, n_steps)
    dt = t_s / n
    executed = [Executed.ROBOT, Executed.USER, Executed.PAUSED, Executed.IDLE]
    ex = Executed.USER if meta["condition"] == "teleop" else Executed.ROBOT
    for k in range(n):
        if meta["condition"] != "teleop" and rng.random() < SWITCH_PROBABILITY:
            ex = executed[int(rng.integers(0, 4))]  # a new override/pause/idle run (an event in the log)
        ee = [0.4 + 0.001 * k, 0.0, 0.3]
        logger.on_step(
            StepRecord(
                t=(k + 1) * dt,
                state=[0.0] * STATE_DIM,
                user_action=[float(x) for x in rng.uniform(-1, 1, 3)],
                a_m=[0.0] * 6,
                a_f=[0.0] * 6,
                cosine=float("nan"),
                executed=ex,
                executed_action=[0.0] * 6,
                gripper=0.0,
                rotation_mode=False,
                phase=0,
                ee_pos=ee,
                ee_rpy=[0.0, 0.0, 0.0],
            )
        )
    summary = TrialSummary(
        completion_time_s=t_s,
        success=True,
        overrides=int(rng.integers(0, 5)),
        pauses=int(rng.integers(0, 5)),
        contacts=int(rng.integers(0, 3)),
        steps=n,
    )
    return logger.finish(summary)


def _meta(pid: str, group: str | None, condition: str, task: str, trial: int, seed: int, kind: str, experiment: int | None, variant: str | None) -> dict:
    return {
        "participant": pid,
        "group": group or "",
        "condition": condition,
        "task": task,
        "trial": trial,
        "layout": {"seed": seed, "trial": trial},
        "seed": seed,
        "model_hash": None if condition == "teleop" else "0" * 64,
        "software_version": "synthetic",
        "variant": variant,
        "study_kind": kind,
        "experiment": experiment,
        "operator_kind": "simulated",
        "simulated": True,
    }


def write_synthetic_study(
    root: str | Path,
    *,
    participants: int = 4,
    tasks: tuple[str, ...] = ("cereal", "pill"),
    trials: int = 4,
    steps_per_trial: int | None = 20,
    seed: int = 0,
    model: SyntheticModel = SyntheticModel(),
    questionnaires: bool = True,
) -> Path:
    """Write a user study: participants alternate G1 (ilsa, teleop) and G2 (teleop, static);
    each condition x task has `trials` trials and a questionnaire. `steps_per_trial=None` writes
    one step per SYNTHETIC_CONTROL_DT of completion time (a realistic file size)."""
    from study.logs.mcap_log import QuestionnaireLogger
    from study.paths import study_paths

    sp = study_paths(root, must_exist=False)
    rng = np.random.default_rng(seed)
    for i in range(participants):
        pid = f"P{i:06d}"
        group = "G1" if i % 2 == 0 else "G2"
        offset = float(rng.normal(0.0, model.participant_sd_s))
        for condition in ("ilsa", "teleop") if group == "G1" else ("teleop", "static"):
            for task in tasks:
                for k in range(1, trials + 1):
                    t = _trial_time(model, condition, k, offset, rng)
                    n = steps_per_trial if steps_per_trial is not None else int(round(t / SYNTHETIC_CONTROL_DT))
                    meta = _meta(pid, group, condition, task, k, seed * 1000 + i, "user_study", None, None)
                    _write_trial(sp.trial_mcap(pid, condition, task, k), meta, t, n, rng)
                if questionnaires:
                    q = sp.questionnaire(pid, condition, task)
                    q.parent.mkdir(parents=True, exist_ok=True)
                    ql = QuestionnaireLogger(q)
                    for item in LIKERT_ITEMS:
                        lo, hi = (1, 6) if condition == "teleop" else (4, 8)
                        ql.answer(pid, group, condition, task, item, int(rng.integers(lo, hi)), simulated=True)
                    ql.finish()
    return Path(root)


def write_synthetic_ablation(
    root: str | Path,
    *,
    experiments: int = 3,
    variants: tuple[str, ...] = ("ilsa", "A", "B1", "static"),
    task: str = "cereal",
    trials: int = 4,
    steps_per_trial: int | None = 20,
    seed: int = 0,
    model: SyntheticModel = SyntheticModel(),
    participant: str = "PABLATE",
) -> Path:
    """Write an ablation study: every variant x trial within each experiment (one pseudo-participant)."""
    from study.paths import study_paths

    sp = study_paths(root, must_exist=False)
    rng = np.random.default_rng(seed)
    for e in range(1, experiments + 1):  # numbered from 1, as study.session plans them
        for v in variants:
            for k in range(1, trials + 1):
                gain = model.ablation_ilsa_gain_s if v == "ilsa" else (0.0 if v == "static" else model.ablation_other_gain_s)
                t = float(max(5.0, model.ablation_trial1_s - gain * (k - 1) + rng.normal(0.0, model.ablation_noise_sd_s)))
                n = steps_per_trial if steps_per_trial is not None else int(round(t / SYNTHETIC_CONTROL_DT))
                condition = "static" if v == "static" else "ilsa"  # as study.session.plan_blocks
                meta = _meta(participant, "ablation", condition, task, k, seed * 1000 + e, "ablation", e, v)
                _write_trial(sp.trial_mcap(participant, v, task, k, experiment=e), meta, t, n, rng)  # dir named by variant
    return Path(root)
