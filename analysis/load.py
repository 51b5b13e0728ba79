"""Study logs -> long DataFrames (one row per trial; one row per Likert answer).

Reads only the MCAP logs of a study directory, through the reader API of `study.logs.mcap_log`
(`iter_trial_logs`, `read_trial(path, recover=True)`, `read_questionnaires` and its message
converters). An intact log is read through its MCAP index (`read_indexed`: every chunk is
decompressed and CRC-checked, and so is the whole data section where the log records its CRC,
then only the metadata and summary messages are decoded); a log
without a usable index goes through the platform's recovering reader. Nothing is dropped
silently: every file or answer left out gets an `Exclusion` with its reason (truncated, damaged,
unreadable, aborted attempt, duplicate, invalid answer), and every file that was read only after
recovery (lost footer/index) is listed in `recovered`.
"""

from __future__ import annotations

import io
import json
import math
import os
import struct
import zlib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import pandas as pd

from ilsa.exceptions import ConfigError, DataError
from ilsa.questionnaire import parse_likert

TRIAL_COLUMNS: list[str] = [
    "participant",
    "group",
    "condition",
    "task",
    "trial",
    "completion_time_s",
    "success",
    "overrides",
    "pauses",
    "contacts",
    "pause_steps",
    "override_steps",
    "timed_out",
    "study_kind",
    "variant",
    "experiment",
    "layout",
    "seed",
    "model_hash",
    "software_version",
    "environment",
    "operator_kind",
    "simulated",
    "recovered",
    "steps",
    "file",
]
"""Columns of `trials.csv`, in order (documented in `analysis.codebook`)."""

LIKERT_COLUMNS: list[str] = ["participant", "group", "condition", "task", "item", "response", "simulated"]
"""Columns of `likert.csv`, in order."""

REQUIRED_METADATA = ("condition", "task", "trial")
REQUIRED_SUMMARY = ("completion_time_s", "success")
SIMULATED_OPERATOR = "simulated"
"""`operator_kind` of the simulated participant (ilsa.operators.simulated.OPERATOR_KIND); used only
when a log lacks the `simulated` flag."""

USER_STUDY, ABLATION = "user_study", "ablation"
ABORTED_MARK = ".aborted"
"""Infix of an interrupted attempt's file name (study.paths: trial<k>.aborted<n>.mcap)."""


@dataclass(frozen=True)
class Exclusion:
    """A file (or an answer in it) left out of the analysis, and why."""

    path: str  # relative to the study directory when inside it
    reason: str


@dataclass
class LoadedStudy:
    """The study's data as long DataFrames plus what was left out."""

    trials: pd.DataFrame  # TRIAL_COLUMNS, one row per included trial
    likert: pd.DataFrame  # LIKERT_COLUMNS, one row per included answer
    exclusions: list[Exclusion] = field(default_factory=list)
    recovered: list[str] = field(default_factory=list)  # included files whose index was lost or damaged (read by a scan)
    n_files: int = 0  # trial log files found
    variant_descriptions: dict[str, str] = field(default_factory=dict)  # a protocol's own variants, from their logs


def _rel(path: Path, root: Path) -> str:
    """`path` relative to the study directory `root`: as found under it (a participant's folder may
    be a link to another disk, and its logs are still where the platform keeps them), else after
    resolving both, else as given."""
    try:
        return str(Path(path).relative_to(root))
    except ValueError:
        pass
    try:
        return str(Path(path).resolve().relative_to(root.resolve()))
    except ValueError:
        return str(path)


def _layout_text(layout: Any) -> str | None:
    """The layout as one CSV cell: strings and numbers as is, dicts/lists as sorted JSON."""
    if layout is None or layout == {} or layout == "":
        return None
    if isinstance(layout, (str, int)):
        return str(layout)
    return json.dumps(layout, sort_keys=True, default=str)


ENVIRONMENT_KEYS = ("python", "numpy", "torch", "mujoco", "cpu", "machine")
"""What `study.management.run_environment` records, in the order `environment_text` writes it."""


def environment_text(env: Any) -> str | None:
    """A trial's run environment as one CSV cell, `mujoco=4.2.0; torch=...` (None in older logs)."""
    if not isinstance(env, dict) or not env:
        return None
    keys = [k for k in ENVIRONMENT_KEYS if k in env] + sorted(k for k in env if k not in ENVIRONMENT_KEYS)
    return "; ".join(f"{k}={env[k]}" for k in keys)


def platform_path(meta: dict, study_kind: str) -> str | None:
    """Where the platform keeps the log `meta` describes, relative to the study directory
    (`study.paths.StudyPaths.trial_mcap`; an ablation's cell is exp<e>/<variant>); None when the log
    names no participant (older ablation logs), so its place cannot be checked."""
    from study.paths import StudyPaths

    pid = meta.get("participant")
    if pid in (None, ""):
        return None
    ablation = study_kind == ABLATION
    experiment = meta.get("experiment") if ablation else None
    cell = (meta.get("variant") or meta["condition"]) if ablation else meta["condition"]
    return str(StudyPaths(Path()).trial_mcap(str(pid), str(cell), str(meta["task"]), int(meta["trial"]),
                                             None if experiment is None else int(experiment)))


def trial_row(log: Any, path: str) -> dict:
    """One `trials.csv` row from a TrialLog (metadata, summary, recovered, steps). Raises
    DataError naming the problem when the log cannot be used (no summary, aborted, missing keys)."""
    meta = dict(log.metadata or {})
    summary = dict(log.summary) if log.summary is not None else None
    recovered = bool(getattr(log, "recovered", False))
    aborted_event = next((text for _, text in (getattr(log, "events", None) or []) if str(text).startswith("trial aborted")), None)
    if ABORTED_MARK in Path(path).name or aborted_event:
        why = aborted_event or f"file name marked {ABORTED_MARK!r}"
        raise DataError(f"aborted attempt ({why}); kept for the record (a resumed session reruns the trial)")
    if summary is None:
        if recovered:
            n = len(getattr(log, "steps", None) or [])
            raise DataError(f"truncated: the log ends before the trial did (no summary; {n} complete steps recovered)")
        raise DataError("no trial summary: the trial was aborted or never finished")
    if summary.get("aborted") or getattr(log, "aborted", False):
        raise DataError("aborted trial (partial log of an interrupted trial; a resumed session reruns it)")
    unreadable = list(meta.get("unreadable_fields") or []) + list(summary.get("unreadable_fields") or [])
    if unreadable:
        raise DataError(f"damaged: {', '.join(unreadable)} in the log is not valid JSON; excluded")
    missing = [k for k in REQUIRED_METADATA if meta.get(k) in (None, "")]
    missing += [k for k in REQUIRED_SUMMARY if summary.get(k) is None]
    if missing:
        raise DataError(f"log lacks {', '.join(missing)}")
    study_kind = meta.get("study_kind") or (ABLATION if meta.get("experiment") is not None and not meta.get("group") else USER_STUDY)
    if study_kind not in (USER_STUDY, ABLATION):
        raise DataError(f"unknown study_kind {study_kind!r}; valid: {USER_STUDY}, {ABLATION}")
    t = float(summary["completion_time_s"])
    if not math.isfinite(t) or t < 0:
        raise DataError(f"completion_time_s {summary['completion_time_s']!r} is not a finite non-negative time")
    try:
        trial = int(meta["trial"])
    except (TypeError, ValueError):
        raise DataError(f"trial {meta['trial']!r} is not an integer") from None
    participant = meta.get("participant")
    if participant in (None, "") and study_kind == ABLATION:
        participant = f"experiment-{meta.get('experiment')}"
    if participant in (None, ""):
        raise DataError("log lacks participant")
    condition = str(meta["condition"])
    variant = meta.get("variant") or (condition if study_kind == ABLATION else None)
    experiment = meta.get("experiment")
    layout = meta.get("layout")
    steps = getattr(log, "steps", None)
    n_steps = summary.get("steps")
    if n_steps is None and steps is not None:
        n_steps = len(steps)
    return {
        "participant": str(participant),
        "group": meta.get("group") or None,
        "condition": condition,
        "task": str(meta["task"]),
        "trial": trial,
        "completion_time_s": t,
        "success": bool(summary["success"]),
        "overrides": int(summary.get("overrides", 0) or 0),
        "pauses": int(summary.get("pauses", 0) or 0),
        "contacts": int(summary.get("contacts", 0) or 0),
        "pause_steps": summary.get("pause_steps"),
        "override_steps": summary.get("override_steps"),
        "timed_out": bool(summary.get("timed_out", False)),
        "study_kind": study_kind,
        "variant": None if variant is None else str(variant),
        "variant_definition": meta.get("variant_definition"),  # not a column: read into LoadedStudy
        "home": platform_path(meta, study_kind),  # not a column: where the platform keeps this log
        "experiment": None if experiment is None else int(experiment),
        "layout": _layout_text(layout),
        "seed": meta.get("seed"),
        "model_hash": meta.get("model_hash") or None,
        "software_version": meta.get("software_version") or None,
        "environment": environment_text(meta.get("environment")),
        "operator_kind": meta.get("operator_kind") or None,
        "simulated": bool(meta["simulated"]) if meta.get("simulated") is not None else meta.get("operator_kind") == SIMULATED_OPERATOR,
        "recovered": recovered,
        "steps": None if n_steps is None else int(n_steps),
        "file": path,
    }


def trials_frame(rows: Iterable[dict]) -> pd.DataFrame:
    """A typed `trials` DataFrame (TRIAL_COLUMNS) from row dicts, sorted by study_kind, task,
    group, condition, participant/experiment and trial."""
    df = pd.DataFrame(list(rows), columns=TRIAL_COLUMNS)
    for col in ("trial", "overrides", "pauses", "contacts"):
        df[col] = df[col].astype("int64")
    for col in ("experiment", "steps", "seed", "pause_steps", "override_steps"):
        df[col] = pd.to_numeric(df[col], errors="coerce").astype("Int64")
    for col in ("success", "timed_out", "simulated", "recovered"):
        df[col] = df[col].astype(bool)
    df["completion_time_s"] = df["completion_time_s"].astype(float)
    df = df.sort_values(["study_kind", "task", "group", "condition", "experiment", "participant", "trial"], na_position="first")
    return df.reset_index(drop=True)


def likert_frame(rows: Iterable[dict]) -> pd.DataFrame:
    """A typed `likert` DataFrame (LIKERT_COLUMNS) from answer dicts."""
    df = pd.DataFrame(list(rows), columns=LIKERT_COLUMNS)
    df["response"] = df["response"].astype("int64")
    df["simulated"] = df["simulated"].astype(bool)
    return df.sort_values(["task", "group", "condition", "participant", "item"]).reset_index(drop=True)


def drop_duplicate_trials(trials: pd.DataFrame, homes: dict[str, str | None] | None = None) -> tuple[pd.DataFrame, list[Exclusion]]:
    """Keep one row per (study_kind, participant, experiment, condition, variant, task, trial): the
    one from the last file in path order; every other copy becomes an Exclusion naming the kept file.
    (Ablation trials of different variants share condition 'ilsa': the variant tells them apart.)
    `homes` (file -> `platform_path`): a copy at the platform's own path for its log wins."""
    keys = ["study_kind", "participant", "experiment", "condition", "variant", "task", "trial"]
    # a copy at the platform's own place for its trial is kept over a stray copy (without `homes`,
    # or for a log whose place cannot be told (no participant in it): at its own name, trial<k>.mcap)
    homes = homes or {}
    canonical = [homes[str(f)] == str(f) if homes.get(str(f)) is not None else Path(str(f)).name == f"trial{k}.mcap"
                 for f, k in zip(trials["file"], trials["trial"])]
    ordered = trials.assign(_canonical=canonical).sort_values(["_canonical", "file"], kind="stable").drop(columns="_canonical")
    dup = ordered.duplicated(keys, keep="last")
    exclusions = []
    if dup.any():
        kept = ordered.loc[~ordered.duplicated(keys, keep="last")].set_index(keys)["file"]
        for _, r in ordered.loc[dup].iterrows():
            exclusions.append(Exclusion(r["file"], f"duplicate of {kept.loc[tuple(r[keys])]} (same participant, condition, task, trial)"))
    out = trials.loc[~trials.index.isin(ordered.index[dup])]
    return out.reset_index(drop=True), exclusions


def _reader_api() -> tuple[Callable, Callable, Callable]:
    try:
        from study.logs import mcap_log
    except ImportError as e:  # pragma: no cover - only while the log package is missing
        raise DataError(f"the MCAP log reader (study.logs.mcap_log) is not available: {e}") from e
    return mcap_log.iter_trial_logs, mcap_log.read_trial, mcap_log.read_questionnaires


@dataclass
class _IndexedLog:
    """Metadata and summary of an intact trial log, read through the MCAP index."""

    metadata: dict
    summary: dict | None
    steps: None = None
    recovered: bool = False
    aborted: bool = False


_RECORD_HEADER_BYTES = 9
"""An MCAP record starts with a 1-byte opcode and a uint64 content length (MCAP spec, 'Records')."""


class _Damaged(Exception):
    """Bytes changed after writing: a chunk fails its CRC, or (`in_header`) the header is not the platform's."""

    def __init__(self, message: str, in_header: bool = False) -> None:
        super().__init__(message)
        self.in_header = in_header


_FOOTER_TAIL = struct.Struct("<QQI")
"""Footer fields summary_start, summary_offset_start, summary_crc (MCAP spec, 'Footer'), which
end 8 bytes (the closing magic) before the end of the file."""
_MAGIC_BYTES = 8
_MCAP_MAGIC = b"\x89MCAP0\r\n"


def _header_problem(f: BinaryIO) -> str | None:
    """What is wrong with the Header record of a file that opens with the MCAP magic (None when
    it is the platform's, or when the magic is not there): nothing else checks those bytes,
    since neither the chunks' CRCs nor the footer's cover them."""
    from mcap.data_stream import ReadDataStream
    from mcap.opcode import Opcode
    from mcap.records import Header

    from study.logs.mcap_log import PROFILE

    f.seek(0)
    head = f.read(_MAGIC_BYTES + _RECORD_HEADER_BYTES)
    if len(head) < _MAGIC_BYTES + _RECORD_HEADER_BYTES or head[:_MAGIC_BYTES] != _MCAP_MAGIC:
        f.seek(0)
        return None  # not an MCAP file at all (or cut to nothing): the recovering reader says which
    op, length = head[_MAGIC_BYTES], int.from_bytes(head[_MAGIC_BYTES + 1:], "little")
    try:
        if op != Opcode.HEADER or length > 4096:
            return "the header record is garbled"
        body = f.read(length)
        if len(body) < length:
            return None  # cut inside the header (a crash just after the file was created): the scan says so
        header = Header.read(ReadDataStream(io.BytesIO(body)))
    except Exception:  # noqa: BLE001 - a garbled string length or bytes that are not UTF-8
        return "the header record is garbled"
    finally:
        f.seek(0)
    if header.profile != PROFILE:
        return f"the header names profile {header.profile!r}, not {PROFILE!r}"
    return None


def _summary_crc_ok(f: BinaryIO) -> bool:
    """Whether the footer's CRC over the summary section matches (True when the file records no
    CRC); False for a file too short to hold a footer, whose summary start is out of range, or
    that does not end with the closing magic (its last bytes cut: the footer is not where it was)."""
    size = f.seek(0, io.SEEK_END)
    if size < _MAGIC_BYTES * 2 + _FOOTER_TAIL.size:
        return False
    from study.logs.mcap_log import _ends_with_magic

    if not _ends_with_magic(f):
        return False
    f.seek(size - _MAGIC_BYTES - _FOOTER_TAIL.size)
    summary_start, _, crc = _FOOTER_TAIL.unpack(f.read(_FOOTER_TAIL.size))
    crc_field = size - _MAGIC_BYTES - 4
    if crc == 0:
        return True
    if not 0 < summary_start < crc_field:
        return False
    f.seek(summary_start)
    ok = zlib.crc32(f.read(crc_field - summary_start)) == crc
    f.seek(0)
    return ok


_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
"""Message record head: opcode, length, channel_id, sequence, log_time, publish_time (MCAP spec)."""
_MESSAGE_INDEX_HEAD = struct.Struct("<BQHI")
"""MessageIndex record head: opcode, length, channel_id, records_length; then (u64 time, u64 offset) pairs."""
_INDEX_ENTRY = struct.Struct("<QQ")
_WANTED_TOPICS = ("/trial/metadata", "/trial/summary")


def _decompress(chunk: Any) -> bytes:
    """The uncompressed content of an MCAP chunk (zstd, lz4 or none), as the mcap reader does."""
    if chunk.compression == "zstd":
        import zstandard

        return zstandard.decompress(chunk.data, chunk.uncompressed_size)
    if chunk.compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(chunk.data)
    if chunk.compression == "":
        return chunk.data
    raise ValueError(f"unknown chunk compression {chunk.compression!r}")


def read_indexed(path: str | Path) -> _IndexedLog | None:
    """Fast path for an intact log: check every indexed chunk's CRC (decompressing, without parsing
    the per-step messages), then decode only the /trial/metadata and /trial/summary messages,
    found through the chunks' message indexes.

    Returns None when the file has no footer/index, when the footer's CRC over the summary section
    (the index) fails, or when either message is missing (the caller then uses the platform's
    recovering reader); raises `_Damaged` for a garbled header, naming the first chunk that
    fails its CRC, or for a data section that fails the CRC in its DataEnd record. Decoding uses the platform's own message converters, so the result equals
    `read_trial`'s metadata/summary.
    """
    from mcap.data_stream import ReadDataStream
    from mcap.opcode import Opcode
    from mcap.reader import make_reader
    from mcap.records import Chunk

    from study.logs import ilsa_study_pb2 as pb
    from study.logs.mcap_log import metadata_from_message, summary_from_message

    decoders = {"/trial/metadata": lambda b: metadata_from_message(pb.TrialMetadata.FromString(b)),
                "/trial/summary": lambda b: summary_from_message(pb.TrialSummary.FromString(b))}
    found: dict[str, dict] = {}
    with open(path, "rb") as f:
        if (problem := _header_problem(f)) is not None:
            raise _Damaged(problem, in_header=True)
        if not _summary_crc_ok(f):
            return None  # a damaged index is not trusted: the recovering reader rebuilds it
        try:
            info = make_reader(f, validate_crcs=True).get_summary()
        except Exception:  # no footer or summary section (cut by a crash): the recovering reader judges
            return None
        if info is None:
            return None
        wanted = {c.id: c.topic for c in info.channels.values() if c.topic in _WANTED_TOPICS}
        for ci in info.chunk_indexes:
            f.seek(ci.chunk_start_offset)
            raw = f.read(ci.chunk_length)
            where = f"chunk at byte {ci.chunk_start_offset}"
            if len(raw) != ci.chunk_length or raw[0] != Opcode.CHUNK:
                raise _Damaged(f"{where} is missing or not a chunk record")
            try:
                chunk = Chunk.read(ReadDataStream(io.BytesIO(raw[_RECORD_HEADER_BYTES:])))
                data = _decompress(chunk)
            except Exception as e:  # a garbled length or compression stream
                raise _Damaged(f"{where} cannot be decoded ({type(e).__name__})") from None
            if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
                raise _Damaged(f"{where} fails its CRC check (CRCValidationError)")
            for cid in wanted.keys() & ci.message_index_offsets.keys():
                try:
                    f.seek(ci.message_index_offsets[cid])
                    op, _, _, n_bytes = _MESSAGE_INDEX_HEAD.unpack(f.read(_MESSAGE_INDEX_HEAD.size))
                    if op != Opcode.MESSAGE_INDEX:
                        return None
                    entries = f.read(n_bytes)
                    for k in range(0, n_bytes, _INDEX_ENTRY.size):
                        _, off = _INDEX_ENTRY.unpack_from(entries, k)
                        op, length, channel, *_ = _MESSAGE_HEAD.unpack_from(data, off)
                        if op != Opcode.MESSAGE or channel != cid:
                            return None
                        body = data[off + _MESSAGE_HEAD.size : off + _RECORD_HEADER_BYTES + length]
                        found[wanted[cid]] = decoders[wanted[cid]](body)  # the last one wins, as in read_trial
                except Exception:  # an index entry that does not fit: let the scan judge
                    return None
        if (problem := _data_section_problem(f)) is not None:
            raise _Damaged(problem)
    if set(found) != set(_WANTED_TOPICS):
        return None
    summary = found["/trial/summary"]
    aborted = bool(summary.get("aborted")) or ABORTED_MARK in Path(path).name
    return _IndexedLog(metadata=found["/trial/metadata"], summary=summary, aborted=aborted)


_DATA_END = struct.Struct("<BQI")
"""DataEnd record: opcode, length (4), data_section_crc (MCAP spec); it ends where the summary starts."""


def _data_section_problem(f: BinaryIO) -> str | None:
    """Why the data section fails the CRC its DataEnd record holds (None: it matches, or the file
    records none, as logs written before the platform enabled it): a changed byte in the Metadata
    record or a message index, which no chunk CRC covers."""
    from mcap.opcode import Opcode

    size = f.seek(0, io.SEEK_END)
    f.seek(size - _MAGIC_BYTES - _FOOTER_TAIL.size)
    summary_start = _FOOTER_TAIL.unpack(f.read(_FOOTER_TAIL.size))[0]
    end = (summary_start or size - _MAGIC_BYTES - _FOOTER_TAIL.size - _RECORD_HEADER_BYTES) - _DATA_END.size
    if end < 0:
        return None
    f.seek(end)
    op, length, crc = _DATA_END.unpack(f.read(_DATA_END.size))
    if op != Opcode.DATA_END or length != 4:
        return "the data section does not end in a DataEnd record where the footer says"
    if crc == 0:
        return None
    f.seek(0)
    got = 0
    left = end
    while left > 0:
        block = f.read(min(left, 1 << 20))
        if not block:
            break
        got = zlib.crc32(block, got)
        left -= len(block)
    if got != crc:
        return ("the data section fails its CRC check (a changed byte outside the chunks: the header, "
                "the metadata record or a message index)")
    return None


def _without_path(message: str, path: str) -> str:
    """A reader's message without the file's own path (the exclusion names the file already)."""
    for prefix in ("trial log ", "questionnaire "):
        message = message.replace(prefix + path, "the file")
    return message.replace(path, "the file")


def _read_one(path: str) -> tuple[str, dict | None, str | None]:
    """Read one log into a row (worker function; module level so it pickles)."""
    _, read_trial, _ = _reader_api()
    try:
        log = read_indexed(path)
    except OSError as e:  # not readable at all (permissions, a folder named like a log)
        return path, None, f"unreadable: {e.strerror or type(e).__name__}"
    except _Damaged as e:  # a changed byte: nothing from this file is trusted
        try:
            n = len(read_trial(Path(path), recover=True).steps)
            before = (f"the {n} steps after it are not trusted" if e.in_header
                      else f"{n} complete steps precede the damage")
        except Exception:  # noqa: BLE001 - the damage may hit the first chunk
            before = "nothing before the damage is readable"
        return path, None, f"damaged: {e}; excluded ({before})"
    try:
        if log is None:  # no usable index: the platform's recovering reader scans the file
            log = read_trial(Path(path), recover=True)
            if not log.recovered:
                with open(path, "rb") as f:
                    if not _summary_crc_ok(f):  # footer present but the index is damaged: rebuilt too
                        log.recovered = True
    except DataError as e:
        message = _without_path(str(e), path)
        if message.startswith("the file is damaged: "):  # the recovering reader found its steps spliced
            return path, None, f"damaged: {message.removeprefix('the file is damaged: ')}; excluded"
        return path, None, f"unreadable: {message}"
    except Exception as e:  # a damaged file must never stop the analysis; the reason is reported
        return path, None, f"unreadable ({type(e).__name__}): {_without_path(str(e), path)}"
    try:
        return path, trial_row(log, path), None
    except DataError as e:
        return path, None, str(e)


def _map_paths(paths: list[str], jobs: int) -> Iterator[tuple[str, dict | None, str | None]]:
    if jobs <= 1 or len(paths) < 2 * jobs:
        yield from map(_read_one, paths)
        return
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=jobs) as ex:
        yield from ex.map(_read_one, paths, chunksize=max(1, len(paths) // (4 * jobs)))


QUESTIONNAIRE_GLOB = "participants/*/questionnaires/*.mcap"
"""Where the study platform keeps questionnaire files (study.paths.StudyPaths.questionnaire)."""


def _read_answers(root: Path) -> tuple[list[dict], list[Exclusion], list[str]]:
    """Every answer, file by file: a damaged file is excluded with its reason, a file cut by a crash
    gives its complete answers and is listed as recovered."""
    from study.logs.mcap_log import read_questionnaire_log

    answers: list[dict] = []
    exclusions: list[Exclusion] = []
    recovered: list[str] = []
    for p in sorted(root.glob(QUESTIONNAIRE_GLOB)):
        rel = _rel(p, root)
        try:
            got, cut = read_questionnaire_log(p)
        except DataError as e:
            problem = _questionnaire_damage(p)  # written to its end, but its first answer fails its check
            if problem is None:
                reason = f"questionnaire unreadable: {_without_path(str(e), str(p))}"
            else:
                reason = f"damaged: {problem}; questionnaire excluded (no complete answer precedes the damage)"
            exclusions.append(Exclusion(rel, reason))
            continue
        except OSError as e:  # a folder named like a questionnaire
            exclusions.append(Exclusion(rel, f"questionnaire unreadable: {e.strerror or type(e).__name__}"))
            continue
        problem = _questionnaire_damage(p) if cut else None
        if problem is not None:  # a changed byte, not a crash: nothing from the file is trusted, as for a trial log
            exclusions.append(Exclusion(rel, f"damaged: {problem}; questionnaire excluded "
                                             f"({len(got)} complete answers precede the damage)"))
            continue
        if cut:
            recovered.append(rel)
        answers += [dict(a, file=str(p)) for a in got]
    return answers, exclusions, recovered


def _questionnaire_damage(path: Path) -> str | None:
    """Why a questionnaire whose scan stopped before its footer is damaged rather than cut by a
    crash or hurt only in its index (None: then it is recovered). A file that still ends with the
    closing magic was written to its end, so a scan that stops inside its data section met a
    changed byte; so did one whose header is garbled."""
    from mcap.records import DataEnd
    from mcap.stream_reader import StreamReader

    with open(path, "rb") as f:
        if (problem := _header_problem(f)) is not None:
            return problem
        size = f.seek(0, io.SEEK_END)
        f.seek(max(0, size - _MAGIC_BYTES))
        if size < 2 * _MAGIC_BYTES + _FOOTER_TAIL.size or f.read(_MAGIC_BYTES) != _MCAP_MAGIC:
            return None  # cut short: every complete answer before the cut counts
        f.seek(0)
        try:
            for rec in StreamReader(f, validate_crcs=True).records:
                if isinstance(rec, DataEnd):
                    return None  # every answer read; only the summary section (the index) is damaged
        except Exception:  # noqa: BLE001 - a changed byte raises many kinds (CRC, EOF, struct)
            pass
    return "the file is complete, but a record in its data fails its check"


def unlistable_folders(root: Path) -> list[Exclusion]:
    """Folders under `root/participants` that cannot be listed (their logs, if any, are unseen):
    `Path.glob` skips them without a word."""
    errors: list[OSError] = []
    top = root / "participants"
    if top.is_dir():
        for _ in os.walk(top, onerror=errors.append):
            pass
    return [Exclusion(_rel(Path(e.filename), root) if e.filename else "participants",
                      f"unreadable folder ({e.strerror or type(e).__name__}): any logs in it are not analysed")
            for e in errors]


DEFAULT_JOBS = 1
"""Reading an intact log through its index takes ~2 ms, so worker processes (~1 s to start with
their imports) pay off only for thousands of files; `jobs` > 1 enables them."""


REPEATED = "repeated answer"
"""How an answer left out for a later one of the same item is named (its file is not lost: the
missing-data check still looks at it)."""


def _latest_answers(answers: list[dict]) -> tuple[list[dict], list[Exclusion]]:
    """One answer per participant, condition, task and item: the one answered last (by its
    recorded time, then by file name), each other one excluded naming its file and the kept one's."""
    key = ("participant", "condition", "task", "item")

    def own_file(a: dict) -> bool:  # the platform's own name for the cell's questionnaire wins a tie
        return Path(a["_file"]).name == f"{a['condition']}-{a['task']}.mcap"

    latest: dict[tuple, dict] = {}
    for a in sorted(answers, key=lambda a: (a["_utc"], own_file(a), a["_file"])):
        latest[tuple(a[k] for k in key)] = a
    kept = {id(a) for a in latest.values()}
    repeated = [Exclusion(a["_file"], f"{REPEATED} of {a['participant']} for {a['condition']}/{a['task']}/{a['item']}: "
                                      f"the one in {latest[tuple(a[k] for k in key)]['_file']} is kept (answered last, "
                                      "or as late and in the questionnaire's own file)")
                for a in answers if id(a) not in kept]
    return [a for a in answers if id(a) in kept], repeated


def stray_logs(root: Path, analysed: set[str]) -> list[Exclusion]:
    """MCAP files anywhere under `root` that are neither trial logs (participants/<id>/trials/...)
    nor questionnaires: a copy or backup left in the study directory is named, never analysed."""
    out = []
    found = []
    for folder, dirs, files in os.walk(root):  # dot folders (.git, snapshots) are not the study's
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        found += [Path(folder) / f for f in files if f.endswith(".mcap")]
    for p in sorted(found):
        rel = _rel(p, root)
        parts = Path(rel).parts
        questionnaire = len(parts) == len(Path(QUESTIONNAIRE_GLOB).parts) and Path(rel).match(QUESTIONNAIRE_GLOB)
        if rel not in analysed and not questionnaire:
            out.append(Exclusion(rel, "ignored: not where the platform keeps trial logs (participants/<id>/trials/) "
                                      "or questionnaires; not analysed"))
    return out


def load_study(study_dir: str | os.PathLike, *, jobs: int | None = None) -> LoadedStudy:
    """Read every trial log and questionnaire answer of `study_dir` into a LoadedStudy.

    Raises DataError when the directory does not exist or holds no trial log at all; a damaged,
    truncated-beyond-recovery, aborted or duplicated file is excluded with its reason.
    """
    root = Path(study_dir)
    if not root.exists():
        raise DataError(f"study directory {str(root)!r} does not exist")
    if not root.is_dir():
        raise DataError(f"{str(root)!r} is not a directory; give the study directory")
    iter_trial_logs, _, _ = _reader_api()
    try:  # aborted attempts too: they are excluded with their reason, never silently skipped
        found = iter_trial_logs(root, include_aborted=True)
    except TypeError:  # a reader without the keyword
        found = iter_trial_logs(root)
    paths = sorted(str(p) for p in found)
    unlisted = unlistable_folders(root)
    if not paths:
        why = f" ({unlisted[0].path}: {unlisted[0].reason})" if unlisted else ""
        raise DataError(f"no trial logs (*.mcap) found under {str(root)!r}{why}")
    rows: list[dict] = []
    exclusions: list[Exclusion] = list(unlisted)
    recovered: list[str] = []
    for path, row, reason in _map_paths(paths, DEFAULT_JOBS if jobs is None else jobs):
        rel = _rel(Path(path), root)
        if row is None:
            exclusions.append(Exclusion(rel, reason or "unreadable"))
            continue
        row["file"] = rel
        if row["recovered"]:
            recovered.append(rel)
        rows.append(row)
    trials = trials_frame(rows)
    homes = {r["file"]: r.get("home") for r in rows}
    trials, dups = drop_duplicate_trials(trials, homes)
    exclusions += dups
    trials, misfiled = _drop_misfiled(trials, homes)
    exclusions += misfiled
    recovered = [r for r in recovered if r in set(trials["file"])]

    answers: list[dict] = []
    raw_answers, q_excl, q_recovered = _read_answers(root)
    exclusions += q_excl
    recovered += q_recovered
    for a in raw_answers:
        src = _rel(Path(a["file"]), root) if a.get("file") else "questionnaire"
        try:
            response = parse_likert(str(a.get("item")), a.get("response"))
        except ConfigError as e:
            exclusions.append(Exclusion(src, f"questionnaire answer of participant {a.get('participant')} excluded: {e}"))
            continue
        missing = [k for k in ("participant", "condition", "task") if a.get(k) in (None, "")]
        if missing:
            exclusions.append(Exclusion(src, f"questionnaire answer lacks {', '.join(missing)}"))
            continue
        answers.append(
            {
                "participant": str(a["participant"]),
                "group": a.get("group") or None,
                "condition": str(a["condition"]),
                "task": str(a["task"]),
                "item": str(a["item"]),
                "response": response,
                "simulated": bool(a.get("simulated", False)),
                "_file": src, "_utc": str(a.get("answered_utc") or ""),
            }
        )
    answers, repeated = _latest_answers(answers)
    exclusions += repeated
    likert = likert_frame(answers)
    exclusions += missing_data(trials, likert, [e for e in exclusions if not e.reason.startswith(REPEATED)])
    exclusions += stray_logs(root, {_rel(Path(p), root) for p in paths})
    own = {str(r["variant"]): str(r["variant_definition"].get("description") or "") for r in rows
           if isinstance(r.get("variant_definition"), dict) and r.get("variant")}
    return LoadedStudy(trials=trials, likert=likert, exclusions=exclusions, recovered=recovered, n_files=len(paths),
                       variant_descriptions=own)


def _drop_misfiled(trials: pd.DataFrame, homes: dict[str, str | None]) -> tuple[pd.DataFrame, list[Exclusion]]:
    """The trials whose file is not where the platform keeps the log they hold (moved into another
    participant's folder, renamed), each an Exclusion naming where it belongs: what such a file is a
    copy of, or whose it is, cannot be told from the study's records."""
    out: list[Exclusion] = []
    keep = []
    for f, pid, cond, variant, task, k, kind, exp in zip(trials["file"], trials["participant"], trials["condition"],
                                                        trials["variant"], trials["task"], trials["trial"],
                                                        trials["study_kind"], trials["experiment"]):
        home = homes.get(str(f))
        keep.append(home is None or home == str(f))
        if not keep[-1]:
            what = f"{_cell_label(cond, variant if kind == ABLATION else None, task)} trial {k}"
            if kind == ABLATION:
                what = f"experiment {exp} {what}"
            out.append(Exclusion(str(f), f"misfiled: the log is {pid}'s {what}, which the platform keeps at {home}; "
                                         "not analysed (move it there to include it)"))
    return trials.loc[keep].reset_index(drop=True), out


def _cell_label(condition: str, variant: Any, task: str) -> str:
    """'ilsa/cereal', or the variant for an ablation cell ('C2/cereal')."""
    if variant is None or (isinstance(variant, float) and math.isnan(variant)) or variant == condition:
        return f"{condition}/{task}"
    return f"{variant}/{task}"


def _plain_value(v: Any) -> Any:
    return None if v is None or (isinstance(v, float) and math.isnan(v)) or v is pd.NA else v


def missing_data(trials: pd.DataFrame, likert: pd.DataFrame, exclusions: Iterable[Exclusion]) -> list[Exclusion]:
    """What the logs themselves show is missing. The analysis reads the logs alone, so a deleted
    log or questionnaire is otherwise invisible (`ilsa-study verify` sees it through the manifest):

    - a trial number absent from a cell (a participant's condition x task; an ablation
      experiment's variant x task) while the study has trials up to a higher number;
    - a cell that the others of the participant's group (the other experiments) have and this
      participant (experiment) has no log of;
    - Likert items missing after a cell's last trial (user study, when the study has answers).

    A file already excluded (damaged, truncated, unreadable) is not reported again; an aborted
    attempt does not stand in for its trial. A session still running shows up here too: each
    reason says what is present."""
    from ilsa.questionnaire import LIKERT_ITEMS

    excluded = {e.path for e in exclusions}
    out: list[Exclusion] = []
    with_trials = set(trials["participant"]) if not trials.empty else set()
    for pid in sorted(set(likert["participant"]) - with_trials) if not likert.empty else []:
        folder = f"participants/{pid}"
        if not any(p.startswith(folder + "/") or p == folder for p in excluded):
            out.append(Exclusion(folder, f"missing: no trial log of participant {pid}, whose Likert answers are present"))
    if trials.empty:
        return out
    unit_cols = ["study_kind", "group", "participant", "experiment"]
    cell_cols = ["condition", "variant", "task"]
    rows = [{k: _plain_value(v) for k, v in r.items()} for r in trials[unit_cols + cell_cols + ["trial", "file"]].to_dict("records")]
    n_expected = {kind: max(r["trial"] for r in rows if r["study_kind"] == kind) for kind in {r["study_kind"] for r in rows}}
    units: dict[tuple, dict[tuple, dict]] = {}
    for r in rows:
        cell = units.setdefault(tuple(r[k] for k in unit_cols), {}).setdefault(tuple(r[k] for k in cell_cols), {})
        cell[int(r["trial"])] = str(r["file"])
    peers: dict[tuple, set[tuple]] = {}
    tasks: dict[str, set[str]] = {}
    for unit, cells in units.items():
        peers.setdefault(unit[:2], set()).update(cells)
        tasks.setdefault(unit[0], set()).update(c[2] for c in cells)
    for unit, cells in sorted(units.items(), key=lambda kv: str(kv[0])):
        kind, group, pid, exp = unit
        who = f"experiment {exp}" if kind == ABLATION else f"participant {pid}"
        others = "the other experiments have" if kind == ABLATION else f"the others of group {group} have"
        folder = str(Path(next(iter(next(iter(cells.values())).values()))).parents[-3])  # participants/<pid>
        own = {(c, v, t) for c, v, _ in cells for t in tasks[kind]}  # each condition it ran, on every task
        for cell in sorted((peers[unit[:2]] | own) - set(cells), key=str):
            where = f"/exp{exp}/{cell[1]}/{cell[2]}" if kind == ABLATION else f"/{cell[0]}/{cell[2]}"
            cell_dir = f"{folder}/trials{where}"
            if any(p.startswith(folder + "/") and (where + "/" in p or p.endswith(where) or cell_dir.startswith(p + "/"))
                   for p in excluded):
                continue  # already reported: a file in it excluded, or the folder itself or one above it unlistable
            why = others if cell in peers[unit[:2]] - own else f"it ran {_cell_label(*cell).split('/')[0]} on the other tasks"
            out.append(Exclusion(folder, f"missing: no trial log of {_cell_label(*cell)} for {who} ({why})"))
        for cell, found in sorted(cells.items(), key=lambda kv: str(kv[0])):
            for k in range(1, n_expected[kind] + 1):
                expected = str(Path(next(iter(found.values()))).with_name(f"trial{k}.mcap"))
                if k in found or expected in excluded:
                    continue
                present = ", ".join(str(j) for j in sorted(found))
                out.append(Exclusion(expected, f"missing: no log of trial {k} of {_cell_label(*cell)} for {who} "
                                               f"(trials {present} present; the study has trials 1-{n_expected[kind]})"))
            if kind != USER_STUDY or likert.empty or max(found) < n_expected[kind]:
                continue
            condition, _, task = cell
            qfile = f"{folder}/questionnaires/{condition}-{task}.mcap"
            if qfile in excluded:
                continue
            sel = likert.loc[(likert["participant"] == pid) & (likert["condition"] == condition) & (likert["task"] == task), "item"]
            lacking = [i for i in LIKERT_ITEMS if i not in set(sel)]
            if lacking:
                what = "no answers" if len(lacking) == len(LIKERT_ITEMS) else f"{len(LIKERT_ITEMS) - len(lacking)} of {len(LIKERT_ITEMS)} items answered"
                out.append(Exclusion(qfile, f"missing: Likert answers of {pid} after {condition}/{task}: {what} (missing: {', '.join(lacking)})"))
    return out


__all__ = [
    "ABLATION",
    "missing_data",
    "unlistable_folders",
    "Exclusion",
    "LIKERT_COLUMNS",
    "LoadedStudy",
    "TRIAL_COLUMNS",
    "USER_STUDY",
    "drop_duplicate_trials",
    "likert_frame",
    "load_study",
    "trial_row",
    "trials_frame",
]
