"""The run-time policy's traced forward pass: the eager model's outputs bit for bit, or the eager model."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest
import torch

from ilsa.model import ActionModel, get_model_config
from ilsa.normalization import Normalizer
from ilsa.policy import Policy
from ilsa.state import STATE_DIM, USER_DIM


def _model(seed: int = 0) -> tuple[ActionModel, Normalizer]:
    torch.manual_seed(seed)
    model = ActionModel(get_model_config("default"))
    rng = np.random.default_rng(seed)
    norm = Normalizer(center=rng.normal(size=STATE_DIM), half_range=rng.uniform(0.5, 2.0, size=STATE_DIM))
    return model, norm


def _inputs(n: int, seed: int = 1) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    return [(rng.normal(size=STATE_DIM), rng.uniform(-1, 1, size=USER_DIM)) for _ in range(n)]


def _run(policy: Policy, inputs) -> list[tuple[np.ndarray, np.ndarray]]:
    policy.reset()
    return [policy.act(s, u) for s, u in inputs]


def _same(a, b) -> bool:
    return all(np.array_equal(x[0], y[0]) and np.array_equal(x[1], y[1]) for x, y in zip(a, b, strict=True))


def test_the_traced_policy_gives_the_eager_models_actions_bit_for_bit():
    model, norm = _model()
    inputs = _inputs(60)  # the context fills up, then slides
    traced, eager = Policy(model, norm), Policy(model, norm, traced=False)
    assert _same(_run(traced, inputs), _run(eager, inputs))
    assert traced._forward is not model  # the trace ran ...
    assert eager._forward is model  # ... and the opt-out ran the model itself


def test_the_trace_sees_weights_changed_in_place_as_an_update_changes_them():
    model, norm = _model()
    inputs = _inputs(15)
    traced = Policy(model, norm)
    before = _run(traced, inputs)
    with torch.no_grad():  # what an incremental update does to the trainable parameters
        for p in model.transformer.parameters():
            p.add_(0.05 * torch.randn_like(p))
    after = _run(traced, inputs)
    assert not _same(before, after)
    assert _same(after, _run(Policy(model, norm, traced=False), inputs))


@pytest.mark.parametrize("failure", ["no tracing", "different outputs"])
def test_the_policy_runs_the_eager_model_where_the_trace_fails_or_differs(monkeypatch, failure):
    model, norm = _model()
    inputs = _inputs(12)
    expected = _run(Policy(model, norm, traced=False), inputs)

    if failure == "no tracing":
        def trace(*args, **kwargs):
            raise RuntimeError("TorchScript is not available in this build")
    else:
        def trace(module, args, **kwargs):
            return lambda *a: tuple(t + 1e-7 for t in module(*a))  # one ulp or so off: not the same model
    monkeypatch.setattr(torch.jit, "trace", trace)
    policy = Policy(model, norm)
    assert _same(_run(policy, inputs), expected)
    assert policy._forward is model


def test_a_policy_that_has_acted_still_pickles_and_copies_and_traces_again():
    model, norm = _model()
    inputs = _inputs(12)
    policy = Policy(model, norm)
    expected = _run(policy, inputs)
    for twin in (pickle.loads(pickle.dumps(policy)), copy.deepcopy(policy)):
        assert twin._forward is None
        assert _same(_run(twin, inputs), expected)
