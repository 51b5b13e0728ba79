import numpy as np
import pytest
import torch

from ilsa.checkpoint import file_sha256, load_checkpoint, save_checkpoint
from ilsa.exceptions import DataError
from ilsa.model import ActionModel, get_model_config
from ilsa.normalization import Normalizer
from ilsa.policy import Policy


def make():
    torch.manual_seed(0)
    cfg = get_model_config("test")
    model = ActionModel(cfg).eval()
    norm = Normalizer.fit(np.random.default_rng(0).normal(size=(50, 23)))
    return cfg, model, norm


def test_checkpoint_round_trip_gives_identical_outputs(tmp_path):
    cfg, model, norm = make()
    path = tmp_path / "sub" / "m.pt"
    digest = save_checkpoint(path, model, cfg, norm, {"data_hash": "abc", "loss": np.float32(0.5)})
    assert digest == file_sha256(path)
    ck = load_checkpoint(path)
    assert ck.config == cfg
    assert ck.meta["data_hash"] == "abc" and ck.meta["software_version"] and ck.meta["torch_version"]
    assert ck.meta["loss"] == pytest.approx(0.5)
    for k, v in model.state_dict().items():
        assert torch.equal(v, ck.model.state_dict()[k])
    np.testing.assert_array_equal(ck.normalizer.center, norm.center)
    s, u = torch.randn(2, 10, 23), torch.randn(2, 3)
    with torch.no_grad():
        for a, b in zip(model(s, u), ck.model(s, u)):
            assert torch.equal(a, b)
    assert not list(tmp_path.joinpath("sub").glob("*.tmp"))  # no temporary file left behind


def test_policy_from_checkpoint_matches_direct_model_call(tmp_path):
    cfg, model, norm = make()
    path = tmp_path / "m.pt"
    save_checkpoint(path, model, cfg, norm, {"data_hash": "x"})
    pol = Policy.from_checkpoint(path)
    assert pol.checkpoint_hash == file_sha256(path)
    rng = np.random.default_rng(1)
    states = rng.normal(size=(12, 23)).astype(np.float32)
    hist = []
    for t, s in enumerate(states):
        a_m, a_f = pol.act(s, np.array([0.1, 0.2, -0.3]))
        hist.append(norm.normalize(s))
        window = [hist[0]] * max(0, 10 - len(hist)) + hist[-10:]  # first frame repeats at the start
        with torch.no_grad():
            want_m, want_f = model(torch.tensor(np.stack(window))[None], torch.tensor([[0.1, 0.2, -0.3]]))
        np.testing.assert_allclose(a_f, want_f[0].numpy(), atol=1e-6)
        np.testing.assert_allclose(a_m, want_m[0].numpy(), atol=1e-6)
    pol.reset()
    pol.act(states[5], np.zeros(3))
    assert np.allclose(pol._buf, norm.normalize(states[5]))


def test_loading_a_missing_or_foreign_file_raises_data_error(tmp_path):
    with pytest.raises(DataError, match="does not exist"):
        load_checkpoint(tmp_path / "nope.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(DataError, match="cannot be read"):
        load_checkpoint(bad)
    torch.save({"format": "other"}, tmp_path / "o.pt")
    with pytest.raises(DataError, match="is not an ilsa-checkpoint file"):
        load_checkpoint(tmp_path / "o.pt")


def test_model_hash_follows_the_weights_not_the_file_metadata(tmp_path):
    from ilsa.checkpoint import model_sha256

    cfg, model, norm = make()
    a, b = tmp_path / "a.pt", tmp_path / "b.pt"
    save_checkpoint(a, model, cfg, norm, {"data_hash": "x", "update": {"wall_s": 1.0}})
    save_checkpoint(b, model, cfg, norm, {"data_hash": "x", "update": {"wall_s": 2.5}})  # another run's timing
    assert file_sha256(a) != file_sha256(b)
    pa, pb = Policy.from_checkpoint(a), Policy.from_checkpoint(b)
    assert pa.model_hash == pb.model_hash == model_sha256(model, cfg, norm)
    with torch.no_grad():
        next(model.parameters()).view(-1)[0] += 1e-3
    assert model_sha256(model, cfg, norm) != pa.model_hash
    ck = load_checkpoint(a)
    assert model_sha256(ck.model, ck.config, ck.normalizer) == pa.model_hash
