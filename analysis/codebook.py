"""Codebooks: a BIDS-style JSON sidecar beside every CSV the analysis writes.

Each sidecar maps a column name to {"Description", optional "Levels" (value -> meaning),
optional "Units"} (the BIDS convention for tabular files, `participants.json`), so a CSV can be
read without this code.
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from ilsa.conditions import CONDITIONS
from ilsa.questionnaire import LIKERT_ITEMS, LIKERT_PROMPTS

GROUP_LEVELS = {
    "G1": "group 1: ILSA and teleoperation, counterbalanced (paper §IV-C)",
    "G2": "group 2: teleoperation and static shared autonomy, counterbalanced (paper §IV-C)",
    "ablation": "the ablation study's single allocation (no user-study group; paper §IV-B)",
}
TASK_LEVELS = {
    "cereal": "cereal pouring: pick up the cup of cereal under a shelf, pour it into the bowl on top of the shelf (paper §IV-A)",
    "pill": "pill bottle storage: open the drawer, pick up the pill bottle behind it, place it inside (paper §IV-A)",
}
VARIANT_LEVELS = {
    "ilsa": "ILSA: corrected trajectories, layered supervision, partial model update (paper §III)",
    "static": "static: the pretrained policy, never updated",
    "A": "A: fine-tune on uncorrected raw trajectories (paper §IV-B)",
    "B1": "B1: new data only supervises a_f and a_m",
    "B2": "B2: new and pretraining data supervise both a_f and a_m",
    "B3": "B3: new data and 10 random pretraining trajectories supervise both",
    "B4": "B4: as B2, reweighted by data-point counts",
    "C1": "C1: update the entire architecture",
    "C2": "C2: freeze the transformer, update the other components",
}
STUDY_KIND_LEVELS = {
    "user_study": "a participant's trial in the user study (paper §IV-C)",
    "ablation": "a trial of the ablation study (paper §IV-B), one experiment x variant x trial",
}
LIKERT_LEVELS = {
    "1": "strongly disagree",
    "2": "disagree",
    "3": "somewhat disagree",
    "4": "neutral",
    "5": "somewhat agree",
    "6": "agree",
    "7": "strongly agree",
}
"""7-point scale, paper §IV-C-2: 1 = strongly disagree, 4 = neutral, 7 = strongly agree (the
intermediate anchors are the usual 7-point wording; the paper names only 1, 4 and 7)."""


def _condition_levels() -> dict[str, str]:
    return {name: CONDITIONS.get(name).description for name in CONDITIONS}


TRIALS_CODEBOOK: dict[str, dict] = {
    "participant": {"Description": "pseudonymous participant ID (ablation: the experiment's ID; experiment-<n> when a log names none)"},
    "group": {"Description": "allocation group ('ablation' for ablation trials)", "Levels": GROUP_LEVELS},
    "condition": {"Description": "condition; in ablation trials 'static' for the static reference and 'ilsa' for every updated variant (see variant)", "Levels": _condition_levels()},
    "task": {"Description": "task", "Levels": TASK_LEVELS},
    "trial": {"Description": "trial number within a condition x task (1-4, fresh layout each)"},
    "completion_time_s": {"Description": "simulated time from trial start to success, or to the time-out", "Units": "s"},
    "success": {"Description": "the task's success rule was met before the time-out", "Levels": {"True": "succeeded", "False": "timed out or failed"}},
    "overrides": {"Description": "number of user-override episodes (runs of steps where the user's action was executed under shared autonomy)"},
    "pauses": {"Description": "number of pause episodes (disagreement: the robot paused to alert the user)"},
    "contacts": {"Description": "number of new obstacle contacts (contact onsets)"},
    "pause_steps": {"Description": "control steps the robot stood paused on a disagreement (divide by steps for the share of the trial)"},
    "override_steps": {"Description": "control steps the user's translation was executed under shared autonomy (0 under teleoperation)"},
    "timed_out": {"Description": "the trial ended at the time-out", "Levels": {"True": "timed out", "False": "ended by success"}},
    "study_kind": {"Description": "which study the trial belongs to", "Levels": STUDY_KIND_LEVELS},
    "variant": {"Description": "model variant: the ablation variant, or the update variant of the user study's ILSA/static condition (empty for teleoperation)", "Levels": VARIANT_LEVELS},
    "experiment": {"Description": "ablation experiment number (empty for the user study)"},
    "layout": {"Description": "the trial's layout as sorted JSON: object and obstacle positions [m], start pose, parameters and the layout's seed"},
    "seed": {"Description": "seed the layout was sampled from"},
    "model_hash": {"Description": "SHA-256 of the model the trial ran with: its config, weights and state normaliser (ilsa.checkpoint.model_sha256; the checkpoint's metadata such as its creation time left out, so the same seed gives the same hash); trials run by versions before 0.1.0's content hash (git 5823924) hold the SHA-256 of the checkpoint file instead; empty for teleoperation"},
    "software_version": {"Description": "ilsa-study version that ran the trial"},
    "environment": {"Description": "what ran the trial beyond the code: python, numpy, torch and mujoco versions, the CPU instruction set torch used and the machine (the same seed gives the same trial only where these match too); empty in logs written before the field came in"},
    "operator_kind": {"Description": "who operated the robot", "Levels": {"simulated": "simulated participant", "keyboard": "human, keyboard", "gamepad": "human, gamepad"}},
    "simulated": {"Description": "the trial was run by the simulated participant", "Levels": {"True": "simulated", "False": "human"}},
    "recovered": {"Description": "the log's footer/index was lost (crash) or failed its CRC, and the file was read by the recovering reader", "Levels": {"True": "recovered", "False": "intact"}},
    "steps": {"Description": "number of control steps in the trial"},
    "file": {"Description": "trial log (MCAP) path relative to the study directory"},
}

LIKERT_CODEBOOK: dict[str, dict] = {
    "participant": {"Description": "pseudonymous participant ID"},
    "group": {"Description": "allocation group", "Levels": GROUP_LEVELS},
    "condition": {"Description": "condition the answer refers to", "Levels": {n: CONDITIONS.get(n).description for n in CONDITIONS}},
    "task": {"Description": "task the answer refers to", "Levels": TASK_LEVELS},
    "item": {"Description": "questionnaire item, asked after the last trial (the paper's trial 4) of each condition x task", "Levels": {k: LIKERT_PROMPTS[k] for k in LIKERT_ITEMS}},
    "response": {"Description": "answer on the 7-point Likert scale", "Levels": LIKERT_LEVELS},
    "simulated": {"Description": "the answer came from the simulated participant", "Levels": {"True": "simulated", "False": "human"}},
}

TESTS_CODEBOOK: dict[str, dict] = {
    "test": {
        "Description": "which analysis the row is",
        "Levels": {
            "time_pooled_wilcoxon": "completion time, ILSA vs teleop, Wilcoxon signed-rank over participant x trial pairs of all trials (as published)",
            "time_participant_mean_wilcoxon": "completion time, ILSA vs teleop, Wilcoxon on per-participant means over the trials present under both conditions (independent units; sensitivity test)",
            "final_trial_teleop_groups_mwu": "completion time at the last trial (the paper's trial 4), teleop G1 vs teleop G2, Mann-Whitney U",
            "final_trial_ilsa_vs_static_mwu": "completion time at the last trial (the paper's trial 4), ILSA (G1) vs static (G2), Mann-Whitney U",
            "likert_wilcoxon": "Likert item after the last trial, ILSA vs teleop within G1, Wilcoxon signed-rank",
            "ablation_wilcoxon": "ablation completion time, the reference variant (ILSA, or the one `analyze --reference` names; see comparison) vs another variant, trial 2 to the last, experiment x trial pairs",
        },
    },
    "source": {"Description": "whether the paper reports this test", "Levels": {"paper": "as in the paper", "beyond paper": "sensitivity analysis added here"}},
    "task": {"Description": "task", "Levels": TASK_LEVELS},
    "item": {"Description": "Likert item (empty for completion-time tests)", "Levels": {k: LIKERT_PROMPTS[k] for k in LIKERT_ITEMS}},
    "comparison": {"Description": "a vs b: the two samples compared, and the units paired or grouped"},
    "procedure": {"Description": "statistical test", "Levels": {"wilcoxon_signed_rank": "Wilcoxon signed-rank (paired)", "mann_whitney_u": "Mann-Whitney U (independent)"}},
    "statistic_name": {"Description": "name of the statistic", "Levels": {"W": "min(R+, R-) of d = a - b", "U": "U of sample a"}},
    "statistic": {"Description": "test statistic (see statistic_name)"},
    "p_value": {"Description": "two-sided p-value from the scipy call in `method`; empty when the test is undefined (see note)"},
    "p_holm": {"Description": "Holm-adjusted p-value across the family (the 7 Likert items of a task; the ablation variants of a task); empty otherwise"},
    "n": {"Description": "number of pairs (paired tests) or of observations in both samples (independent tests)"},
    "n_a": {"Description": "observations in sample a"},
    "n_b": {"Description": "observations in sample b"},
    "effect_size_name": {"Description": "effect-size measure", "Levels": {"rank_biserial": "paired: (R+ - R-)/(R+ + R-); independent: 2U/(n_a n_b) - 1; negative when a tends to be smaller"}},
    "effect_size": {"Description": "effect size in [-1, 1]"},
    "mean_a": {"Description": "mean of sample a (units of the variable: s or Likert points)"},
    "mean_b": {"Description": "mean of sample b"},
    "median_a": {"Description": "median of sample a"},
    "median_b": {"Description": "median of sample b"},
    "method": {"Description": "the exact scipy call: method, zero_method, correction/use_continuity, alternative"},
    "note": {"Description": "why a value is missing, zeros dropped, small-sample warnings"},
    "library_versions": {"Description": "versions of scipy, numpy and pandas that produced the row (pingouin serves only as the tests' oracle)"},
}


KEY_FINDINGS_CODEBOOK: dict[str, dict] = {
    "finding": {"Description": "headline result of the paper (Tao et al., §IV-B ablation, §IV-C user study)"},
    "task": {"Description": "task", "Levels": TASK_LEVELS},
    "paper": {"Description": "the paper's value, as printed (numbers or p-value bounds)"},
    "study": {"Description": "this study's value, computed from its logs ('n/a' when the data lack it)"},
    "unit": {"Description": "unit of both values (s, %, % of the teleop mean; empty for p-values and names)"},
}


CHECKS_CODEBOOK: dict[str, dict] = {
    "check": {"Description": "acceptance criterion of the simulated reproduction (issue 5)"},
    "task": {"Description": "task", "Levels": TASK_LEVELS},
    "value": {"Description": "what the data give for the criterion"},
    "met": {"Description": "whether the criterion holds (empty when the data lack it)", "Levels": {"True": "met", "False": "not met"}},
}

_SUMMARY_COMMON: dict[str, dict] = {
    "task": {"Description": "task", "Levels": TASK_LEVELS},
    "group": {"Description": "allocation group", "Levels": GROUP_LEVELS},
    "condition": {"Description": "condition", "Levels": {n: CONDITIONS.get(n).description for n in CONDITIONS}},
    "variant": {"Description": "ablation model variant", "Levels": VARIANT_LEVELS},
    "trial": {"Description": "trial number within a condition x task"},
    "n": {"Description": "number of observations"},
}
TIME_SUMMARY_CODEBOOK: dict[str, dict] = {
    **_SUMMARY_COMMON,
    "mean": {"Description": "mean completion time", "Units": "s"},
    "sd": {"Description": "sample standard deviation (ddof = 1) of the completion time", "Units": "s"},
    "median": {"Description": "median completion time", "Units": "s"},
    "min": {"Description": "shortest completion time", "Units": "s"},
    "max": {"Description": "longest completion time", "Units": "s"},
    "rank": {"Description": "rank of the variant's mean within its task x trial (1 = lowest)"},
}
LIKERT_SUMMARY_CODEBOOK: dict[str, dict] = {
    **_SUMMARY_COMMON,
    "item": LIKERT_CODEBOOK["item"],
    "median": {"Description": "median response (1-7)"},
    "q1": {"Description": "first quartile of the responses (linear interpolation)"},
    "q3": {"Description": "third quartile of the responses (linear interpolation)"},
    "iqr": {"Description": "interquartile range q3 - q1"},
}


def sidecar_path(csv_path: str | Path) -> Path:
    """`x.csv` -> `x.json` (the BIDS sidecar convention)."""
    return Path(csv_path).with_suffix(".json")


def with_variant_levels(book: dict[str, dict], own: dict[str, str]) -> dict[str, dict]:
    """`book` with a protocol's own variants (name -> description, from the trials' logs) added to
    the Levels of its `variant` column."""
    if not own or "variant" not in book:
        return book
    entry = dict(book["variant"])
    entry["Levels"] = {**entry["Levels"], **{n: f"the protocol's own variant: {d}" for n, d in sorted(own.items())}}
    return {**book, "variant": entry}


def sidecar_for(frame: pd.DataFrame, codebook: dict[str, dict]) -> dict[str, dict]:
    """The sidecar for `frame`'s columns, in column order. Columns the codebook lacks get a
    Description saying so (never silently missing); observed categorical values that the
    codebook's Levels lack are added as 'undocumented level'."""
    out: dict[str, dict] = {}
    for col in frame.columns:
        entry = dict(codebook.get(col, {"Description": f"{col} (not documented in the codebook)"}))
        if "Levels" in entry:
            levels = {str(k): v for k, v in entry["Levels"].items()}
            for v in frame[col].dropna().unique():
                levels.setdefault(str(v), "undocumented level")
            entry["Levels"] = levels
        out[str(col)] = entry
    return out


def write_csv_with_sidecar(frame: pd.DataFrame, path: str | Path, codebook: dict[str, dict]) -> tuple[Path, Path]:
    """Write `frame` to CSV at `path` and its JSON codebook beside it; returns both paths."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    frame.to_csv(path, index=False)
    side = sidecar_path(path)
    side.write_text(json.dumps(sidecar_for(frame, codebook), indent=2, ensure_ascii=False) + "\n")
    return path, side
