"""What an updated policy does near the phase targets, on the states a study's participants met there
(docs/bench/e2e.md, round 11).

Near a target the simulated participant corrects one stick at a time (x-y or z). The arbitration
drives the policy's a_f whenever cos(a_u, a_f) >= 0.5, so an a_f that agrees with a push but adds a
large motion across it moves the hand somewhere the participant did not ask for; the next
correction can then undo the last one. This probe measures that on the logs alone. For trial N of
every updating block of the task (default: each block's last trial), it evaluates, in one batch, the
a_f of the checkpoint the trial ran with (the update after trial N - 1) and of the base model on the
trial's own logged states and the participant's logged input, at the steps with input within
`--radius` of where each completed phase of that trial ended (where the participant took it to be
done; farther than 2 mm; the phase a trial timed out in is left out):

- `accepted`: the share of those steps whose a_f the arbitration would drive
  (`ilsa.arbitration.agreement` >= 0.5: the cosine, with a policy that barely translates counted
  as it is counted there; one step at a time, without the pause and override windows);
- `progress`: a_f's component toward where the phase ended, counted on the accepted steps, 0 on the
  others (normalised units, 1 = full speed straight at it), averaged over all the steps;
- `across`: |a_f| across the push (the part of a_f perpendicular to a_u).

The trial's checkpoint must give back the a_f the trial logged (to 1e-4); a replaced or damaged
checkpoint is an error. With `--replay` the updates 1..N-1 are also redone from the base model on the
logged trials, under whatever code is on `sys.path` (the block's variant, the session's seeds and
epochs), and that model is scored too. Under the code that ran the study it is the logged
checkpoint (each variant's `replay_max_diff`, its largest |a_f - logged a_f|, is ~0). Under a change
to the corrected trajectories or the update it measures what the change would have taught from the
same trials, without a new study (the states are still those the logged policy led to).

    python bench/near_target_probe.py STUDY [--task pill] [--trial N] [--radius 0.03]
        [--variants ilsa,C2] [--replay] [--json OUT.json]
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict

import numpy as np

from _common import output_file, predict_a_f, run_script
from ilsa.arbitration import COSINE_THRESHOLD, ZERO_EPS, agreement
from ilsa.checkpoint import load_checkpoint
from ilsa.exceptions import ConfigError, DataError, IlsaError
from ilsa.kinematic import Trajectory
from ilsa.state import ACTION_DIM, SLICES
from ilsa.tasks import get_task
from ilsa.tasks.base import Layout
from study.logs.mcap_log import read_trial
from study.management import open_study, participant_states
from study.session import kinematic_data, model_dir_name, records_from_dicts, update_seed_of, updates_model

MIN_DIST = 0.002
"""[m] steps nearer than this to where the phase ended are left out (no direction to progress in)."""
LOG_TOL = 1e-4
"""Largest |a_f - logged a_f| accepted from the trial's checkpoint on its own trial."""


def near_target_scores(states: np.ndarray, user: np.ndarray, a_f: np.ndarray, radius: float,
                       completed: bool = True) -> dict[int, np.ndarray]:
    """Per phase: (n, 3) columns progress, accepted, across at the steps with input within `radius`
    (and beyond `MIN_DIST`) of the hand's position at the phase's last step; the trial's last phase
    only if `completed` (the trial succeeded)."""
    phase = np.argmax(states[:, SLICES["phase"]], axis=1)
    pos = states[:, SLICES["ee_pos"]]
    un = np.linalg.norm(user, axis=1)
    out = {}
    for q in np.unique(phase):
        if not completed and q == phase[-1]:
            continue
        aim = pos[np.flatnonzero(phase == q)[-1]]
        dist = np.linalg.norm(aim - pos, axis=1)
        k = (phase == q) & (dist < radius) & (dist > MIN_DIST) & (un > ZERO_EPS)
        if not k.any():
            continue
        u = user[k] / un[k, None]
        to_aim = (aim - pos[k]) / dist[k, None]
        f = a_f[k, :3]
        along = (f * u).sum(1)
        accepted = np.array([agreement(ui, fi) >= COSINE_THRESHOLD for ui, fi in zip(user[k], a_f[k])])
        progress = np.where(accepted, (f * to_aim).sum(1), 0.0)
        across = np.linalg.norm(f - along[:, None] * u, axis=1)
        out[int(q)] = np.c_[progress, accepted, across]
    return out


def probe(root: str, task_name: str | None = None, trial: int | None = None, radius: float = 0.03,
          variants: set[str] | None = None, replay: bool = False) -> tuple[str, list[dict]]:
    """(task, one row per variant x phase x model) on the study at `root`; see the module docstring."""
    if not radius > 0:
        raise ConfigError(f"--radius must be a positive distance in metres; got {radius!r}")
    study = open_study(root)
    names = list(study.protocol.tasks.names)
    task_name = task_name or names[0]
    if task_name not in names:
        raise ConfigError(f"task {task_name!r} is not one of the study's: {', '.join(names)}")
    task = get_task(task_name)
    base = load_checkpoint(study.paths.base_model(task_name))
    kinematic = kinematic_data(study.protocol, task_name) if replay else None
    if replay:
        from study.session import block_variant, protocol_train_config
        from ilsa.training import incremental_update

        train_config = protocol_train_config(study.protocol)
    acc: dict[tuple, list] = defaultdict(list)
    trials_seen: dict[str, int] = defaultdict(int)
    replay_diff: dict[str, float] = defaultdict(float)
    for state in participant_states(study):
        pid = state["participant"]
        for bi, block in enumerate(state["blocks"]):
            if block["task"] != task_name or not updates_model(block):
                continue
            if variants is not None and block["variant"] not in variants:
                continue
            n = block["trials"] if trial is None else trial
            if block["trials"] < 2:
                raise ConfigError(f"the study's blocks have {block['trials']} trial(s); the probe needs 2 or more "
                                  "(trial 1 runs the base model)")
            if not 2 <= n <= block["trials"]:
                raise ConfigError(f"--trial must be 2..{block['trials']} (trial 1 runs the base model); got {n}")
            if n not in block["completed"]:
                continue
            logs = [read_trial(study.paths.trial_mcap(pid, block["dir_name"], task_name, j, block["experiment"]),
                               recover=False) for j in range(1, n + 1)]
            steps = logs[-1].steps
            states = np.array([s["state"] for s in steps], np.float64)
            user = np.array([s["user_action"] for s in steps], np.float64)
            logged = np.array([s["a_f"] for s in steps], np.float64)
            logged_trial = Trajectory(states.astype(np.float32), user.astype(np.float32),
                                      np.zeros((len(states), ACTION_DIM), np.float32), np.zeros(len(states), np.int64), "raw")
            path = study.paths.update_checkpoint(pid, model_dir_name(block), task_name, n - 1)
            ck = load_checkpoint(path)
            models = {"trial's": predict_a_f(ck.model, ck.normalizer, logged_trial),
                      "base": predict_a_f(base.model, base.normalizer, logged_trial)}
            diff = float(np.abs(models["trial's"] - logged).max())
            if diff > LOG_TOL:
                raise DataError(f"{path} does not give back the a_f that {pid}'s trial {n} logged "
                                f"(largest difference {diff:.2g}); the checkpoint is not the one the trial ran")
            if replay:
                variant, epochs = block_variant(study.protocol, block["variant"])
                model, new = base.model, []
                for j in range(1, n):
                    log = logs[j - 1]
                    new.append(variant.prepare(records_from_dicts(log.steps), task, Layout.from_dict(log.metadata["layout"])))
                    model, _ = incremental_update(model, base.normalizer, kinematic, new, variant,
                                                  seed=update_seed_of(state, bi, j), epochs=epochs,
                                                  train_config=train_config)
                models["replayed"] = predict_a_f(model, base.normalizer, logged_trial)
                replay_diff[block["variant"]] = max(replay_diff[block["variant"]],
                                                    float(np.abs(models["replayed"] - logged).max()))
            trials_seen[block["variant"]] += 1
            completed = bool((logs[-1].summary or {}).get("success", True))
            for name, a_f in models.items():
                for q, x in near_target_scores(states, user, a_f, radius, completed).items():
                    acc[(block["variant"], q, name)].append(x)
    if not acc:
        raise ConfigError(f"the study has no completed trial {trial or 'N'} of an updating {task_name!r} block to probe")
    rows = []
    for (variant, q, name), xs in sorted(acc.items()):
        x = np.concatenate(xs)
        rows.append({"variant": variant, "phase": q, "phase_name": task.phase_names[q], "model": name,
                     "trials": trials_seen[variant], "steps": len(x), "progress": float(x[:, 0].mean()),
                     "accepted": float(x[:, 1].mean()), "across": float(x[:, 2].mean()),
                     **({"replay_max_diff": replay_diff[variant]} if name == "replayed" else {})})
    return task_name, rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("study", help="a study directory (simulate or ablation)")
    ap.add_argument("--task", default=None, help="one of the study's tasks (default: its first)")
    ap.add_argument("--trial", type=int, default=None, help="the trial to probe, 2..N (default: each block's last)")
    ap.add_argument("--radius", type=float, default=0.03, help="[m] how near where each phase ended")
    ap.add_argument("--variants", default=None, help="comma-separated update variants (default: every updating one)")
    ap.add_argument("--replay", action="store_true", help="also redo the updates under this tree's code and score them")
    ap.add_argument("--json", type=output_file, default=None, help="also write the rows here")
    a = ap.parse_args()
    try:
        task, rows = probe(a.study, a.task, a.trial, a.radius,
                           set(a.variants.split(",")) if a.variants else None, a.replay)
    except IlsaError as e:  # not a study, an unknown task, a bad trial or radius, a replaced checkpoint
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    print(f"task {task}, within {a.radius * 100:.0f} cm of where each phase ended")
    print("| variant | phase | model | trials | steps | progress | accepted | across |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['variant']} | {r['phase']} {r['phase_name']} | {r['model']} | {r['trials']} | {r['steps']} | "
              f"{r['progress']:.3f} | {r['accepted']:.3f} | {r['across']:.3f} |")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"task": task, "radius": a.radius, "rows": rows}, f, indent=1)


if __name__ == "__main__":
    run_script(main)
