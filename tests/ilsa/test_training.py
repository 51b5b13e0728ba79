from dataclasses import replace

import numpy as np
import pytest
import torch

from ilsa.exceptions import ConfigError
from ilsa.kinematic import Trajectory, generate_kinematic
from ilsa.losses import ilsa_loss
from ilsa.model import ActionModel, get_model_config
from ilsa.normalization import Normalizer
from ilsa.training import get_train_config, incremental_update, pretrain, update_data, window_index
from ilsa.variants import get_variant
from ilsa.tasks import get_task

torch.set_num_threads(1)
CFG = get_model_config("test")
TRAIN = replace(get_train_config("test"), threads=1, batch_size=32)


@pytest.fixture(scope="module")
def setup():
    task = get_task("pill")
    kin = generate_kinematic(task, n=12, seed=3)
    norm = Normalizer.fit(np.concatenate([t.states for t in kin]))
    torch.manual_seed(0)
    model = ActionModel(CFG).eval()
    other = generate_kinematic(task, n=1, seed=99).trajectories[0]
    new = Trajectory(other.states, other.user, other.actions, other.phase, "corrected")
    raw = Trajectory(other.states, other.user, other.actions, other.phase, "raw")
    return kin, norm, model, new, raw


def state(model):
    return {k: v.clone() for k, v in model.state_dict().items()}


def test_window_index_repeats_the_first_frame():
    idx = window_index([3, 2], context=4)
    np.testing.assert_array_equal(idx, [[0, 0, 0, 0], [0, 0, 0, 1], [0, 0, 1, 2], [3, 3, 3, 3], [3, 3, 3, 4]])


def test_ilsa_kinematic_samples_never_supervise_a_f(setup):
    kin, norm, model, new, _ = setup
    data, info = update_data(norm, CFG.context, kin, [new], get_variant("ilsa"), seed=0)
    n_new = len(new)
    assert torch.all(data.w_f[:n_new] == 1) and torch.all(data.w_m[:n_new] == 1)
    assert torch.all(data.w_f[n_new:] == 0) and torch.all(data.w_m[n_new:] == 1)
    assert info["n_kinematic_samples"] == kin.n_samples
    # a batch of kinematic samples only: a_f's loss terms give f_head no gradient at all
    m = ActionModel(CFG)
    sl = slice(n_new, n_new + 64)
    a_m, a_f = m(data.states[sl], data.user[sl])
    loss, parts = ilsa_loss(a_m, a_f, data.actions[sl], data.user[sl], data.w_m[sl], data.w_f[sl])
    loss.backward()
    assert all(torch.count_nonzero(p.grad) == 0 for p in m.f_head.parameters())
    assert all(torch.count_nonzero(p.grad) == 0 for p in m.user_encoder.parameters())
    assert any(torch.count_nonzero(p.grad) > 0 for p in m.m_head.parameters())
    assert parts["demo_f"] == 0 and parts["direc"] == 0 and parts["order"] == 0


def test_variant_data_routing(setup):
    kin, norm, _, new, _ = setup
    n_new, n_kin = len(new), kin.n_samples
    b1, i1 = update_data(norm, CFG.context, kin, [new], get_variant("B1"), 0)
    assert len(b1) == n_new and i1["n_kinematic_trajectories"] == 0
    b2, _ = update_data(norm, CFG.context, kin, [new], get_variant("B2"), 0)
    assert len(b2) == n_new + n_kin and torch.all(b2.w_f == 1) and torch.all(b2.w_m == 1)
    b3, i3 = update_data(norm, CFG.context, kin, [new], get_variant("B3"), 0)
    assert i3["n_kinematic_trajectories"] == 10 and torch.all(b3.w_f == 1)
    b4, i4 = update_data(norm, CFG.context, kin, [new], get_variant("B4"), 0)
    w_new = 0.5 * (n_new + n_kin) / n_new
    w_kin = 0.5 * (n_new + n_kin) / n_kin
    assert i4["w_new"] == pytest.approx(w_new) and i4["w_kinematic"] == pytest.approx(w_kin)
    assert float(b4.w_f[:n_new].sum()) == pytest.approx(float(b4.w_f[n_new:].sum()), rel=1e-5)
    assert float(b4.w_m.sum()) == pytest.approx(n_new + n_kin, rel=1e-5)


@pytest.mark.parametrize("name, changed_part", [("ilsa", "transformer"), ("C1", "all"), ("C2", "rest")])
def test_incremental_update_changes_only_the_variants_trainable_parameters(setup, name, changed_part):
    kin, norm, model, new, _ = setup
    before = state(model)
    out, stats = incremental_update(model, norm, kin, [new], name, seed=1, epochs=1, train_config=TRAIN)
    after = out.state_dict()
    for k, v in after.items():
        in_tf = k.startswith("transformer.")
        trainable = changed_part == "all" or (changed_part == "transformer") == in_tf
        if trainable:
            assert not torch.equal(v, before[k]) or "pos" in k or "ln" in k, k
        else:
            assert torch.equal(v, before[k]), f"{k} changed under {name}"
    assert any(not torch.equal(after[k], before[k]) for k in after)
    # the input model is untouched
    for k, v in model.state_dict().items():
        assert torch.equal(v, before[k])
    assert stats["trainable_params"] + stats["frozen_params"] == sum(p.numel() for p in model.parameters())


def test_incremental_update_is_seeded(setup):
    kin, norm, model, new, _ = setup
    a, _ = incremental_update(model, norm, kin, [new], "ilsa", seed=7, epochs=1, train_config=TRAIN)
    b, _ = incremental_update(model, norm, kin, [new], "ilsa", seed=7, epochs=1, train_config=TRAIN)
    c, _ = incremental_update(model, norm, kin, [new], "ilsa", seed=8, epochs=1, train_config=TRAIN)
    sa, sb, sc = a.state_dict(), b.state_dict(), c.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert any(not torch.equal(sa[k], sc[k]) for k in sa)


def test_pretraining_is_seeded_and_lowers_the_loss():
    kin = generate_kinematic(get_task("cereal"), n=4, seed=0)
    cfg = replace(TRAIN, pretrain_steps=40)
    m1, n1, s1 = pretrain("cereal", CFG, seed=0, data=kin, train_config=cfg)
    m2, _, s2 = pretrain("cereal", CFG, seed=0, data=kin, train_config=cfg)
    assert all(torch.equal(v, m2.state_dict()[k]) for k, v in m1.state_dict().items())
    assert s1["loss_last"] < s1["loss_first"]
    assert s1["data_hash"] == kin.content_hash()


def test_static_variant_returns_an_unchanged_copy(setup):
    kin, norm, model, new, _ = setup
    out, stats = incremental_update(model, norm, kin, [new], "static", seed=0, train_config=TRAIN)
    assert out is not model and stats["skipped"]
    assert all(torch.equal(v, model.state_dict()[k]) for k, v in out.state_dict().items())


def test_variant_and_trajectory_kind_must_match(setup):
    kin, norm, model, new, raw = setup
    with pytest.raises(ConfigError, match=r"variant 'ilsa' learns from corrected trajectories, but new trajectories \[0\] are 'raw'"):
        incremental_update(model, norm, kin, [raw], "ilsa", seed=0, epochs=1, train_config=TRAIN)
    out, stats = incremental_update(model, norm, kin, [raw], "A", seed=0, epochs=1, train_config=TRAIN)
    assert not stats["skipped"]


def test_unknown_variant_lists_valid_names(setup):
    kin, norm, model, new, _ = setup
    with pytest.raises(KeyError, match=r"unknown variant 'B5'; valid: ilsa, static, A, B1, B2, B3, B4, C1, C2"):
        incremental_update(model, norm, kin, [new], "B5", seed=0, train_config=TRAIN)


@pytest.mark.slow
def test_pretrained_policy_reaches_every_phase_target_on_held_out_layouts():
    from ilsa.policy import Policy, kinematic_rollout

    task = get_task("pill")
    cfg = replace(get_train_config("default"), pretrain_steps=1500)
    model, norm, _ = pretrain("pill", get_model_config("default"), seed=0, train_config=cfg)
    policy = Policy(model, norm)
    held_out = task.sample_layouts(12345, 10)
    dist = np.array([kinematic_rollout(policy, task, lay, np.random.default_rng(i)) for i, lay in enumerate(held_out)])
    reached = np.all(dist <= task.reach_tol, axis=1)
    assert reached.mean() >= 0.8, dist


def test_pretrain_command_writes_a_loadable_checkpoint(tmp_path):
    from typer.testing import CliRunner

    from ilsa.checkpoint import load_checkpoint
    from study.cli import app

    out = tmp_path / "pill.pt"
    res = CliRunner().invoke(app, ["pretrain", "--task", "pill", "--out", str(out), "--config", "test",
                                   "--recipe", "test", "--steps", "5", "--save-data", str(tmp_path / "k.npz")])
    assert res.exit_code == 0, res.output
    ck = load_checkpoint(out)
    assert ck.meta["task"] == "pill" and ck.meta["steps"] == 5
    from ilsa.kinematic import TrajectorySet
    assert ck.meta["data_hash"] == TrajectorySet.load(tmp_path / "k.npz").content_hash()
    bad = CliRunner().invoke(app, ["pretrain", "--task", "soup", "--out", str(out)])
    assert bad.exit_code != 0
