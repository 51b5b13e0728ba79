"""The study-directory layout, in one place.

    DIR/
      protocol.toml              copy of the protocol the study was initialised with
      study.json                 study record: protocol SHA-256, seed, allocation SHA-256, base models
      allocation.json            the pre-generated allocation table (its SHA-256 is in study.json)
      audit.jsonl                append-only, hash-chained audit trail (study.audit)
      audit.head                 seq and hash of the trail's last event (atomic), so a cut trail is refused
      manifest.jsonl             SHA-256 of every completed file (study.manifest)
      audit.jsonl.torn, manifest.jsonl.torn   only after a crash cut an append: its bytes, moved aside
      .study.lock                flock serialising enrolments (the allocation draws)
      models/base/<task>.pt      pretrained base models
      participants/<ID>/
        state.json               session state (atomic), what `--resume` continues from
        .session.lock            flock of the process running the session (its PID while it runs)
        models/<cond>-<task>/update<k>.pt   checkpoint after the k-th update (atomic)
        trials/<cond>/<task>/trial<k>.mcap  one MCAP log per trial (+ trial<k>.rrd, Rerun)
        trials/<cond>/<task>/trial<k>.aborted<n>.mcap   an interrupted attempt, kept (+ its .rrd)
        questionnaires/<cond>-<task>.mcap   Likert answers
        questionnaires/<cond>-<task>.aborted<n>.mcap.partial   a questionnaire stopped part-way, kept
      private/identities.json    optional; names <-> IDs, owner-only (0600); never in any log

An ablation's runs put the experiment in front: trials/exp<e>/<variant>/<task>/trial<k>.mcap and
models/exp<e>-<variant>-<task>/update<k>.pt (`StudyPaths.trial_dir`, `session.model_dir_name`).
"""

from __future__ import annotations

import os
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path

from ilsa.exceptions import ConfigError, StudyError

PARTICIPANT_ID_RE = re.compile(r"\AP[0-9A-HJ-NP-Z]{6}\Z")
"""Pseudonymous IDs: "P" + 6 characters of an unambiguous alphabet (no I, O). `\Z`, not `$`,
which would let a trailing newline through (`--id $'P3KX7QF\n'` made a second folder)."""


@dataclass(frozen=True)
class StudyPaths:
    """Paths inside one study directory."""

    root: Path

    @property
    def protocol(self) -> Path:
        return self.root / "protocol.toml"

    @property
    def study(self) -> Path:
        return self.root / "study.json"

    @property
    def allocation(self) -> Path:
        return self.root / "allocation.json"

    @property
    def audit(self) -> Path:
        return self.root / "audit.jsonl"

    @property
    def manifest(self) -> Path:
        return self.root / "manifest.jsonl"

    @property
    def lock(self) -> Path:
        return self.root / ".study.lock"

    @property
    def base_models(self) -> Path:
        return self.root / "models" / "base"

    def base_model(self, task: str) -> Path:
        return self.base_models / f"{task}.pt"

    @property
    def participants(self) -> Path:
        return self.root / "participants"

    def participant(self, pid: str) -> Path:
        if not PARTICIPANT_ID_RE.match(pid):
            raise StudyError(f"participant ID {pid!r} is not of the form P + 6 characters (e.g. P7K2M9Q)")
        return self.participants / pid

    def state(self, pid: str) -> Path:
        return self.participant(pid) / "state.json"

    def model_dir(self, pid: str, condition: str, task: str) -> Path:
        return self.participant(pid) / "models" / f"{condition}-{task}"

    def update_checkpoint(self, pid: str, condition: str, task: str, k: int) -> Path:
        return self.model_dir(pid, condition, task) / f"update{k}.pt"

    def trial_dir(self, pid: str, condition: str, task: str, experiment: int | None = None) -> Path:
        base = self.participant(pid) / "trials"
        if experiment is not None:
            base = base / f"exp{experiment}"
        return base / condition / task

    def trial_mcap(self, pid: str, condition: str, task: str, trial: int, experiment: int | None = None) -> Path:
        return self.trial_dir(pid, condition, task, experiment) / f"trial{trial}.mcap"

    def questionnaire(self, pid: str, condition: str, task: str) -> Path:
        return self.participant(pid) / "questionnaires" / f"{condition}-{task}.mcap"

    @property
    def private(self) -> Path:
        return self.root / "private"

    @property
    def identities(self) -> Path:
        return self.private / "identities.json"

    def rel(self, path: Path) -> str:
        """`path` relative to the study root, with forward slashes (as stored in the manifest)."""
        return Path(path).resolve().relative_to(self.root.resolve()).as_posix()


def rrd_for(mcap_path: Path) -> Path:
    """The Rerun recording that accompanies a trial's MCAP log."""
    return Path(mcap_path).with_suffix(".rrd")


def study_paths(root: str | Path, must_exist: bool = True) -> StudyPaths:
    """`StudyPaths` for `root`; with `must_exist`, a directory without study.json is an error."""
    p = StudyPaths(Path(root))
    if must_exist and not p.study.exists():
        if half_made_note(root):
            raise StudyError(f"{root} is not a study yet{half_made_note(root)}")
        if p.audit.exists() or p.participants.is_dir():
            raise StudyError(f"{root} holds a study whose study.json is missing (audit.jsonl or participants/ are there); "
                             "restore it from a backup: its seed and hashes are also in audit.jsonl's study_created "
                             "and allocation_generated events")
        raise StudyError(f"{root} is not a study directory (no study.json); create one with `ilsa-study init`")
    return p


INIT_FILES = frozenset({"protocol.toml", "allocation.json", "audit.jsonl", "audit.head", "manifest.jsonl", "models",
                        ".study.lock"})
"""What `init` writes before study.json, its last file."""


def half_made_note(root: str | Path) -> str:
    """' (...)' explaining a folder that holds only what an init killed before its end wrote (no
    study.json, no participant), or '' for any other folder."""
    p = Path(root)
    names = {c.name for c in p.iterdir()} if p.is_dir() else set()
    if names and not (p / "study.json").exists() and names <= INIT_FILES:
        return (" (it holds only the start of a study, what init writes before study.json: an init or ablation "
                "killed before its end, or a study without participants that lost its study.json; no participant "
                "data are in it, so it can be deleted and the command run again)")
    return ""



def check_output_folder(path: Path, flag: str) -> None:
    """Refuse, in one line (ConfigError, exit 2), an output path whose folder cannot take a new
    file: a path through a file, or a folder this user may not write in. The nearest existing
    folder is tried with a throwaway file (left nowhere), so that a folder refusing even root, such
    as /proc, is caught before any work; the missing folders below it are created on writing."""
    _check_folder_takes_files(Path(path).parent, path, flag)


def check_output_dir(path: Path, flag: str) -> None:
    """`check_output_folder` for a folder the command creates or writes into: the folder itself, or
    the nearest existing one above it, must take a new file (ConfigError, exit 2)."""
    _check_folder_takes_files(Path(path), path, flag)


def _check_folder_takes_files(parent: Path, path: Path, flag: str) -> None:
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise ConfigError(f"{flag} {path} lies under {parent}, which is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError(f"{flag} {path}: the folder {parent} is not writable")
    try:
        tempfile.NamedTemporaryFile(dir=parent, prefix=".ilsa-write-check-").close()
    except OSError as e:
        raise ConfigError(f"{flag} {path}: the folder {parent} refuses a new file "
                          f"({e.strerror or type(e).__name__})") from None


def check_output_file(path: Path, flag: str, example: str = "out.file") -> None:
    """`check_output_folder`, and an existing folder at `path` itself is refused too."""
    if Path(path).is_dir():
        raise ConfigError(f"{flag} {path} is a folder; give a file path (e.g. {Path(path) / example})")
    if Path(path).exists() and not Path(path).is_file():  # written by a rename, which would replace it
        raise ConfigError(f"{flag} {path} is not a regular file (a device, pipe or socket); give a file path "
                          f"(e.g. {example})")
    check_output_folder(path, flag)
