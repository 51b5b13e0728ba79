"""Model checkpoints: weights, model config, state normaliser and metadata in one file.

Format: a `torch.save` dictionary (loaded with `weights_only=True`, so only tensors and plain
containers are read back):
    {"format": "ilsa-checkpoint", "version": 1, "model_config": {...}, "state_dict": {...},
     "normalizer": {...}, "meta": {... "software_version", "torch_version", "created_utc",
     "data_hash" (sha256 of the training trajectories, `TrajectorySet.content_hash`) ...}}
Written atomically: temporary file in the same folder, flush + fsync, rename, fsync of the folder.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import torch

import ilsa
from ilsa.atomic import atomic_open
from ilsa.exceptions import DataError
from ilsa.model import ActionModel, ModelConfig
from ilsa.normalization import Normalizer

FORMAT_NAME = "ilsa-checkpoint"
FORMAT_VERSION = 1


@dataclass
class Checkpoint:
    """A loaded checkpoint: the model (eval mode), its config, its normaliser and the metadata."""

    model: ActionModel
    config: ModelConfig
    normalizer: Normalizer
    meta: dict


def save_checkpoint(path: str | Path, model: ActionModel, config: ModelConfig, normalizer: Normalizer,
                    meta: dict | None = None) -> str:
    """Write a checkpoint atomically to `path`; returns the file's sha256.

    `meta` should carry `data_hash`; `software_version`, `torch_version` and `created_utc` are added.
    """
    path = Path(path)
    m = json.loads(json.dumps(meta or {}, default=_plain))  # plain types only (weights_only load)
    m.setdefault("data_hash", None)
    m["software_version"] = ilsa.__version__
    m["torch_version"] = str(torch.__version__)
    m["created_utc"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    payload = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "model_config": config.to_dict(),
        "state_dict": {k: v.detach().clone().contiguous() for k, v in model.state_dict().items()},
        "normalizer": normalizer.to_dict(),
        "meta": m,
    }
    with atomic_open(path) as f:
        torch.save(payload, f)
    return file_sha256(path)


def _plain(x):
    """JSON fallback for numpy scalars/arrays and paths in `meta`."""
    if hasattr(x, "tolist"):
        return x.tolist()
    return str(x)


def load_checkpoint(path: str | Path) -> Checkpoint:
    """Read a checkpoint written by `save_checkpoint`; a missing or foreign file raises `DataError`."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"checkpoint {str(path)!r} does not exist")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises several types for a damaged or foreign file
        raise DataError(f"checkpoint {str(path)!r} cannot be read ({type(e).__name__}): not a checkpoint file, "
                        "or a damaged one") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT_NAME:
        raise DataError(f"{str(path)!r} is not an {FORMAT_NAME} file")
    if payload.get("version") != FORMAT_VERSION:
        raise DataError(f"checkpoint {str(path)!r} has version {payload.get('version')!r}; expected {FORMAT_VERSION}")
    config = ModelConfig.from_dict(payload["model_config"])
    model = ActionModel(config)
    try:
        model.load_state_dict(payload["state_dict"])
    except RuntimeError as e:
        raise DataError(f"checkpoint {str(path)!r} weights do not match its config: {e}") from None
    model.eval()
    return Checkpoint(model, config, Normalizer.from_dict(payload["normalizer"]), dict(payload["meta"]))


def model_sha256(model: ActionModel, config: ModelConfig, normalizer: Normalizer) -> str:
    """sha256 (hex) of what a checkpoint's policy computes with: the model config, every weight
    (name, dtype, shape, bytes, in state-dict order) and the state normaliser. Unlike the file's
    hash it leaves out the metadata (creation time, wall time of the update), so the same seed
    gives the same hash in every run."""
    h = hashlib.sha256()
    h.update(json.dumps(config.to_dict(), sort_keys=True, default=_plain).encode())
    for name, t in model.state_dict().items():
        t = t.detach().cpu().contiguous()
        h.update(f"{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.numpy().tobytes() if t.dtype != torch.bfloat16 else t.float().numpy().tobytes())
    h.update(json.dumps(normalizer.to_dict(), sort_keys=True, default=_plain).encode())
    return h.hexdigest()


def file_sha256(path: str | Path) -> str:
    """sha256 (hex) of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()
