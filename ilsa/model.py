"""The action model F_theta (paper §III-C, appendix A): a transformer over the last `context` states
and three MLPs.

    states (B, T, 23) --[transformer: Linear embed + learned pos. emb. + pre-LN GPT blocks + LN]--> h (B, D)
    a_m = tanh(m_head(h))                                  intermediate action F'(s), never sees a_u
    e_u = user_encoder(a_u)                                (B, D)
    a_f = tanh(f_head([h, e_u]))                           final action F''(s, a_u)

`m_head` and `user_encoder` are the paper's two-hidden-layer MLPs by default; the released code
has a single Linear for each (`ModelConfig.m_head_layers`, `user_layers` = 0; the `released`
config). `h` is the transformer output at the last (newest) token; the attention is causal (robomimic). All
transformer parameters (state embedding, positional embedding, blocks, final LayerNorm) live under
the attribute `transformer`, so their state-dict keys start with ``transformer.``; the three MLPs
(`m_head`, `user_encoder`, `f_head`) each have two hidden layers of `mlp_hidden` with ReLU (paper).
The released code's "subtask finished" head is left out: here the phase advances by the task's
progress rule (`TaskSpec.update_progress`), not by the policy.

Named configurations (`MODEL_CONFIGS`, `get_model_config`): `paper`, `released`, `default`,
`default-linear`, `test`;
see `docs/bench/learning.md` for how `default` was chosen.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import torch
import torch.nn.functional as F
from torch import nn

from ilsa.exceptions import ConfigError
from ilsa.registry import Registry
from ilsa.state import ACTION_DIM, STATE_DIM, USER_DIM

INIT_STD = 0.02
"""Std of the normal weight initialisation (robomimic / GPT-2)."""


@dataclass(frozen=True)
class ModelConfig:
    """Sizes of the action model."""

    context: int = 10  # number of past states the transformer sees (released code, robomimic)
    embed: int = 64  # transformer width D
    layers: int = 1  # number of transformer blocks
    heads: int = 4  # attention heads (embed must be divisible by heads)
    dropout: float = 0.1  # embedding/attention/block-output dropout (robomimic)
    mlp_hidden: int = 128  # width of the two hidden layers of each of the three MLPs
    block_mlp_ratio: int = 4  # transformer block MLP width = ratio * embed, GELU (robomimic)
    m_head_layers: int = 2  # hidden layers of the a_m head: 2 (paper's MLP) or 0 (released code: linear decoder)
    user_layers: int = 2  # hidden layers of the user encoder: 2 (paper's MLP) or 0 (released code: one Linear)
    state_dim: int = STATE_DIM  # input state size (ilsa.state)
    user_dim: int = USER_DIM  # user action size
    action_dim: int = ACTION_DIM  # output action size

    def __post_init__(self) -> None:
        for name in ("context", "embed", "layers", "heads", "mlp_hidden", "block_mlp_ratio"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ConfigError(f"model config {name} must be a positive integer; got {v!r}")
        for name in ("m_head_layers", "user_layers"):
            if getattr(self, name) not in (0, 2):
                raise ConfigError(f"model config {name} must be 0 (linear) or 2 (two hidden layers); "
                                  f"got {getattr(self, name)!r}")
        if self.embed % self.heads:
            raise ConfigError(f"model config embed ({self.embed}) must be divisible by heads ({self.heads})")
        if not 0.0 <= self.dropout < 1.0:
            raise ConfigError(f"model config dropout must be in [0, 1); got {self.dropout!r}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> ModelConfig:
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ConfigError(f"unknown model config fields {sorted(unknown)}; valid: {', '.join(sorted(known))}")
        return cls(**d)


MODEL_CONFIGS: Registry[ModelConfig] = Registry("model config")
MODEL_CONFIGS.register(
    "paper",  # robomimic BC-Transformer defaults + the paper's MLPs (appendix A)
    ModelConfig(context=10, embed=512, layers=6, heads=8, dropout=0.1, mlp_hidden=1024),
)
MODEL_CONFIGS.register(
    "released",  # the authors' released configs: linear a_m decoder and user encoder, one MLP for a_f
    ModelConfig(context=10, embed=256, layers=3, heads=4, dropout=0.1, mlp_hidden=512, m_head_layers=0,
                user_layers=0),
)
MODEL_CONFIGS.register(
    "default",  # chosen by measurement on the 2-core CPU sandbox (docs/bench/learning.md)
    ModelConfig(context=10, embed=64, layers=1, heads=4, dropout=0.1, mlp_hidden=128),
)
MODEL_CONFIGS.register(
    "default-linear",  # the default sizes with the released code's linear a_m decoder and user encoder
    ModelConfig(context=10, embed=64, layers=1, heads=4, dropout=0.1, mlp_hidden=128, m_head_layers=0,
                user_layers=0),
)
MODEL_CONFIGS.register(
    "test",  # tiny, for fast tests only
    ModelConfig(context=10, embed=16, layers=1, heads=2, dropout=0.0, mlp_hidden=32),
)


def get_model_config(name: str) -> ModelConfig:
    """A named model configuration; an unknown name raises `UnknownNameError` listing the valid ones."""
    return MODEL_CONFIGS.get(name)


def model_config_from_spec(spec: str) -> ModelConfig:
    """`NAME` or `NAME:field=value:...`: a named configuration with some integer fields changed, e.g.
    ``default:embed=128:m_head_layers=0`` (for comparing model shapes in the benchmarks). A bad field
    or value raises `ConfigError` naming it."""
    name, *changes = spec.split(":")
    base = get_model_config(name)
    d = base.to_dict()
    for c in changes:
        key, sep, value = c.partition("=")
        if not sep or key not in d or key in ("dropout",):
            raise ConfigError(f"model spec {spec!r}: {c!r} is not field=integer; integer fields: "
                              f"{', '.join(k for k, v in d.items() if isinstance(v, int))}")
        try:
            d[key] = int(value)
        except ValueError:
            raise ConfigError(f"model spec {spec!r}: {key} must be an integer; got {value!r}") from None
    return ModelConfig.from_dict(d)


class Block(nn.Module):
    """Pre-LN GPT block: x + Attn(LN(x)), then x + MLP(LN(x)); causal self-attention."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        d = cfg.embed
        self.heads = cfg.heads
        self.ln1 = nn.LayerNorm(d)
        self.qkv = nn.Linear(d, 3 * d)
        self.proj = nn.Linear(d, d)
        self.ln2 = nn.LayerNorm(d)
        self.fc = nn.Linear(d, cfg.block_mlp_ratio * d)
        self.out = nn.Linear(cfg.block_mlp_ratio * d, d)
        self.p = cfg.dropout

    def forward(self, x: torch.Tensor, last_only: bool = False) -> torch.Tensor:
        """x (B, T, D) -> (B, T, D), or (B, 1, D) (the last token only) when `last_only`."""
        b, t, d = x.shape
        hd = d // self.heads
        qkv = self.qkv(self.ln1(x)).view(b, t, 3, self.heads, hd).permute(2, 0, 3, 1, 4)  # (3, B, H, T, hd)
        q, k, v = qkv[0], qkv[1], qkv[2]
        drop = self.p if self.training else 0.0
        if last_only:  # the newest token attends to every token: no mask needed
            y = F.scaled_dot_product_attention(q[:, :, -1:], k, v, dropout_p=drop)  # (B, H, 1, hd)
            x = x[:, -1:]
            t = 1
        else:
            y = F.scaled_dot_product_attention(q, k, v, dropout_p=drop, is_causal=True)  # (B, H, T, hd)
        y = y.transpose(1, 2).reshape(b, t, d)
        x = x + F.dropout(self.proj(y), drop, self.training)
        x = x + F.dropout(self.out(F.gelu(self.fc(self.ln2(x)))), drop, self.training)
        return x


class Transformer(nn.Module):
    """State encoder: Linear(state -> D) + learned positional embedding (1, T, D) + blocks + final LN."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.embed = nn.Linear(cfg.state_dim, cfg.embed)
        self.pos = nn.Parameter(torch.zeros(1, cfg.context, cfg.embed))  # zero init (robomimic)
        self.blocks = nn.ModuleList(Block(cfg) for _ in range(cfg.layers))
        self.ln_f = nn.LayerNorm(cfg.embed)
        self.p = cfg.dropout

    def forward(self, states: torch.Tensor) -> torch.Tensor:
        """states (B, T, state_dim), T <= context, normalised -> h (B, D): output at the last token."""
        t = states.shape[1]
        x = F.dropout(self.embed(states) + self.pos[:, -t:], self.p, self.training)  # (B, T, D)
        n = len(self.blocks)
        for i, blk in enumerate(self.blocks):
            x = blk(x, last_only=(i == n - 1))
        return self.ln_f(x[:, -1])  # (B, D)


def _mlp(n_in: int, hidden: int, n_out: int, layers: int = 2) -> nn.Sequential:
    """`layers` (2 or 0) hidden layers of `hidden` units with ReLU, then a linear output (paper
    appendix A: 2; 0 is a single Linear, the released code's a_m decoder and user encoder)."""
    if layers == 0:
        return nn.Sequential(nn.Linear(n_in, n_out))
    return nn.Sequential(
        nn.Linear(n_in, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, n_out)
    )


class ActionModel(nn.Module):
    """F_theta: `forward(states, user) -> (a_m, a_f)`; see the module docstring for the wiring."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.config = cfg
        self.transformer = Transformer(cfg)
        self.m_head = _mlp(cfg.embed, cfg.mlp_hidden, cfg.action_dim, cfg.m_head_layers)
        self.user_encoder = _mlp(cfg.user_dim, cfg.mlp_hidden, cfg.embed, cfg.user_layers)
        self.f_head = _mlp(2 * cfg.embed, cfg.mlp_hidden, cfg.action_dim)
        self.apply(self._init)
        # GPT-2 style: residual output projections scaled by 1/sqrt(2 * layers)
        for blk in self.transformer.blocks:
            for lin in (blk.proj, blk.out):
                nn.init.normal_(lin.weight, 0.0, INIT_STD / math.sqrt(2 * cfg.layers))

    @staticmethod
    def _init(m: nn.Module) -> None:
        if isinstance(m, nn.Linear):
            nn.init.normal_(m.weight, 0.0, INIT_STD)
            nn.init.zeros_(m.bias)
        elif isinstance(m, nn.LayerNorm):
            nn.init.ones_(m.weight)
            nn.init.zeros_(m.bias)

    def forward(self, states: torch.Tensor, user: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """states (B, T, 23) normalised, user (B, 3) in [-1, 1] -> (a_m (B, 6), a_f (B, 6)) in [-1, 1]."""
        h = self.transformer(states)  # (B, D)
        a_m = torch.tanh(self.m_head(h))  # (B, 6)
        e_u = self.user_encoder(user)  # (B, D)
        a_f = torch.tanh(self.f_head(torch.cat([h, e_u], dim=-1)))  # (B, 6)
        return a_m, a_f

    def param_groups(self) -> dict[str, list[str]]:
        """Parameter names by part: 'transformer' and 'rest' (the three MLPs)."""
        names = [n for n, _ in self.named_parameters()]
        return {
            "transformer": [n for n in names if n.startswith("transformer.")],
            "rest": [n for n in names if not n.startswith("transformer.")],
        }


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
