"""Shared by the benchmark scripts (run as `python bench/<name>.py`, so this imports as `_common`)."""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable
from typing import NoReturn

import numpy as np
import torch

from ilsa.arbitration import COSINE_THRESHOLD, POLICY_STILL
from ilsa.exceptions import IlsaError


def fail(message: str) -> NoReturn:
    """Print `error: message` on stderr and exit 2 (a usage error), as the `ilsa-study` CLI does."""
    print(f"error: {message}", file=sys.stderr)
    sys.exit(2)


def run_script(main: Callable[[], None]) -> None:
    """Run a script's `main` with the `ilsa-study` CLI's exits, each one line, never a traceback: a
    project error (a bad name or value, not a study, a damaged file) or a table that cannot be
    parsed 2, a file-system refusal (a missing file, permissions) 1, Ctrl-C 130."""
    try:
        main()
    except IlsaError as e:
        fail(str(e))
    except OSError as e:
        where = f"{e.filename}: " if e.filename else ""
        print(f"error: {where}{e.strerror or e}", file=sys.stderr)
        sys.exit(1)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        sys.exit(130)
    except Exception as e:
        if type(e).__module__ != "pandas.errors":  # pandas.errors.ParserError, EmptyDataError
            raise
        fail(f"cannot read the table: {str(e).strip().splitlines()[0]}")


def at_least(minimum: float, kind: type = int) -> Callable[[str], float]:
    """An argparse type: a finite `kind` (int or float) >= `minimum`, else the argument's one-line
    error naming the value and the range."""
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {'an integer' if kind is int else 'a number'}") from None
        if not math.isfinite(value) or value < minimum:
            raise argparse.ArgumentTypeError(f"{text!r} must be {'an integer' if kind is int else 'a number'} >= {minimum}")
        return value
    return parse


def positive(text: str) -> float:
    """An argparse type: a finite number > 0 (a distance, a duration, a learning rate)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text!r} must be a number > 0")
    return value


def output_file(text: str) -> str:
    """An argparse type for `--json OUT`: a path a file can be written at, checked when the arguments
    are parsed (`study.paths.check_output_file`: not a folder, its folder writable), so that a
    script does not find out after minutes of work; "" (no file) passes."""
    if text:
        from pathlib import Path

        from study.paths import check_output_file

        try:
            check_output_file(Path(text), "", example="out.json")
        except IlsaError as e:
            raise argparse.ArgumentTypeError(str(e).strip()) from None
    return text


def names_of(registry, many: bool = True) -> Callable[[str], str]:
    """An argparse type: a comma-separated list of names of `registry` (`ilsa.registry.Registry`),
    each checked before any work (one name if not `many`); returns the text with spaces removed, for
    the script's own split."""
    def parse(text: str) -> str:
        items = [x.strip() for x in text.split(",")]
        if not many and len(items) > 1:
            raise argparse.ArgumentTypeError(f"{text!r}: one {registry.kind} only; valid: {', '.join(registry.names())}")
        for item in items:
            if item not in registry:
                raise argparse.ArgumentTypeError(f"unknown {registry.kind} {item!r} in {text!r}; valid: "
                                                 f"{', '.join(registry.names())}")
        return ",".join(items)
    return parse


def emit(result: dict, json_path: str | None) -> None:
    """Print the result as indented JSON and, if `json_path` is given, write it there too."""
    print(json.dumps(result, indent=2))
    if json_path:
        with open(json_path, "w") as f:
            json.dump(result, f, indent=2)


def drives(a_f: np.ndarray, a_r: np.ndarray) -> np.ndarray:
    """(N,) bool: a_f moves the way a_r does by the arbitration's rule, cos(a_f, a_r) >=
    `COSINE_THRESHOLD` over xyz with a translation of at least `POLICY_STILL` (0.5 and 0.25): the
    robot would drive it for a user who pushes along a_r."""
    f, r = a_f[:, :3], a_r[:, :3]
    nf = np.linalg.norm(f, axis=1)
    c = (f * r).sum(1) / np.maximum(nf * np.linalg.norm(r, axis=1), 1e-9)
    return (c >= COSINE_THRESHOLD) & (nf >= POLICY_STILL)


def predict_a_f(model, normalizer, traj) -> np.ndarray:
    """a_f (N, 6) of `model` (in eval mode) on every state of the trajectory `traj`, with its own user
    input, in one batch (windows as the session policy's context buffer: the first state repeated)."""
    from ilsa.training import build_windows

    windows = build_windows([traj], normalizer, model.config.context)
    with torch.no_grad():
        return model.eval()(windows, torch.from_numpy(traj.user))[1].numpy()


def simulated_sessions(study):
    """(participant state, operator) for every participant of `study` (`study.management.open_study`)
    run by the simulated participant, the operator built as its session built it: in an ablation
    the one simulated researcher of the study seed, in a user study the participant's own seed."""
    from study.management import participant_states
    from study.session import make_operator

    ablation = study.protocol.study.kind == "ablation"
    for state in participant_states(study):
        if state.get("operator") == "sim":
            yield state, make_operator("sim", study.seed if ablation else state["seed"])

