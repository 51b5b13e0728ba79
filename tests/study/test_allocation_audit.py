"""Allocation balance and determinism; the audit hash chain; the manifest; atomic writes."""

from __future__ import annotations

import hashlib
import json
from collections import Counter

import pytest

from ilsa.exceptions import ConfigError, DataError, StudyError
from study.allocation import balance, generate_table, next_slot, table_sha256, table_to_json
from ilsa.atomic import canonical_json, sha256_file, write_json_atomic
from study.audit import GENESIS, AuditLog, EventType

CELLS = [("G1", ("ilsa", "teleop")), ("G1", ("teleop", "ilsa")), ("G2", ("teleop", "static")),
         ("G2", ("static", "teleop"))]


def test_every_complete_permuted_block_holds_each_cell_equally_often():
    table = generate_table(CELLS, slots=40, block_size=8, seed=3)
    assert len(table) == 40
    for b in range(5):
        counts = Counter((s.group, s.order) for s in table if s.block == b)
        assert set(counts.values()) == {2} and len(counts) == 4
    assert set(balance(table).values()) == {10}
    # groups balanced at every block boundary
    for cut in (8, 16, 24, 32, 40):
        g = Counter(s.group for s in table[:cut])
        assert g["G1"] == g["G2"] == cut // 2


def test_allocation_is_deterministic_in_its_seed_and_its_hash_changes_with_it():
    a = table_to_json(generate_table(CELLS, 20, 4, 1), 1, 4)
    b = table_to_json(generate_table(CELLS, 20, 4, 1), 1, 4)
    c = table_to_json(generate_table(CELLS, 20, 4, 2), 2, 4)
    assert a == b and table_sha256(a) == table_sha256(b)
    assert a["slots"] != c["slots"] and table_sha256(a) != table_sha256(c)
    assert table_sha256(a) == hashlib.sha256(canonical_json(a).encode()).hexdigest()


def test_block_size_must_be_a_multiple_of_the_cells_and_an_exhausted_table_refuses():
    with pytest.raises(ConfigError, match="not a multiple"):
        generate_table(CELLS, 8, 6, 0)
    t = generate_table(CELLS, 4, 4, 0)
    assert next_slot(t, 3).index == 3
    with pytest.raises(StudyError, match="exhausted"):
        next_slot(t, 4)


def test_audit_events_chain_by_hash_and_a_changed_byte_breaks_the_chain(tmp_path):
    log = AuditLog(tmp_path / "audit.jsonl")
    e0 = log.append(EventType.ENROLMENT, {"participant": "PAAAAAA"})
    e1 = log.append(EventType.CONSENT, {"participant": "PAAAAAA", "form_version": "1"})
    assert e0["prev"] == GENESIS and e1["prev"] == e0["hash"] and e1["seq"] == 1
    body = {k: v for k, v in e1.items() if k != "hash"}
    assert e1["hash"] == hashlib.sha256(canonical_json(body).encode()).hexdigest()
    assert log.verify() == []
    raw = log.path.read_bytes()
    log.path.write_bytes(raw.replace(b"PAAAAAA", b"PAAAAAB", 1))
    problems = log.verify()
    assert any("hash does not match" in p for p in problems)


def test_an_append_cut_by_a_crash_is_moved_aside_and_the_chain_goes_on(tmp_path):
    log = AuditLog(tmp_path / "audit.jsonl")
    for k in range(3):
        log.append(EventType.DEVIATION, {"kind": "other", "note": f"n{k}"})
    intact = log.path.read_bytes()
    with open(log.path, "ab") as f:
        f.write(b'{"seq":3,"time_utc":"2026-12-15T0')  # a kill mid-write: no newline, no event
    assert [e["seq"] for e in log.events()] == [0, 1, 2]  # readers see the complete events
    [problem] = log.verify()
    assert "line 4: an incomplete append (33 bytes, cut by a crash)" in problem
    ev = log.append(EventType.DEVIATION, {"kind": "technical", "note": "after the crash"})
    events = log.events()
    assert [e["type"] for e in events[3:]] == ["audit_tail_recovered", "deviation"] and ev["seq"] == 4
    assert events[3]["data"]["bytes"] == 33 and events[3]["data"]["kept_in"] == "audit.jsonl.torn"
    assert log.path.read_bytes().startswith(intact) and log.verify() == []
    assert (tmp_path / "audit.jsonl.torn").read_bytes() == b'{"seq":3,"time_utc":"2026-12-15T0\n'
    # a damaged complete line is not a cut append: it is left alone and refused
    log.path.write_bytes(intact + b"garbage\n")
    with pytest.raises(DataError, match="last line is not JSON"):
        log.append(EventType.DEVIATION, {"kind": "other", "note": "x"})


def test_a_cut_inside_a_multibyte_character_and_a_lost_newline_are_repaired_too(tmp_path):
    log = AuditLog(tmp_path / "audit.jsonl")
    log.append(EventType.DEVIATION, {"kind": "other", "note": "Teilnehmerin fühlte sich unwohl §"})
    whole = log.path.read_bytes()
    log.path.write_bytes(whole + whole[: whole.index("ü".encode()) + 1])  # cut after the first byte of ü
    assert len(log.events()) == 1 and "an incomplete append" in log.verify()[0]
    log.append(EventType.DEVIATION, {"kind": "technical", "note": "after the crash"})
    assert log.verify() == [] and [e["type"] for e in log.events()] == ["deviation", "audit_tail_recovered", "deviation"]
    log.path.write_bytes(log.path.read_bytes().rstrip(b"\n"))  # a complete event that lost its newline
    assert log.verify() == []
    log.append(EventType.DEVIATION, {"kind": "other", "note": "next"})
    assert log.verify() == [] and len(log.events()) == 4  # not glued onto the last line


def test_text_that_is_not_utf8_is_refused_before_anything_is_written(tmp_path):
    log = AuditLog(tmp_path / "audit.jsonl")
    log.append(EventType.DEVIATION, {"kind": "other", "note": "café"})  # real UTF-8 text is fine
    before = log.path.read_bytes()
    latin1 = b"caf\xe9".decode("utf-8", "surrogateescape")  # what a latin-1 terminal hands over
    with pytest.raises(ConfigError, match=r"the deviation event's text 'caf\\udce9' holds bytes that are not UTF-8"):
        log.append(EventType.DEVIATION, {"kind": "other", "note": latin1})
    assert log.path.read_bytes() == before and log.verify() == []


def test_a_correction_is_a_new_event_pointing_at_the_old_one(tmp_path):
    log = AuditLog(tmp_path / "audit.jsonl")
    e0 = log.append(EventType.CONSENT, {"participant": "PAAAAAA", "staff": "XX"})
    c = log.correction(0, "wrong initials", {"staff": "XY"}, staff="XY")
    events = log.events()
    assert len(events) == 2 and events[0] == e0  # the original is untouched
    assert c["data"]["corrects_seq"] == 0 and c["data"]["corrects_hash"] == e0["hash"]
    assert log.verify() == []


def test_deviations_are_typed_and_unknown_kinds_are_refused(tmp_path):
    log = AuditLog(tmp_path / "audit.jsonl")
    ev = log.deviation("technical", "camera cable came loose", participant="PAAAAAA")
    assert ev["type"] == "deviation" and ev["data"]["kind"] == "technical"
    with pytest.raises(ConfigError, match="unknown deviation kind 'oops'; valid: protocol, technical"):
        log.deviation("oops", "x")


def test_atomic_json_write_replaces_the_file_whole(tmp_path):
    p = tmp_path / "state.json"
    write_json_atomic(p, {"a": 1})
    write_json_atomic(p, {"a": 2})
    assert json.loads(p.read_text()) == {"a": 2}
    assert [q.name for q in tmp_path.iterdir()] == ["state.json"]  # no temporary left behind
    assert sha256_file(p) == hashlib.sha256(p.read_bytes()).hexdigest()
