"""The incremental-update variants of the paper's ablation (§IV-B), looked up by name.

| name   | new data            | supervises a_f      | supervises a_m            | trainable            |
|--------|---------------------|---------------------|---------------------------|----------------------|
| ilsa   | corrected           | new                 | new + kinematic           | transformer          |
| static | (never updated)     |                     |                           | nothing              |
| A      | raw (uncorrected)   | new                 | new + kinematic           | transformer          |
| B1     | corrected           | new                 | new                       | transformer          |
| B2     | corrected           | new + kinematic     | new + kinematic           | transformer          |
| B3     | corrected           | new + 10 random kin | new + 10 random kin       | transformer          |
| B4     | corrected           | as B2, reweighted   | as B2, reweighted         | transformer          |
| C1     | corrected           | new                 | new + kinematic           | whole model          |
| C2     | corrected           | new                 | new + kinematic           | all but transformer  |

B4's weights (paper): w_new = 0.5 (|D_new| + |D_kin|) / |D_new|, w_kin = 0.5 (|D_new| + |D_kin|) / |D_kin|,
with |D| counted in data points (steps). Each ablation changes one design of ILSA and keeps the rest.

Which trajectories the caller passes: `incremental_update` takes trajectories, and the caller builds
them with `Variant.prepare(records, task, layout)`, which returns the corrected trajectory when
`uses_corrected` is true and the raw one otherwise (variant A).
"""

from __future__ import annotations

from dataclasses import dataclass

from ilsa.registry import Registry

B3_KINEMATIC_SUBSET = 10
"""Number of randomly chosen pretraining trajectories variant B3 uses (paper §IV-B)."""


@dataclass(frozen=True)
class Variant:
    """How one incremental update builds its data, supervision and trainable set."""

    name: str
    description: str
    updates: bool = True  # False: the model is never updated (static shared autonomy)
    uses_corrected: bool = True  # new data are corrected trajectories (False: raw, variant A)
    kinematic: str = "all"  # pretraining data used: "all", "none" or "subset" (B3_KINEMATIC_SUBSET trajectories)
    kinematic_supervises_f: bool = False  # pretraining data also supervise a_f (B2, B3, B4)
    reweight: bool = False  # B4's data-point-count weights
    trainable: str = "transformer"  # "transformer", "all" or "rest" (everything but the transformer)

    def prepare(self, records, task, layout):
        """The trajectory this variant learns from, built from one trial's step records."""
        from ilsa.correction import correct_trajectory, raw_trajectory

        if self.uses_corrected:
            return correct_trajectory(records, task, layout)
        return raw_trajectory(records)


VARIANTS: Registry[Variant] = Registry("variant")
for _v in (
    Variant("ilsa", "ILSA: corrected data, layered supervision, transformer-only update"),
    Variant("static", "static shared autonomy: the pretrained model, never updated", updates=False, trainable="none"),
    Variant("A", "uncorrected raw trajectories", uses_corrected=False),
    Variant("B1", "new data only, supervising a_f and a_m", kinematic="none"),
    Variant("B2", "new + pretraining data supervise a_f and a_m", kinematic_supervises_f=True),
    Variant("B3", "new + 10 random pretraining trajectories supervise a_f and a_m", kinematic="subset",
            kinematic_supervises_f=True),
    Variant("B4", "as B2, reweighted by data-point counts", kinematic_supervises_f=True, reweight=True),
    Variant("C1", "update the whole model", trainable="all"),
    Variant("C2", "freeze the transformer, update the rest", trainable="rest"),
):
    VARIANTS.register(_v.name, _v)


def get_variant(name: str) -> Variant:
    """A variant by name; an unknown name raises `UnknownNameError` listing the valid ones."""
    return VARIANTS.get(name)


def derive_variant(name: str, base: str, description: str = "", **changes) -> Variant:
    """A new variant: the updating variant `base` with some design choices changed (the fields of
    `Variant` other than name, description and updates), e.g. `derive_variant("ilsa_b2", "ilsa",
    kinematic_supervises_f=True)`. Not registered: a study protocol's own variants live in its
    `[variants.NAME]` tables (`study.session.block_variant`)."""
    from dataclasses import fields, replace

    from ilsa.exceptions import ConfigError

    start = get_variant(base)
    if not start.updates:
        raise ConfigError(f"variant {name!r}: base {base!r} never updates; derive from an updating variant")
    allowed = {f.name for f in fields(Variant)} - {"name", "description", "updates"}
    unknown = sorted(set(changes) - allowed)
    if unknown:
        raise ConfigError(f"variant {name!r}: unknown design choice(s) {', '.join(unknown)}; allowed: "
                          f"{', '.join(sorted(allowed))}")
    what = ", ".join(f"{k}={v}" for k, v in changes.items()) or "nothing changed"
    return replace(start, name=name, description=description or f"{base} with {what}", **changes)
