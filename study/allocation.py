"""The allocation table: generated ahead of time with permuted blocks from a seed, its SHA-256
recorded, consumed strictly in order (each draw is an audit event).

A *cell* is a (group, condition order) pair, e.g. ("G1", ("ilsa", "teleop")). Each block of
`block_size` slots holds every cell `block_size / n_cells` times in a random order, so after any
complete block the groups and orders are exactly balanced.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass

import numpy as np

from ilsa.exceptions import ConfigError, DataError, StudyError
from ilsa.atomic import canonical_json


@dataclass(frozen=True)
class Slot:
    """One row of the allocation table."""

    index: int  # 0-based position in the table (= enrolment order)
    block: int  # permuted-block number
    group: str
    order: tuple[str, ...]  # conditions in the order this participant does them

    def to_dict(self) -> dict:
        return {"index": self.index, "block": self.block, "group": self.group, "order": list(self.order)}


def generate_table(cells: list[tuple[str, tuple[str, ...]]], slots: int, block_size: int, seed: int) -> list[Slot]:
    """A permuted-block table of `slots` rows (whole blocks are generated, then cut to `slots`).

    Block b is a permutation, drawn by `default_rng(SeedSequence([seed, b]))`, of the cells
    repeated `block_size // len(cells)` times.
    """
    if not cells:
        raise ConfigError("allocation needs at least one cell")
    if block_size % len(cells):
        raise ConfigError(f"block_size {block_size} is not a multiple of the {len(cells)} cells")
    if slots < 1:
        raise ConfigError(f"slots must be >= 1, got {slots}")
    reps = block_size // len(cells)
    table: list[Slot] = []
    b = 0
    while len(table) < slots:
        rng = np.random.default_rng(np.random.SeedSequence([seed, b]))
        block = [c for c in cells for _ in range(reps)]
        for k in rng.permutation(len(block)):
            if len(table) == slots:
                break
            g, order = block[int(k)]
            table.append(Slot(len(table), b, g, tuple(order)))
        b += 1
    return table


def table_to_json(table: list[Slot], seed: int, block_size: int) -> dict:
    return {"seed": seed, "block_size": block_size, "slots": [s.to_dict() for s in table]}


def table_sha256(doc: dict) -> str:
    """SHA-256 of the canonical JSON of the table document."""
    return hashlib.sha256(canonical_json(doc).encode("utf-8")).hexdigest()


def table_from_json(doc: dict) -> list[Slot]:
    try:
        return [Slot(int(s["index"]), int(s["block"]), str(s["group"]), tuple(s["order"])) for s in doc["slots"]]
    except (KeyError, TypeError, ValueError) as e:
        raise DataError(f"allocation table is malformed ({e.__class__.__name__}: {e})") from None


def load_table(path, expected_sha256: str | None = None) -> list[Slot]:
    """Read the table; with `expected_sha256`, a changed table raises DataError."""
    try:
        doc = json.loads(open(path, encoding="utf-8").read())
    except (OSError, json.JSONDecodeError) as e:
        raise DataError(f"cannot read the allocation table {path}: {e}") from None
    if expected_sha256 is not None and table_sha256(doc) != expected_sha256:
        raise DataError(f"allocation table {path} does not match its recorded SHA-256")
    return table_from_json(doc)


def next_slot(table: list[Slot], drawn: int) -> Slot:
    """The slot for the next enrolment, given how many were drawn; StudyError when exhausted."""
    if drawn >= len(table):
        raise StudyError(f"the allocation table is exhausted ({len(table)} slots); a new study is needed")
    return table[drawn]


def balance(table: list[Slot]) -> dict[tuple[str, tuple[str, ...]], int]:
    """Count of each cell in `table`."""
    out: dict[tuple[str, tuple[str, ...]], int] = {}
    for s in table:
        out[(s.group, s.order)] = out.get((s.group, s.order), 0) + 1
    return out
