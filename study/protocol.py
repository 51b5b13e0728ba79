"""Study protocols: a validated TOML file per study (`protocols/user_study.toml`,
`protocols/ablation.toml`).

`load_protocol(path)` parses and validates; any problem (TOML syntax, unknown key, wrong type,
out-of-range value, unknown task/condition/variant name) raises `ConfigError` with ONE line naming
the file, the key and what is allowed, which the CLI prints with exit code 2.
"""

from __future__ import annotations

import datetime
import json
import re
import tomllib
from pathlib import Path
from typing import Any, Literal, get_args, get_origin

from pydantic import BaseModel, ConfigDict, Field, ValidationError, ValidationInfo, field_validator, model_validator

from ilsa.conditions import CONDITIONS
from ilsa.exceptions import ConfigError
from ilsa.questionnaire import LIKERT_ITEMS, LIKERT_MAX, LIKERT_MIN
from ilsa.tasks import TASKS

PAPER_TRIALS_PER_BLOCK = 4
"""Trials per condition x task (paper §IV-A: "a complete experiment consists of four interactions")."""
RELEASED_TIMEOUT_S = 300.0
"""Trial time-out [s] (the authors' released code abandons a trial after 300 s)."""

MAX_TORCH_SEED = 2**64 - 1
"""The largest seed torch.manual_seed takes (the pretraining seed reaches it as it is)."""

ABLATION_VARIANTS = ("ilsa", "static", "A", "B1", "B2", "B3", "B4", "C1", "C2")
"""Learning variants of the core issue (paper §IV-B); checked again against `ilsa.variants` when present."""


class _Model(BaseModel):
    # allow_inf_nan=False: a nan or inf float is refused as "Input should be a finite number" (before
    # any range check, which would otherwise report nan as out of range)
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


def _not_blank(v: str, info: ValidationInfo, what: str) -> str:
    """Refuse (new studies) a text of white space only, which `status`, the logs and the consent
    events would show as nothing."""
    if v and not v.strip() and _new_study(info):
        raise ValueError(f"{what} is blank (white space only); {_BLANK_HINTS[what]}")
    return v


_BLANK_HINTS = {"name": "give the study's title", "version": 'give the protocol\'s version, e.g. "1"',
                "consent_form_version": 'give the consent form\'s version, e.g. "1"',
                "description": "say what the variant changes, or leave it out (it is then described by its changes)"}


class StudySection(_Model):
    """[study]: what kind of study this is."""

    kind: Literal["user_study", "ablation"] = Field(description="user_study (paper §IV-C) or ablation (§IV-B)")
    name: str = Field(min_length=1, description="human-readable title")
    version: str = Field(default="1", min_length=1, description="protocol version, recorded in every log")
    consent_form_version: str = Field(default="1", min_length=1, description="consent form recorded at enrolment")

    @field_validator("name", "version", "consent_form_version")
    @classmethod
    def _texts(cls, v: str, info: ValidationInfo) -> str:
        return _not_blank(v, info, str(info.field_name))


class SeedsSection(_Model):
    """[seeds]: where every random choice comes from."""

    study: int = Field(default=0, ge=0, description="default study seed (`init --seed` overrides)")
    layouts: Literal["per_participant", "shared"] = Field(
        default="per_participant",
        description="per_participant: each participant gets freshly sampled layouts; shared: everyone gets the same")


class TasksSection(_Model):
    """[tasks]: the tasks and the trial structure."""

    names: list[str] = Field(min_length=1, description="tasks in the order they are run (ilsa.tasks)")
    trials_per_block: int = Field(default=PAPER_TRIALS_PER_BLOCK, ge=1, le=50,
                                  description="trials per condition x task (paper: 4)")
    timeout_s: float = Field(default=RELEASED_TIMEOUT_S, gt=0, le=3600, description="trial time-out [s] (released code: 300)")
    order: Literal["condition_major", "task_major"] = Field(
        default="condition_major",
        description="condition_major: all tasks under the first condition, then the second; task_major: the reverse")

    @field_validator("names")
    @classmethod
    def _known_tasks(cls, v: list[str]) -> list[str]:
        for n in v:
            if n not in TASKS:
                raise ValueError(f"unknown task {n!r}; allowed: {', '.join(TASKS.names())}")
        if len(set(v)) != len(v):
            raise ValueError(f"tasks repeat: {_repeats(v)}; each task may be run once")
        return v


class GroupSection(_Model):
    """[groups.NAME]: the two conditions a group does, counterbalanced."""

    conditions: list[str] = Field(min_length=1, max_length=4, description="conditions of the group (ilsa.conditions)")

    @field_validator("conditions")
    @classmethod
    def _known_conditions(cls, v: list[str]) -> list[str]:
        for n in v:
            if n not in CONDITIONS:
                raise ValueError(f"unknown condition {n!r}; allowed: {', '.join(CONDITIONS.names())}")
        if len(set(v)) != len(v):
            raise ValueError(f"conditions repeat: {_repeats(v)}; each condition may be listed once")
        return v


def _new_study(info: ValidationInfo) -> bool:
    """Whether the rules for a new study apply: they do unless the protocol is an existing study's
    copy being reopened (`load_protocol(..., new_study=False)`), which was valid when the study was
    made and must still open, be analysed and resume."""
    return bool((info.context or {}).get("new_study", True))


def _repeats(v: list[str]) -> str:
    return ", ".join(repr(n) for n in dict.fromkeys(n for n in v if v.count(n) > 1))


class AllocationSection(_Model):
    """[allocation]: the pre-generated permuted-block allocation table."""

    block_size: int = Field(default=4, ge=1, le=64,
                            description="permuted block size; a multiple of the number of group x order cells")
    slots: int = Field(default=40, ge=1, le=10000, description="table length (maximum enrolments)")


class QuestionnaireSection(_Model):
    """[questionnaire]: the Likert items asked after the last trial of each condition x task."""

    items: list[str] = Field(default_factory=lambda: list(LIKERT_ITEMS), min_length=1,
                             description="item keys (ilsa.questionnaire.LIKERT_ITEMS)")
    after_trial: int = Field(default=PAPER_TRIALS_PER_BLOCK, ge=1, description="asked after this trial (paper: 4)")
    scale: list[int] = Field(default_factory=lambda: [LIKERT_MIN, LIKERT_MAX], description="Likert range (paper: 1..7)")

    @field_validator("items")
    @classmethod
    def _known_items(cls, v: list[str], info: ValidationInfo) -> list[str]:
        for n in v:
            if n not in LIKERT_ITEMS:
                raise ValueError(f"unknown Likert item {n!r}; allowed: {', '.join(LIKERT_ITEMS)}")
        if len(set(v)) != len(v) and _new_study(info):
            raise ValueError(f"Likert items repeat: {_repeats(v)}; each item may be asked once")
        return v

    @field_validator("scale")
    @classmethod
    def _paper_scale(cls, v: list[int]) -> list[int]:
        if list(v) != [LIKERT_MIN, LIKERT_MAX]:
            raise ValueError(f"scale must be [{LIKERT_MIN}, {LIKERT_MAX}] (ilsa.questionnaire), got {list(v)}")
        return v


class ModelSection(_Model):
    """[model]: which model configuration, training recipe and update variant the study uses."""

    config: str = Field(default="default", min_length=1, description="named model config (ilsa.model.MODEL_CONFIGS)")
    train_config: str = Field(default="default", min_length=1,
                              description="named training recipe (ilsa.training.TRAIN_CONFIGS)")
    update_variant: str = Field(default="ilsa", description="variant used under the `ilsa` condition")

    @field_validator("config")
    @classmethod
    def _known_model(cls, v: str) -> str:
        return _check_name(v, "ilsa.model", "MODEL_CONFIGS", "model config")

    @field_validator("train_config")
    @classmethod
    def _known_train(cls, v: str) -> str:
        return _check_name(v, "ilsa.training", "TRAIN_CONFIGS", "train config")

    @field_validator("update_variant")
    @classmethod
    def _known_variant(cls, v: str, info: ValidationInfo) -> str:
        if v in _custom_variants(info):
            return v  # a protocol's own variant always updates (its base does)
        allowed = _variant_names() + _custom_variants(info)
        if v not in allowed:
            raise ValueError(f"unknown variant {v!r}; allowed: {', '.join(allowed)}")
        updating = _variant_names(updating=True) + _custom_variants(info)
        if v not in updating and _new_study(info):
            raise ValueError(f"variant {v!r} never updates the model; allowed: {', '.join(updating)} "
                             "(for no updates use the `static` condition)")
        return v


def _check_name(v: str, module: str, attr: str, what: str) -> str:
    try:
        reg = getattr(__import__(module, fromlist=[attr]), attr)
    except (ImportError, AttributeError):
        return v  # the learning core is not installed: checked when it is used
    if v not in reg:
        raise ValueError(f"unknown {what} {v!r}; allowed: {', '.join(reg.names())}")
    return v


class PretrainSection(_Model):
    """[pretrain]: the budget for pretraining the base models at `init`."""

    steps: int | None = Field(default=None, ge=1, le=1_000_000,
                              description="gradient steps; unset = the training recipe's pretrain_steps")
    batch_size: int | None = Field(default=None, ge=1, le=100_000, description="unset = the recipe's (released: 100)")
    n_trajectories: int = Field(default=50, ge=1, le=100_000, description="kinematic trajectories per task (released: 50)")
    seed: int = Field(default=0, ge=0, le=MAX_TORCH_SEED, description="pretraining seed (data and weights)")


class FinetuneSection(_Model):
    """[finetune]: the budget of each incremental update."""

    epochs: int = Field(default=10, ge=0, le=10_000, description="epochs per update (paper: 10)")
    after_last_trial: bool | None = Field(
        default=None, description="also update after a block's last trial, whose model no trial uses "
                                  "(unset: no for an ablation, yes for a user study, as before this key)")


GROUP_NAME = r"[A-Za-z][A-Za-z0-9_-]{0,15}"
"""What a user study's group may be called ([groups.NAME])."""
VARIANT_NAME = r"[A-Za-z][A-Za-z0-9_-]{0,31}"
"""What a protocol's own variant may be called (it names folders of the ablation's logs)."""
RESERVED_NAMES = frozenset({"CON", "PRN", "AUX", "NUL", *(f"COM{i}" for i in range(1, 10)),
                            *(f"LPT{i}" for i in range(1, 10))})
"""Names no folder may have on Windows."""


class VariantSpec(_Model):
    """[variants.NAME]: a protocol's own learning variant: a built-in updating variant (`base`) with
    some of its design choices changed (`ilsa.variants.Variant`), and optionally its own epochs."""

    base: str = Field(description="the updating variant of ilsa.variants it starts from")
    description: str = Field(default="", description="what it changes, recorded with the study")
    uses_corrected: bool | None = Field(default=None, description="learn from corrected (true) or raw trajectories")
    kinematic: Literal["all", "none", "subset"] | None = Field(default=None, description="pretraining data used")
    kinematic_supervises_f: bool | None = Field(default=None, description="pretraining data also supervise a_f")
    reweight: bool | None = Field(default=None, description="B4's data-point-count weights")
    trainable: Literal["transformer", "all", "rest"] | None = Field(default=None, description="what the update trains")
    epochs: int | None = Field(default=None, ge=1, le=10_000,
                               description="epochs per update (unset: [finetune] epochs)")

    @field_validator("description")
    @classmethod
    def _described(cls, v: str, info: ValidationInfo) -> str:
        return _not_blank(v, info, "description")

    @model_validator(mode="before")
    @classmethod
    def _a_table(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            raise ValueError('a variant is a table ([variants.NAME] with base = "ilsa" and the choices it changes)')
        return data

    @field_validator("base")
    @classmethod
    def _updating_base(cls, v: str) -> str:
        updating = _variant_names(updating=True)
        if v not in updating:
            raise ValueError(f"base {v!r} is not a built-in variant that updates; allowed: {', '.join(updating)}")
        return v

    def changes(self) -> dict[str, Any]:
        """The design choices it changes (set keys other than base, description and epochs)."""
        return {k: v for k, v in self.model_dump().items()
                if v is not None and k not in ("base", "description", "epochs")}


def _custom_variants(info: ValidationInfo) -> list[str]:
    """The names of the protocol's own variants ([variants.NAME]), put in the context by parse_protocol."""
    return list((info.context or {}).get("custom_variants", ()))


class SimSection(_Model):
    """[sim]: simulator settings (ilsa.sim.SimConfig)."""

    physics_dt: float = Field(default=0.002, gt=0, le=0.05, description="physics step [s] (reference facts §3: 2 ms)")
    control_dt: float = Field(default=0.05, gt=0, le=1.0, description="control period [s] (20 Hz)")

    @model_validator(mode="after")
    def _ratio(self, info: ValidationInfo) -> SimSection:
        if self.control_dt < self.physics_dt:
            raise ValueError(f"control_dt {self.control_dt} must be >= physics_dt {self.physics_dt}")
        if not _new_study(info):
            return self
        from ilsa.sim.env import SimConfig  # the simulator's own check (MuJoCo's import: ~0.1 s)

        try:
            SimConfig(physics_dt=self.physics_dt, control_dt=self.control_dt)
        except ConfigError as e:
            raise ValueError(str(e)) from None
        return self


class LoggingSection(_Model):
    """[logging]: trial logs."""

    rerun: bool = Field(default=True, description="also write a Rerun .rrd per trial")
    flush_interval_s: float = Field(default=0.5, gt=0, le=1.0,
                                    description="wall time between MCAP flushes [s] (a kill loses at most this)")
    compression: Literal["zstd", "lz4", "none"] = Field(default="zstd", description="MCAP chunk compression")


class AblationSection(_Model):
    """[ablation]: the ablation design (paper §IV-B)."""

    experiments: int = Field(default=5, ge=1, le=100, description="experiments per variant (paper: 5)")
    variants: list[str] = Field(min_length=1, description="learning variants compared")
    interleave: Literal["random", "fixed"] = Field(
        default="random", description="random: the variant order is shuffled per experiment (paper: randomized, interleaved)")

    @field_validator("variants")
    @classmethod
    def _known_variants(cls, v: list[str], info: ValidationInfo) -> list[str]:
        allowed = _variant_names() + _custom_variants(info)
        for n in v:
            if n not in allowed:
                raise ValueError(f"unknown variant {n!r}; allowed: {', '.join(allowed)}")
        if len(set(v)) != len(v):
            raise ValueError(f"variants repeat: {_repeats(v)}; each variant may be listed once")
        return v


def _variant_names(updating: bool = False) -> list[str]:
    """The variant names; `updating`: only those that update the model (not `static`)."""
    try:
        from ilsa.variants import VARIANTS  # type: ignore[attr-defined]

        return [n for n in VARIANTS.names() if not updating or VARIANTS.get(n).updates]
    except (ImportError, AttributeError):
        return [n for n in ABLATION_VARIANTS if not updating or n != "static"]


def _group_order_cells(groups: dict[str, GroupSection]) -> list[tuple[str, tuple[str, ...]]]:
    """(group, condition order) per group: its listed order and, for two or more conditions, the
    reverse (counterbalancing)."""
    cells: list[tuple[str, tuple[str, ...]]] = []
    for g, sec in groups.items():
        order = tuple(sec.conditions)
        cells.append((g, order))
        if len(order) > 1 and order[::-1] != order:
            cells.append((g, order[::-1]))
    return cells


class Protocol(_Model):
    """A whole study protocol."""

    study: StudySection
    seeds: SeedsSection = SeedsSection()
    tasks: TasksSection
    groups: dict[str, GroupSection] = Field(default_factory=dict)
    allocation: AllocationSection = AllocationSection()
    questionnaire: QuestionnaireSection = QuestionnaireSection()
    model: ModelSection = ModelSection()
    pretrain: PretrainSection = PretrainSection()
    finetune: FinetuneSection = FinetuneSection()
    sim: SimSection = SimSection()
    logging: LoggingSection = LoggingSection()
    ablation: AblationSection | None = None
    variants: dict[str, VariantSpec] = Field(default_factory=dict)

    @field_validator("variants")
    @classmethod
    def _new_names(cls, v: dict[str, VariantSpec], info: ValidationInfo) -> dict[str, VariantSpec]:
        seen: dict[str, str] = {}
        for name in v:
            if not re.fullmatch(VARIANT_NAME, name) or name.upper() in RESERVED_NAMES:
                raise ValueError(f"[variants.{name}]: a variant's name starts with a letter and has at most 32 "
                                 "letters, digits, _ or - (it names folders of the logs; not a reserved device name)")
            if name.casefold() in seen:  # folders of names that differ in case only collide on some systems
                raise ValueError(f"[variants.{name}] and [variants.{seen[name.casefold()]}] differ only in case; "
                                 "give them names that differ otherwise")
            seen[name.casefold()] = name
        if not _new_study(info):
            return v  # a study made before a built-in of that name came still opens
        builtin = {n.casefold(): n for n in _variant_names()}
        conditions = {n.casefold(): n for n in CONDITIONS.names()}
        for name in v:
            if name.casefold() in builtin:
                raise ValueError(f"[variants.{name}]: {builtin[name.casefold()]!r} is a built-in variant's name "
                                 f"(ilsa.variants); give the protocol's own variant another name (built in: "
                                 f"{', '.join(builtin.values())})")
            if name.casefold() in conditions:  # "ilsa vs teleop" in a report would read as teleoperation
                raise ValueError(f"[variants.{name}]: {conditions[name.casefold()]!r} is a study condition's name; "
                                 f"give the protocol's own variant another name (conditions: {', '.join(CONDITIONS.names())})")
        return v

    @field_validator("groups", mode="before")
    @classmethod
    def _group_names(cls, v: Any) -> Any:
        for name in v if isinstance(v, dict) else ():  # not a table: the type check says so
            if not re.fullmatch(GROUP_NAME, name):
                raise ValueError(f"{_table_header('groups', name)}: a group's name starts with a letter and has "
                                 f"at most 16 letters, digits, _ or - (got {name!r})")
        return v

    @field_validator("groups")
    @classmethod
    def _distinct_groups(cls, v: dict[str, GroupSection], info: ValidationInfo) -> dict[str, GroupSection]:
        if not _new_study(info):
            return v
        seen: dict[tuple[str, ...], str] = {}
        for g, sec in v.items():
            key = tuple(sorted(sec.conditions))  # both orders are cells anyway: the set is what counts
            if key in seen:
                raise ValueError(
                    f"groups {seen[key]!r} and {g!r} have the same conditions {sorted(sec.conditions)}; "
                    "each group must compare a different set of conditions")
            seen[key] = g
        return v

    @field_validator("groups", "ablation")
    @classmethod
    def _applies_to_kind(cls, v: Any, info: ValidationInfo) -> Any:
        if not _new_study(info):
            return v
        kind = info.data["study"].kind if "study" in info.data else None
        if info.field_name == "ablation" and v is not None and kind == "user_study":
            raise ValueError('the [ablation] table applies only to ablation protocols (study.kind = "ablation"); '
                             "this is a user_study")
        if info.field_name == "groups" and v and kind == "ablation":
            raise ValueError('[groups.NAME] tables apply only to user_study protocols (study.kind = "user_study"); '
                             f"this is an ablation (got groups {', '.join(v)})")
        return v

    @field_validator("allocation")
    @classmethod
    def _whole_blocks(cls, v: AllocationSection, info: ValidationInfo) -> AllocationSection:
        study, groups = info.data.get("study"), info.data.get("groups") or {}
        cells = len(_group_order_cells(groups))
        if cells and v.block_size % cells:
            return v  # the block size itself is wrong: `_consistent` says so
        if study is not None and study.kind == "user_study" and v.slots % v.block_size and _new_study(info):
            raise ValueError(f"allocation.slots {v.slots} must be a multiple of allocation.block_size {v.block_size} "
                             "(whole permuted blocks; a cut block leaves some group x order cells short)")
        return v

    @model_validator(mode="after")
    def _consistent(self, info: ValidationInfo) -> Protocol:
        if self.study.kind == "user_study":
            if not self.groups:
                raise ValueError("a user_study needs at least one [groups.NAME] table")
            cells = len(self.allocation_cells())
            if self.allocation.block_size % cells:
                raise ValueError(
                    f"allocation.block_size {self.allocation.block_size} must be a multiple of the "
                    f"{cells} group x order cells")
            if self.questionnaire.after_trial > self.tasks.trials_per_block:
                n = self.tasks.trials_per_block
                raise ValueError(
                    f"questionnaire.after_trial {self.questionnaire.after_trial} is after the last trial of a "
                    f"block (tasks.trials_per_block {n}); allowed: 1..{n} (set after_trial with trials_per_block)")
        else:
            if self.ablation is None:
                raise ValueError("an ablation study needs an [ablation] table")
        return self

    def allocation_cells(self) -> list[tuple[str, tuple[str, ...]]]:
        """The (group, condition order) cells the allocation table balances.

        Each group contributes its conditions in the listed order and reversed (counterbalancing);
        a one-condition group contributes one cell. Ablation studies have one cell.
        """
        if self.study.kind == "ablation":
            assert self.ablation is not None
            return [("ablation", tuple(self.ablation.variants))]
        return _group_order_cells(self.groups)

    def updates_after_last_trial(self) -> bool:
        """Whether an updating block's model is also updated after its last trial. That model is
        never used by a trial of the session, so the shipped protocols skip the update; unset, a
        user study makes it (the behaviour of studies made before `[finetune] after_last_trial`)."""
        if self.finetune.after_last_trial is not None:
            return self.finetune.after_last_trial
        return self.study.kind != "ablation"


def _table_header(table: str, name: str) -> str:
    """The TOML header of the table `name` of `table` as one writes it: `[groups.G1]`,
    `[groups."1 bad"]` (a name that is no bare key is quoted)."""
    return f"[{table}.{name if re.fullmatch(r'[A-Za-z0-9_-]+', name) else json.dumps(name, ensure_ascii=False)}]"


def _loc(loc: tuple[Any, ...]) -> str:
    return ".".join(str(p) for p in loc if not (isinstance(p, str) and p in ("function-after", "function-before")))


def _allowed_keys(loc: tuple[Any, ...]) -> list[str]:
    """The keys allowed in the table that holds the unknown key at `loc`."""
    model: Any = Protocol
    parts = loc[:-1]
    i = 0
    while i < len(parts):
        field = model.model_fields.get(parts[i])
        if field is None:
            return []
        ann = field.annotation
        if get_origin(ann) is dict:  # [groups.NAME], [variants.NAME]: skip the name
            model, i = get_args(ann)[1], i + 2
            continue
        model = next((a for a in (ann, *get_args(ann)) if isinstance(a, type) and issubclass(a, BaseModel)), None)
        if model is None:
            return []
        i += 1
    return list(model.model_fields)


def _shown(v: Any) -> str:
    """A value as an error names it: repr, but a table and an unquoted TOML date or time as such."""
    if isinstance(v, dict):
        return "a table"
    if isinstance(v, (datetime.date, datetime.time)):  # `version = 2025-04-01` without quotes
        kind = "date-time" if isinstance(v, datetime.datetime) else type(v).__name__
        return f"the {kind} {v.isoformat()}, unquoted"
    return repr(v)


def _one_line(path: Path, err: ValidationError) -> str:
    e = err.errors()[0]
    loc = tuple(e.get("loc", ()))
    key = _loc(loc)
    typ = e.get("type", "")
    if typ == "extra_forbidden":
        allowed = _allowed_keys(loc)
        return f"protocol {path}: unknown key {key!r}; allowed: {', '.join(allowed) or '(none)'}"
    if typ == "missing":
        return f"protocol {path}: missing key {key!r}"
    msg = str(e.get("msg", "invalid value")).replace("Value error, ", "")
    if typ == "dict_type":  # [groups.NAME], [variants.NAME]: pydantic's "a valid dictionary"
        msg = f"Input should be a table of [{key}.NAME] tables"
    elif typ == "model_type":  # pydantic's "a valid dictionary or instance of SimSection"
        msg = f"Input should be a table ({_table_header(*map(str, loc)) if len(loc) == 2 else f'[{key}]'})"
    got = e.get("input")
    # a rule's input is the whole table it checks (not shown); its message names what it relates
    got_s = "" if (isinstance(got, dict) and typ == "value_error") or "got " in msg else f" (got {_shown(got)})"
    if not key:  # a rule across tables: its message names the keys it relates
        return f"protocol {path}: {msg}{got_s}".replace("\n", " ")
    return f"protocol {path}: key {key!r}: {msg}{got_s}".replace("\n", " ")


def parse_protocol(data: dict, source: str | Path = "<protocol>", new_study: bool = True) -> Protocol:
    """Validate an already-parsed TOML mapping; raises ConfigError (one line) on any problem.
    `new_study=False` (an existing study's copy) skips the rules added for new studies since it
    may have been made (see `_new_study`)."""
    own = data.get("variants") if isinstance(data, dict) else None
    custom = [n for n in own if isinstance(n, str)] if isinstance(own, dict) else []
    try:
        return Protocol.model_validate(data, context={"new_study": new_study, "custom_variants": custom})
    except ValidationError as err:
        raise ConfigError(_one_line(Path(source), err)) from None


def load_protocol(path: str | Path, new_study: bool = True) -> Protocol:
    """Read and validate a protocol TOML file; raises ConfigError (one line) naming file and key.
    `new_study=False` for the copy inside an existing study (`open_study`)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"protocol {path}: file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"protocol {path}: cannot read ({e.__class__.__name__})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"protocol {path}: invalid TOML: {e}".replace("\n", " ")) from None
    return parse_protocol(data, path, new_study)


def protocol_dict(p: Protocol) -> dict:
    """The protocol as a plain JSON-able dict (for hashing and recording)."""
    return p.model_dump(mode="json")


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):  # a TOML basic string: JSON's escapes are TOML's, plus DEL, which TOML also escapes
        return json.dumps(v, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise ConfigError(f"cannot write {type(v).__name__} value {v!r} to a protocol TOML")


def protocol_toml(p: Protocol, header: str = "") -> str:
    """The protocol as TOML text that `load_protocol` reads back to an equal protocol.

    Unset optional keys (None) are left out, so they take their defaults again on reading.
    """
    lines = [f"# {line}" for line in header.splitlines()]

    def table(name: str, d: dict) -> None:
        scalars = {k: v for k, v in d.items() if v is not None and not isinstance(v, dict)}
        lines.append(f"\n[{name}]")
        lines.extend(f"{k} = {_toml_value(v)}" for k, v in scalars.items())
        for k, v in d.items():
            if isinstance(v, dict):
                table(f"{name}.{k}", v)

    for name, d in protocol_dict(p).items():
        if d is None:
            continue
        if name in ("groups", "variants"):
            for g, sec in d.items():
                table(f"{name}.{g}", sec)
            continue
        table(name, d)
    return "\n".join(lines).lstrip("\n") + "\n"
