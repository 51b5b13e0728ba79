import pytest
import torch

from ilsa.exceptions import ConfigError, UnknownNameError
from ilsa.model import MODEL_CONFIGS, ActionModel, ModelConfig, get_model_config


def test_named_configs_have_the_documented_sizes():
    r = get_model_config("released")
    assert (r.layers, r.embed, r.heads, r.mlp_hidden, r.dropout) == (3, 256, 4, 512, 0.1)
    assert (r.m_head_layers, r.user_layers) == (0, 0)  # the released code's linear decoder / encoder
    p = get_model_config("paper")
    assert (p.layers, p.embed, p.heads, p.mlp_hidden, p.context) == (6, 512, 8, 1024, 10)
    assert set(MODEL_CONFIGS.names()) >= {"paper", "released", "default", "default-linear", "test"}
    d, dl = get_model_config("default"), get_model_config("default-linear")
    assert (dl.embed, dl.layers, dl.mlp_hidden, dl.m_head_layers, dl.user_layers) == (d.embed, d.layers, d.mlp_hidden, 0, 0)


def test_unknown_config_name_lists_valid_names():
    with pytest.raises(UnknownNameError, match=r"unknown model config 'huge'; valid: paper, released, default, default-linear, test"):
        get_model_config("huge")


def test_bad_config_values_are_rejected():
    with pytest.raises(ConfigError, match="divisible"):
        ModelConfig(embed=30, heads=4)
    with pytest.raises(ConfigError, match="m_head_layers must be 0 .linear. or 2"):
        ModelConfig(m_head_layers=1)


def test_linear_heads_are_single_linear_layers_and_the_mlps_have_two_hidden_layers():
    cfg = ModelConfig(embed=16, layers=1, heads=2, mlp_hidden=32, m_head_layers=0, user_layers=0)
    lin = ActionModel(cfg)
    assert [type(x).__name__ for x in lin.m_head] == ["Linear"] and lin.m_head[0].in_features == 16
    assert [type(x).__name__ for x in lin.user_encoder] == ["Linear"] and lin.user_encoder[0].out_features == 16
    mlp = ActionModel(ModelConfig(embed=16, layers=1, heads=2, mlp_hidden=32))
    assert sum(type(x).__name__ == "Linear" for x in mlp.m_head) == 3
    a_m, a_f = lin(torch.randn(4, 10, 23), torch.randn(4, 3))
    assert a_m.shape == a_f.shape == (4, 6)


def test_forward_shapes_and_range():
    m = ActionModel(get_model_config("test"))
    a_m, a_f = m(torch.randn(5, 10, 23), torch.randn(5, 3))
    assert a_m.shape == a_f.shape == (5, 6)
    assert a_f.abs().max() <= 1


def test_intermediate_action_never_depends_on_user_action():
    torch.manual_seed(0)
    m = ActionModel(get_model_config("test")).eval()
    s = torch.randn(4, 10, 23)
    u = torch.randn(4, 3, requires_grad=True)
    a_m, a_f = m(s, u)
    (g,) = torch.autograd.grad(a_m.sum(), u, allow_unused=True)
    assert g is None or torch.count_nonzero(g) == 0
    a_m2, a_f2 = m(s, torch.randn(4, 3))
    assert torch.equal(a_m, a_m2)
    assert not torch.allclose(a_f, a_f2)  # a_f does see the user


def test_transformer_parameters_are_exactly_the_transformer_prefix():
    m = ActionModel(get_model_config("test"))
    keys = list(m.state_dict())
    tf = [k for k in keys if k.startswith("transformer.")]
    assert tf and len(tf) < len(keys)
    assert {n for n, _ in m.transformer.named_parameters()} == {k[len("transformer."):] for k in tf}


def test_causal_attention_last_token_only_matches_full_sequence():
    torch.manual_seed(1)
    m = ActionModel(ModelConfig(embed=16, layers=2, heads=2, mlp_hidden=16, dropout=0.0)).eval()
    x = torch.randn(3, 10, 23)
    tf = m.transformer
    h = tf.pos + tf.embed(x)
    for blk in tf.blocks:
        h = blk(h, last_only=False)
    full = tf.ln_f(h[:, -1])
    torch.testing.assert_close(tf(x), full)
    # causality: changing the newest frame does not change earlier tokens
    y = x.clone()
    y[:, -1] += 1
    h1, h2 = tf.pos + tf.embed(x), tf.pos + tf.embed(y)
    for blk in tf.blocks:
        h1, h2 = blk(h1), blk(h2)
    torch.testing.assert_close(h1[:, :-1], h2[:, :-1])


def test_a_model_spec_changes_named_integer_fields_and_rejects_anything_else():
    from ilsa.exceptions import ConfigError
    from ilsa.model import get_model_config, model_config_from_spec

    assert model_config_from_spec("default") == get_model_config("default")
    c = model_config_from_spec("default:embed=128:m_head_layers=0")
    assert (c.embed, c.m_head_layers, c.layers) == (128, 0, get_model_config("default").layers)
    for bad, named in (("default:embed", "'embed'"), ("default:width=3", "'width=3'"),
                       ("default:embed=1.5", "embed must be an integer"), ("default:dropout=0", "'dropout=0'"),
                       ("default:m_head_layers=1", "m_head_layers must be 0")):
        with pytest.raises(ConfigError, match=named):
            model_config_from_spec(bad)
