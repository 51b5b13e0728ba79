"""Whole pipelines on top of the study platform: the simulated ablation study (paper §IV-B) and
the README's demo (pretrain or reuse base models, a small simulated user study, its analysis).

Both run their sessions through `study.session.run_session` (the same crash-safe, logged path a
coordinator uses), so `analyze`, `verify` and `status` work on their directories like on any study.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ilsa.exceptions import ConfigError
from study.paths import half_made_note
from study.protocol import Protocol, load_protocol, parse_protocol, protocol_dict, protocol_toml

PROTOCOLS_DIR = Path(__file__).resolve().parents[1] / "protocols"
"""The shipped protocols (`protocols/` beside the packages)."""
SIM_STAFF = "SIM"
"""Staff initials recorded for simulated enrolments."""
SEED_DOMAIN_RUN_IDS = 41
"""Seed domain of the pseudonymous IDs of ablation runs (kept apart from `study.simulate`'s)."""
DEMO_PARTICIPANTS = 4
"""The demo's simulated participants: one permuted allocation block, i.e. each group x order cell once."""

BaseMaker = Callable[[str, Path], None]


def shipped_protocol(name: str) -> Path:
    """Path of a shipped protocol (`user_study.toml`, `ablation.toml`); a clear error if missing."""
    path = PROTOCOLS_DIR / name
    if not path.is_file():
        raise ConfigError(f"shipped protocol {path} not found; pass --protocol FILE")
    return path


def derive_protocol(proto: Protocol, source: str = "<derived protocol>", **changes: dict) -> Protocol:
    """A copy of `proto` with some sections' keys changed (`tasks={"names": ["cereal"]}`), validated;
    `source` names it in an error."""
    d = protocol_dict(proto)
    for section, keys in changes.items():
        if d.get(section) is None:
            raise ConfigError(f"the protocol has no [{section}] table to change")
        d[section].update(keys)
    return parse_protocol({k: v for k, v in d.items() if v is not None}, source)


def _holds_what(path: Path) -> str:
    """' (it already holds ...)' for a folder with a study.json, with how to finish an unfinished one."""
    import json

    try:
        kind = json.loads((path / "study.json").read_text(encoding="utf-8")).get("kind")
    except (OSError, ValueError, AttributeError):
        kind = None
    if kind == "ablation":
        return (f" (it already holds an ablation: an interrupted one is finished with "
                f"`ilsa-study simulate {path} --participants 0`)")
    return " (it already holds a study)"


def check_folder_arg(path: Path, what: str, new_study: bool = False) -> None:
    """Refuse, in one line (ConfigError, exit 2), a folder argument that the work would only fail on
    at its end: a file, a path through a file, a folder this user may not write in, or (with
    `new_study`) a folder that is not empty. Checked before any pretraining or session runs."""
    import os

    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ConfigError(f"{what} {path} is a file; give a folder")
    if new_study and path.is_dir() and any(p for p in path.iterdir() if p.name != ".study.lock"):
        raise ConfigError(f"{what} {path} is not empty"
                          + (_holds_what(path) if (path / "study.json").exists() else half_made_note(path))
                          + "; give a new or empty folder")
    near = path
    while not near.exists() and near != near.parent:
        near = near.parent  # the nearest existing folder: the missing ones are created
    if not near.is_dir():
        raise ConfigError(f"{what} {path} lies under {near}, which is a file, not a folder")
    if not os.access(near, os.W_OK | os.X_OK):
        raise ConfigError(f"{what} {path}: the folder {near} is not writable")


def _init_with(root: Path, proto: Protocol, header: str, seed: int | None, base: Path | None,
               make_base_model: BaseMaker | None):
    from study.management import init_study

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "protocol.toml"
        path.write_text(protocol_toml(proto, header), encoding="utf-8")
        return init_study(root, path, seed=seed, base_dir=base, make_base_model=make_base_model)


# ------------------------------------------------------------------------------------- ablation
def run_ablation(root: str | Path, protocol_path: str | Path | None = None, task: str | None = None,
                 experiments: int | None = None, jobs: int = 1, seed: int | None = None,
                 base: Path | None = None, make_base_model: BaseMaker | None = None,
                 rerun: bool | None = None, variants: list[str] | None = None) -> list[str]:
    """The ablation study in simulation; returns the IDs of its runs (one per experiment).

    `task`, `experiments` and `variants` replace the protocol's (None keeps them); the changed
    protocol is validated like any other (an unknown variant is one line listing the valid ones).

    Every variant of the protocol runs `tasks.trials_per_block` trials (the paper: 4) per experiment
    on the experiment's layout sequence (shared by all variants), in a seeded interleaved order,
    with the same simulated researcher (drawn from the study seed). Experiments are independent
    sessions, `jobs` at a time; the data do not depend on `jobs`.
    """
    from study.management import enroll, open_study
    from study.simulate import run_sessions

    root = Path(root)
    check_folder_arg(root, "the ablation directory", new_study=True)
    proto = load_protocol(protocol_path or shipped_protocol("ablation.toml"))
    if proto.study.kind != "ablation":
        raise ConfigError(f"protocol {protocol_path} is a {proto.study.kind}, not an ablation")
    changes: dict = {}
    if task is not None:
        changes["tasks"] = {"names": [task]}
    if experiments is not None:
        changes.setdefault("ablation", {})["experiments"] = experiments
    if variants is not None:
        changes.setdefault("ablation", {})["variants"] = list(variants)
    flags = [f for f, v in (("--task", task), ("--experiments", experiments), ("--variants", variants)) if v is not None]
    name = Path(protocol_path or shipped_protocol("ablation.toml")).name
    proto = derive_protocol(proto, f"{name} with {', '.join(flags)}" if flags else name, **changes)
    header = f"derived from {Path(protocol_path or shipped_protocol('ablation.toml')).name} by `ilsa-study ablation`"
    study = _init_with(root, proto, header, seed, base, make_base_model)
    ids = []
    for e in range(1, proto.ablation.experiments + 1):  # type: ignore[union-attr]
        rng = np.random.default_rng(np.random.SeedSequence([study.seed, SEED_DOMAIN_RUN_IDS, e]))
        ids.append(enroll(root, staff=SIM_STAFF, id_rng=rng, simulated=True, experiments=[e])["participant"])
    open_study(root)
    run_sessions(root, [(pid, False) for pid in ids], jobs=jobs, rerun=rerun)
    return ids


# ----------------------------------------------------------------------------------------- demo
def _plain_pretrain(root: Path) -> BaseMaker:
    """Pretrain a base model with the study's own protocol copy (no progress display)."""

    def make(task: str, out: Path) -> None:
        from study.session import pretrain_base_model

        pretrain_base_model(load_protocol(root / "protocol.toml"), task, out)

    return make


def base_cache_key(proto: Protocol) -> str:
    """What a base model depends on: the protocol's pretrain, model and sim sections and the
    software version (the key of a cache folder holding one <task>.pt per task)."""
    from study.management import software_version

    d = protocol_dict(proto)
    key = {"pretrain": d["pretrain"], "model": d["model"], "sim": d["sim"], "software": software_version()}
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]


def run_demo(root: str | Path, cache: str | Path, participants: int = DEMO_PARTICIPANTS, jobs: int = 2,
             seed: int | None = None, make_base_model: BaseMaker | None = None, rerun: bool = False,
             protocol_path: str | Path | None = None):
    """The README's main job: a small simulated user study end to end; returns the AnalysisResult.

    Base models come from `cache/base-<key>/` when an earlier demo (same protocol pretrain, model
    and sim sections and software version: `base_cache_key`) left them there; otherwise they are
    pretrained and cached.
    """
    from analysis import analyze
    from study.simulate import simulate_study

    root, cache = Path(root), Path(cache)
    check_folder_arg(root, "the demo directory", new_study=True)  # before ~a minute of pretraining
    check_folder_arg(cache, "--cache")
    make_base_model = make_base_model or _plain_pretrain(root)
    proto_path = Path(protocol_path or shipped_protocol("user_study.toml"))
    proto = load_protocol(proto_path)
    cached = cache / f"base-{base_cache_key(proto)}"
    have = all((cached / f"{t}.pt").is_file() for t in proto.tasks.names)
    study = _init_with(root, proto, f"copy of {proto_path.name} (ilsa-study demo)", seed,
                       cached if have else None, make_base_model)
    if not have:
        cached.mkdir(parents=True, exist_ok=True)
        for t in proto.tasks.names:
            tmp = cached / f".{t}.pt.tmp"
            shutil.copyfile(study.paths.base_model(t), tmp)
            tmp.replace(cached / f"{t}.pt")
    simulate_study(root, participants, jobs=jobs, rerun=rerun)
    return analyze(root, root / "analysis", jobs=min(jobs, 2))
