"""Pretraining and incremental updates of the action model (paper §III-B..D, appendix A).

The fast path used by both: every training sample's context window is built once into one tensor
(N, T, 23) (the window of step t holds states t-T+1..t of its trajectory; before the first step the
first frame is repeated, as in the released code), batches are `index_select`s of a seeded
permutation (no DataLoader), AdamW is the fused CPU kernel over the *trainable* parameters only, and
torch uses one thread by default, so the same seed gives the same model on any load (`TrainConfig.threads`;
0 = `auto_threads`: all cores on an idle machine, one on a busy one).

Epoch = one pass over all training samples of the update in batches of `batch_size` (for 50
kinematic trajectories of ~210 steps and batch 100 that is ~107 steps, close to the released code's
robomimic epoch of 100 gradient steps).

Supervision by sample (`ilsa.losses.ilsa_loss`): each sample carries weights (w_m, w_f). In
pretraining every kinematic sample supervises both outputs. In an incremental update the variant
decides (`ilsa.variants`); for `ilsa`, kinematic samples have w_f = 0 (they never touch a_f's
terms) and new samples have w_m = w_f = 1 (layered supervision, §III-C-2).
"""

from __future__ import annotations

import contextlib
import copy
import os
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field, replace

import numpy as np
import torch

from ilsa.exceptions import ConfigError, DataError
from ilsa.kinematic import Trajectory, TrajectorySet, generate_kinematic
from ilsa.losses import LossWeights, ilsa_loss
from ilsa.model import ActionModel, ModelConfig
from ilsa.normalization import Normalizer
from ilsa.registry import Registry
from ilsa.variants import B3_KINEMATIC_SUBSET, Variant, get_variant

Progress = Callable[[int, int, float], None]
"""progress(step, total_steps, loss): called after every gradient step."""


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation recipe for pretraining and for incremental updates."""

    pretrain_steps: int = 3000  # gradient steps of pretraining (released: 300 epochs x 100 steps)
    batch_size: int = 100  # samples per gradient step (released code)
    lr: float = 1e-3  # pretraining peak learning rate (released 1e-5 for 30000 steps; see docs/bench/learning.md)
    lr_final_frac: float = 0.1  # pretraining lr decays linearly to lr * this (released code, robomimic)
    warmup_steps: int = 100  # linear warm-up at the start of pretraining (project choice for the higher lr)
    weight_decay: float = 0.01  # AdamW weight decay (released code, robomimic)
    finetune_lr: float = 1e-4  # incremental-update learning rate, constant (released code)
    finetune_epochs: int = 10  # incremental-update epochs (paper §III-C-3; released code 20)
    loss: LossWeights = field(default_factory=LossWeights)  # alpha, beta, gamma, delta (paper)
    threads: int = 1  # torch threads while training; 0 = auto_threads() (cores, or 1 on a busy machine)
    # 1 by default: results then do not depend on the machine's load (a different thread count sums
    # in a different order; measured: the same seed gave different updates under different loads)

    def __post_init__(self) -> None:
        for name in ("pretrain_steps", "batch_size", "finetune_epochs"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ConfigError(f"train config {name} must be a positive integer; got {v!r}")
        for name in ("lr", "finetune_lr"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"train config {name} must be > 0; got {getattr(self, name)!r}")

    def to_dict(self) -> dict:
        return asdict(self)


TRAIN_CONFIGS: Registry[TrainConfig] = Registry("train config")
TRAIN_CONFIGS.register("default", TrainConfig())
TRAIN_CONFIGS.register(
    "released",  # the authors' released recipe: 300 epochs x 100 steps at lr 1e-5, 20 fine-tuning epochs
    TrainConfig(pretrain_steps=30000, lr=1e-5, warmup_steps=0, finetune_epochs=20,
                loss=LossWeights(gamma=200.0, delta=200.0)),
)
TRAIN_CONFIGS.register("test", TrainConfig(pretrain_steps=60, warmup_steps=5, finetune_epochs=1))


def get_train_config(name: str) -> TrainConfig:
    """A named training recipe; an unknown name raises `UnknownNameError` listing the valid ones."""
    return TRAIN_CONFIGS.get(name)


# --------------------------------------------------------------------------------------------- data
@dataclass
class TrainingData:
    """Pre-built training tensors: N samples."""

    states: torch.Tensor  # (N, T, 23) normalised context windows
    user: torch.Tensor  # (N, 3)
    actions: torch.Tensor  # (N, 6) target a_r
    w_m: torch.Tensor  # (N,) weight of the sample in a_m's term
    w_f: torch.Tensor  # (N,) weight of the sample in a_f's terms

    def __len__(self) -> int:
        return len(self.actions)


def window_index(lengths: Sequence[int], context: int) -> np.ndarray:
    """Row indices (N, context) into the concatenated states: window of step t = t-context+1..t,
    clamped at its trajectory's first frame (the first frame repeats)."""
    out = []
    start = 0
    offs = np.arange(-context + 1, 1)
    for n in lengths:
        t = np.arange(n)[:, None] + offs[None]  # (n, context)
        out.append(start + np.maximum(t, 0))
        start += n
    return np.concatenate(out) if out else np.zeros((0, context), np.int64)


def build_windows(trajs: Sequence[Trajectory], normalizer: Normalizer, context: int) -> torch.Tensor:
    """Normalised context windows (N, context, 23) of every step of `trajs`."""
    if not trajs:
        return torch.zeros(0, context, normalizer.center.shape[0])
    flat = normalizer.normalize(np.concatenate([t.states for t in trajs]))
    idx = window_index([len(t) for t in trajs], context)
    return torch.from_numpy(np.ascontiguousarray(flat[idx]))


def make_data(
    trajs: Sequence[Trajectory], normalizer: Normalizer, context: int, w_m: float, w_f: float
) -> TrainingData:
    """Training tensors for `trajs`, every sample with the same weights (w_m, w_f)."""
    trajs = [t for t in trajs if len(t)]
    n = sum(len(t) for t in trajs)
    cat = (lambda k, d: torch.from_numpy(np.concatenate([getattr(t, k) for t in trajs]))) if trajs else None
    return TrainingData(
        states=build_windows(trajs, normalizer, context),
        user=cat("user", 3) if cat else torch.zeros(0, 3),
        actions=cat("actions", 6) if cat else torch.zeros(0, 6),
        w_m=torch.full((n,), float(w_m)),
        w_f=torch.full((n,), float(w_f)),
    )


def concat_data(parts: Sequence[TrainingData]) -> TrainingData:
    return TrainingData(*(torch.cat([getattr(p, k) for p in parts]) for k in ("states", "user", "actions", "w_m", "w_f")))


# ------------------------------------------------------------------------------------ optimisation
BUSY_FRACTION = 0.5
"""`auto_threads` uses one thread when the 1-minute load average exceeds this fraction of the cores."""


def auto_threads() -> int:
    """Torch threads for training: all cores on an idle machine, 1 on a busy one.

    Measured on the shared 2-core sandbox (docs/bench/learning.md): with other processes running,
    2 OpenMP threads made a training step 5-10x *slower* than 1 thread (oversubscribed threads
    spin-wait for each other), while on an idle machine 2 threads are faster.
    """
    cores = os.cpu_count() or 1
    try:
        load = os.getloadavg()[0]
    except OSError:
        return cores
    return 1 if load > BUSY_FRACTION * cores else cores


@contextlib.contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run with `n` torch threads (0 = `auto_threads()`), restoring the previous number after."""
    old = torch.get_num_threads()
    torch.set_num_threads(n if n > 0 else auto_threads())
    try:
        yield
    finally:
        torch.set_num_threads(old)


def set_trainable(model: ActionModel, which: str) -> list[torch.nn.Parameter]:
    """Set requires_grad by part ('all', 'transformer', 'rest', 'none'); returns the trainable params."""
    if which not in ("all", "transformer", "rest", "none"):
        raise ConfigError(f"unknown trainable part {which!r}; valid: all, transformer, rest, none")
    out = []
    for name, p in model.named_parameters():
        in_tf = name.startswith("transformer.")
        on = which == "all" or (which == "transformer" and in_tf) or (which == "rest" and not in_tf)
        p.requires_grad_(on)
        if on:
            out.append(p)
    return out


def make_optimizer(params: list[torch.nn.Parameter], lr: float, weight_decay: float) -> torch.optim.Optimizer:
    """AdamW over `params` only: the fused CPU kernel where available, else the foreach one."""
    try:
        return torch.optim.AdamW(params, lr=lr, weight_decay=weight_decay, fused=True)
    except (RuntimeError, TypeError):
        return torch.optim.AdamW(params, lr=lr, weight_decay=weight_decay, foreach=True)


def _fit(
    model: ActionModel,
    data: TrainingData,
    params: list[torch.nn.Parameter],
    steps: int,
    batch_size: int,
    lr_at: Callable[[int], float],
    weight_decay: float,
    loss_weights: LossWeights,
    seed: int,
    progress: Progress | None,
) -> dict:
    """Run `steps` AdamW steps over seeded epoch permutations of `data`; returns loss statistics."""
    n = len(data)
    b = min(batch_size, n)
    opt = make_optimizer(params, lr_at(0), weight_decay)
    gen = torch.Generator().manual_seed(seed)
    model.train()
    losses = []
    parts_sum = {k: 0.0 for k in ("demo_m", "demo_f", "direc", "order")}
    perm = torch.randperm(n, generator=gen)
    pos = 0
    s_buf = torch.empty((b,) + tuple(data.states.shape[1:]))
    u_buf, a_buf = torch.empty(b, 3), torch.empty(b, data.actions.shape[1])
    wm_buf, wf_buf = torch.empty(b), torch.empty(b)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)  # dropout draws from the (forked) global generator
        for step in range(steps):
            if pos + b > n:  # next epoch: a fresh permutation (the tail of the last one is dropped)
                perm = torch.randperm(n, generator=gen)
                pos = 0
            idx = perm[pos:pos + b]
            pos += b
            torch.index_select(data.states, 0, idx, out=s_buf)
            torch.index_select(data.user, 0, idx, out=u_buf)
            torch.index_select(data.actions, 0, idx, out=a_buf)
            torch.index_select(data.w_m, 0, idx, out=wm_buf)
            torch.index_select(data.w_f, 0, idx, out=wf_buf)
            lr = lr_at(step)
            for g in opt.param_groups:
                g["lr"] = lr
            a_m, a_f = model(s_buf, u_buf)
            loss, parts = ilsa_loss(a_m, a_f, a_buf, u_buf, wm_buf, wf_buf, loss_weights)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            lv = float(loss.detach())
            losses.append(lv)
            for k in parts_sum:
                parts_sum[k] += float(parts[k])
            if progress is not None:
                progress(step + 1, steps, lv)
    model.eval()
    k = max(1, min(len(losses), steps // 10))
    return {
        "steps": steps,
        "batch_size": b,
        "samples": n,
        "loss_first": losses[0] if losses else float("nan"),
        "loss_last": float(np.mean(losses[-k:])) if losses else float("nan"),
        "parts_mean": {key: v / max(1, steps) for key, v in parts_sum.items()},
    }


def steps_per_epoch(n_samples: int, batch_size: int) -> int:
    """Gradient steps in one pass over `n_samples` (the incomplete last batch is dropped)."""
    return max(1, n_samples // min(batch_size, max(1, n_samples)))


# -------------------------------------------------------------------------------------- pretraining
def pretrain(
    task_name: str,
    model_config: ModelConfig,
    seed: int = 0,
    data: TrajectorySet | None = None,
    train_config: TrainConfig | None = None,
    progress: Progress | None = None,
) -> tuple[ActionModel, Normalizer, dict]:
    """Pretrain the action model on kinematic trajectories (generated from `seed` unless given).

    Every kinematic sample supervises both a_m and a_f (all four loss terms). The model is
    initialised from `torch.manual_seed(seed)` (forked RNG, the caller's state is untouched). Returns
    (model in eval mode, the state normaliser fitted on the data, stats incl. `data_hash`).
    """
    from ilsa.tasks import get_task

    cfg = train_config or get_train_config("default")
    task = get_task(task_name)
    if data is None:
        data = generate_kinematic(task, seed=seed)
    elif data.task != task_name:
        raise DataError(f"trajectory set is for task {data.task!r}, not {task_name!r}")
    if data.n_samples == 0:
        raise DataError("the pretraining trajectory set holds 0 samples")
    normalizer = Normalizer.fit(np.concatenate([t.states for t in data]))
    with torch_threads(cfg.threads):
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            model = ActionModel(model_config)
        td = make_data(list(data), normalizer, model_config.context, 1.0, 1.0)
        params = set_trainable(model, "all")
        total, warm, lo = cfg.pretrain_steps, cfg.warmup_steps, cfg.lr_final_frac

        def lr_at(step: int) -> float:
            if step < warm:
                return cfg.lr * (step + 1) / warm
            frac = (step - warm) / max(1, total - warm)
            return cfg.lr * (1.0 - (1.0 - lo) * frac)

        t0 = time.perf_counter()
        stats = _fit(model, td, params, total, cfg.batch_size, lr_at, cfg.weight_decay, cfg.loss, seed, progress)
        stats["wall_s"] = time.perf_counter() - t0
        stats["threads"] = torch.get_num_threads()
    stats.update(task=task_name, seed=seed, data_hash=data.content_hash(), n_trajectories=len(data),
                 train_config=cfg.to_dict())
    return model, normalizer, stats


# ------------------------------------------------------------------------------ incremental update
def update_data(
    normalizer: Normalizer,
    context: int,
    kinematic: TrajectorySet,
    new: Sequence[Trajectory],
    variant: Variant,
    seed: int,
) -> tuple[TrainingData, dict]:
    """The samples and per-sample supervision weights of one incremental update for `variant`."""
    kin = list(kinematic)
    if variant.kinematic == "none":
        kin = []
    elif variant.kinematic == "subset":
        rng = np.random.default_rng(np.random.SeedSequence([seed, 2]))
        pick = rng.choice(len(kin), size=min(B3_KINEMATIC_SUBSET, len(kin)), replace=False)
        kin = [kin[i] for i in sorted(pick)]
    n_new = sum(len(t) for t in new)
    n_kin = sum(len(t) for t in kin)
    w_new = w_kin = 1.0
    if variant.reweight and n_new and n_kin:
        w_new = 0.5 * (n_new + n_kin) / n_new
        w_kin = 0.5 * (n_new + n_kin) / n_kin
    parts = [make_data(new, normalizer, context, w_new, w_new)]
    if kin:
        parts.append(make_data(kin, normalizer, context, w_kin, w_kin if variant.kinematic_supervises_f else 0.0))
    info = {"n_new_samples": n_new, "n_kinematic_samples": n_kin, "n_kinematic_trajectories": len(kin),
            "w_new": w_new, "w_kinematic": w_kin, "kinematic_supervises_f": variant.kinematic_supervises_f}
    return concat_data(parts), info


def _check_sources(new: Sequence[Trajectory], variant: Variant) -> None:
    wrong = "raw" if variant.uses_corrected else "corrected"
    bad = [i for i, t in enumerate(new) if t.source == wrong]
    if bad:
        want = "corrected" if variant.uses_corrected else "raw"
        raise ConfigError(
            f"variant {variant.name!r} learns from {want} trajectories, but new trajectories {bad} are {wrong!r}; "
            f"build them with get_variant({variant.name!r}).prepare(records, task, layout)"
        )


def incremental_update(
    model: ActionModel,
    normalizer: Normalizer,
    kinematic: TrajectorySet,
    new: Sequence[Trajectory],
    variant: str | Variant,
    seed: int,
    epochs: int | None = None,
    progress: Progress | None = None,
    train_config: TrainConfig | None = None,
) -> tuple[ActionModel, dict]:
    """One incremental update after a trial (paper §III-C); the input `model` is never modified.

    `new`: every new trajectory collected so far in this session (the caller accumulates them),
    corrected or raw as `get_variant(variant).uses_corrected` says. `epochs` defaults to
    `train_config.finetune_epochs` (10, paper). AdamW at the constant `finetune_lr` (1e-4, released)
    over the variant's trainable parameters only; the rest are frozen (requires_grad False, not in
    the optimiser) and stay bit-identical. Returns (updated copy in eval mode, stats). A `static`
    variant, or new data with no samples, returns an unchanged copy with `stats["skipped"]` set.
    """
    v = variant if isinstance(variant, Variant) else get_variant(variant)
    cfg = train_config or get_train_config("default")
    n_ep = cfg.finetune_epochs if epochs is None else epochs
    if not isinstance(n_ep, int) or n_ep < 0:
        raise ConfigError(f"epochs must be a non-negative integer; got {n_ep!r}")
    _check_sources(new, v)
    out = copy.deepcopy(model)
    out.eval()
    base = {"variant": v.name, "epochs": n_ep, "seed": seed}
    n_new = sum(len(t) for t in new)
    if not v.updates or n_ep == 0 or n_new == 0:
        reason = "variant never updates" if not v.updates else ("0 epochs" if n_ep == 0 else "no new samples")
        set_trainable(out, "all")
        return out, {**base, "skipped": True, "reason": reason, "wall_s": 0.0}
    t0 = time.perf_counter()
    with torch_threads(cfg.threads):
        data, info = update_data(normalizer, out.config.context, kinematic, new, v, seed)
        params = set_trainable(out, v.trainable)
        steps = n_ep * steps_per_epoch(len(data), cfg.batch_size)
        stats = _fit(out, data, params, steps, cfg.batch_size, lambda _s: cfg.finetune_lr, cfg.weight_decay,
                     cfg.loss, seed, progress)
        stats["threads"] = torch.get_num_threads()
    set_trainable(out, "all")  # leave the copy in the usual state (all trainable) for the caller
    stats.update(base, **info, skipped=False, wall_s=time.perf_counter() - t0,
                 trainable_params=sum(p.numel() for p in params),
                 frozen_params=sum(p.numel() for p in out.parameters()) - sum(p.numel() for p in params))
    return out, stats


def clone_config(cfg: TrainConfig, **changes) -> TrainConfig:
    """A copy of `cfg` with some fields changed (validated)."""
    return replace(cfg, **changes)
