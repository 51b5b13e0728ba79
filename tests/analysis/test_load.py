"""Loading real MCAP logs (written by the platform's own writer): intact, truncated, corrupted,
garbage, aborted and duplicated files are each handled and reported, never silently."""

from __future__ import annotations

import shutil
import struct
from pathlib import Path
from types import SimpleNamespace

import pandas as pd
import pytest
from mcap.reader import make_reader

from analysis.load import load_study, read_indexed, trial_row
from analysis.synthetic import write_synthetic_ablation, write_synthetic_study
from ilsa.exceptions import DataError
from ilsa.records import Executed, StepRecord
from study.logs.mcap_log import QuestionnaireLogger, TrialLogger, read_questionnaires, read_trial


@pytest.fixture(scope="module")
def base_study(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("study")
    write_synthetic_study(root, participants=2, steps_per_trial=60, seed=1)
    return root


@pytest.fixture
def study(base_study, tmp_path) -> Path:
    dst = tmp_path / "study"
    shutil.copytree(base_study, dst)
    return dst


def _trial(root: Path, pid="P000000", cond="ilsa", task="cereal", k=1) -> Path:
    return root / "participants" / pid / "trials" / cond / task / f"trial{k}.mcap"


def test_intact_study_loads_every_trial_with_values_equal_to_the_platform_reader(study):
    loaded = load_study(study)
    assert len(loaded.trials) == 2 * 2 * 2 * 4 and loaded.n_files == 32
    assert loaded.exclusions == [] and loaded.recovered == []
    row = loaded.trials.set_index("file").loc["participants/P000000/trials/ilsa/cereal/trial3.mcap"]
    log = read_trial(_trial(study, k=3))  # the platform's own full reader as the oracle
    assert row["completion_time_s"] == log.summary["completion_time_s"]
    assert row["overrides"] == log.summary["overrides"] and row["pauses"] == log.summary["pauses"]
    assert row["contacts"] == log.summary["contacts"] and row["steps"] == len(log.steps) == 60
    paused = sum(1 for st in log.steps if (getattr(st, "executed", None) or st["executed"]) in ("paused", Executed.PAUSED))
    assert row["pause_steps"] == log.summary["pause_steps"] == paused
    assert row["override_steps"] == log.summary["override_steps"]
    assert (row["participant"], row["group"], row["condition"], row["task"], row["trial"]) == ("P000000", "G1", "ilsa", "cereal", 3)
    assert bool(row["simulated"]) and not bool(row["recovered"])
    assert len(loaded.likert) == len(read_questionnaires(study)) == 2 * 2 * 2 * 7


def test_indexed_read_equals_the_full_reader_for_metadata_and_summary(study):
    p = _trial(study, cond="teleop", task="pill", k=2)
    fast, full = read_indexed(p), read_trial(p)
    assert fast.metadata == full.metadata and fast.summary == full.summary


def test_truncated_log_without_summary_is_excluded_with_reason(study):
    p = _trial(study, k=1)
    with open(p, "rb") as f:
        last = make_reader(f).get_summary().chunk_indexes[-1]  # holds the summary, written last
    p.write_bytes(p.read_bytes()[: last.chunk_start_offset + last.chunk_length // 2])  # a kill mid-write
    loaded = load_study(study)
    [exc] = loaded.exclusions
    assert exc.path == "participants/P000000/trials/ilsa/cereal/trial1.mcap"
    assert exc.reason.startswith("truncated: the log ends before the trial did (no summary;")
    assert len(loaded.trials) == 31


def test_log_cut_after_its_summary_is_recovered_included_and_listed(study):
    p = _trial(study, k=2)
    with open(p, "rb") as f:
        last = make_reader(f).get_summary().chunk_indexes[-1]
    original = read_trial(p).summary
    p.write_bytes(p.read_bytes()[: last.chunk_start_offset + last.chunk_length])  # footer and index lost
    loaded = load_study(study)
    rel = "participants/P000000/trials/ilsa/cereal/trial2.mcap"
    assert loaded.exclusions == [] and loaded.recovered == [rel]
    row = loaded.trials.set_index("file").loc[rel]
    assert bool(row["recovered"]) and row["completion_time_s"] == original["completion_time_s"]


def test_log_with_a_changed_byte_in_its_index_is_read_by_a_scan_and_listed_as_recovered(study):
    p = _trial(study, cond="teleop", task="pill", k=3)
    original = read_trial(p).summary
    data = bytearray(p.read_bytes())
    summary_start = struct.unpack("<Q", data[-28:-20])[0]  # footer: summary_start, ..., then 8 magic bytes
    data[(summary_start + len(data) - 12) // 2] ^= 0xFF  # inside the summary section, which the footer's CRC covers
    p.write_bytes(bytes(data))
    loaded = load_study(study)
    rel = "participants/P000000/trials/teleop/pill/trial3.mcap"
    assert loaded.exclusions == [] and loaded.recovered == [rel]
    assert loaded.trials.set_index("file").loc[rel, "completion_time_s"] == original["completion_time_s"]


def test_log_with_a_flipped_byte_is_excluded_as_damaged(study):
    p = _trial(study, cond="teleop", k=4)
    data = bytearray(p.read_bytes())
    with open(p, "rb") as f:
        first = make_reader(f).get_summary().chunk_indexes[0]
    data[first.chunk_start_offset + first.chunk_length - 5] ^= 0xFF  # inside the first chunk's data
    p.write_bytes(bytes(data))
    loaded = load_study(study)
    [exc] = loaded.exclusions
    assert exc.path.endswith("teleop/cereal/trial4.mcap")
    assert exc.reason.startswith(f"damaged: chunk at byte {first.chunk_start_offset} ")
    assert exc.reason.endswith("excluded (nothing before the damage is readable)")


def _rewrite_in_chunks(p: Path, n_steps: int = 30, flush_every: int = 10) -> None:
    """Rewrite trial log `p` (same metadata and summary) flushing every `flush_every` steps, so
    the file has several chunks whatever the writer's own flush policy."""
    old = read_trial(p)
    p.unlink()
    log = TrialLogger(p, old.metadata)
    for k in range(n_steps):
        log.on_step(StepRecord(t=0.05 * (k + 1), state=[0.0] * 23, user_action=[0.1, 0.0, 0.0], a_m=[0.0] * 6,
                               a_f=[0.0] * 6, cosine=1.0, executed=Executed.ROBOT, executed_action=[0.0] * 6,
                               gripper=0.0, rotation_mode=False, phase=0, ee_pos=[0.4, 0.0, 0.3], ee_rpy=[0.0, 0.0, 0.0]))
        if (k + 1) % flush_every == 0:
            log.flush()
    log.finish({**old.summary, "steps": n_steps})


def test_log_damaged_in_a_middle_chunk_is_excluded_even_though_its_summary_survives(study):
    p = _trial(study, task="pill", k=2)
    _rewrite_in_chunks(p)
    with open(p, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) >= 3
    mid = chunks[1]
    data = bytearray(p.read_bytes())
    data[mid.chunk_start_offset + mid.chunk_length // 2] ^= 0x55
    p.write_bytes(bytes(data))
    [exc] = load_study(study).exclusions
    assert exc.reason.startswith(f"damaged: chunk at byte {mid.chunk_start_offset} ")
    assert "complete steps precede the damage" in exc.reason


def test_log_that_lost_a_whole_chunk_is_excluded_as_damaged_not_recovered(study):
    # every chunk left passes its CRC check; the steps' times and the summary's count tell
    p = _trial(study, task="pill", k=2)
    _rewrite_in_chunks(p)
    with open(p, "rb") as f:
        mid = make_reader(f).get_summary().chunk_indexes[2]  # steps 11-20 (the first step chunk defines the channels)
    data = p.read_bytes()
    p.write_bytes(data[:mid.chunk_start_offset] + data[mid.chunk_start_offset + mid.chunk_length:])
    loaded = load_study(study)
    [exc] = loaded.exclusions
    assert exc.reason.startswith("damaged: control steps are missing between t ") and exc.reason.endswith("; excluded")
    assert not loaded.recovered


def test_garbage_file_is_excluded_as_unreadable(study):
    p = _trial(study, cond="teleop", task="pill", k=1)
    p.write_bytes(b"this is not an MCAP file")
    [exc] = load_study(study).exclusions
    assert exc.reason.startswith("unreadable:") and "not a readable MCAP file" in exc.reason


def test_aborted_attempt_is_reported_not_silently_skipped(study):
    meta = read_trial(_trial(study, k=1)).metadata
    log = TrialLogger(_trial(study, k=1).with_name("trial1.aborted1.mcap"), meta)
    log.close_aborted("SIGINT")
    loaded = load_study(study)
    [exc] = loaded.exclusions
    assert exc.path.endswith("trial1.aborted1.mcap")
    assert exc.reason.startswith("aborted attempt (trial aborted: SIGINT)")
    assert len(loaded.trials) == 32


def test_duplicate_trial_keeps_one_copy_and_reports_the_other(study):
    src = _trial(study, k=1)
    dup = src.with_name("trial1-copy.mcap")
    shutil.copy(src, dup)
    loaded = load_study(study)
    [exc] = loaded.exclusions
    assert len(loaded.trials) == 32
    assert "duplicate of" in exc.reason


def test_out_of_range_likert_answer_and_damaged_questionnaire_are_excluded_with_reasons(study):
    qdir = study / "participants" / "P000000" / "questionnaires"
    q = QuestionnaireLogger(qdir / "extra-cereal.mcap")
    q.answer("P000000", "G1", "ilsa", "cereal", "no_errors", 9, simulated=True)
    q.finish()
    (qdir / "broken-pill.mcap").write_bytes(b"not mcap")
    loaded = load_study(study)
    reasons = sorted(e.reason for e in loaded.exclusions)
    assert any(r.startswith("questionnaire unreadable:") for r in reasons)
    assert any("Likert answer 9 for no_errors is out of range; allowed: 1..7" in r for r in reasons)
    assert len(loaded.likert) == 2 * 2 * 2 * 7  # the invalid answer is dropped, the valid original kept


def test_reading_with_worker_processes_gives_the_same_frames(study):
    one, two = load_study(study, jobs=1), load_study(study, jobs=2)
    pd.testing.assert_frame_equal(one.trials, two.trials)
    pd.testing.assert_frame_equal(one.likert, two.likert)


def test_missing_directory_and_empty_directory_raise_data_error(tmp_path):
    with pytest.raises(DataError, match="study directory '.*nope' does not exist"):
        load_study(tmp_path / "nope")
    with pytest.raises(DataError, match="no trial logs \\(\\*.mcap\\) found under"):
        load_study(tmp_path)


def test_ablation_logs_are_recognised_with_variant_and_experiment(tmp_path):
    write_synthetic_ablation(tmp_path, experiments=2, variants=("ilsa", "B2"), steps_per_trial=5)
    t = load_study(tmp_path).trials
    assert set(t["study_kind"]) == {"ablation"} and set(t["variant"]) == {"ilsa", "B2"}
    assert sorted(t["experiment"].unique()) == [1, 2] and len(t) == 2 * 2 * 4
    assert set(t["condition"]) == {"ilsa"}  # as the platform logs ablation trials


def test_trial_row_rejects_logs_without_summary_or_with_missing_keys():
    meta = {"participant": "P1", "group": "G1", "condition": "ilsa", "task": "pill", "trial": 2}
    with pytest.raises(DataError, match="no trial summary"):
        trial_row(SimpleNamespace(metadata=meta, summary=None, recovered=False, aborted=True), "x.mcap")
    with pytest.raises(DataError, match="log lacks task"):
        trial_row(SimpleNamespace(metadata={**meta, "task": ""}, summary={"completion_time_s": 3.0, "success": True}), "x.mcap")
    with pytest.raises(DataError, match="completion_time_s nan is not a finite"):
        trial_row(SimpleNamespace(metadata=meta, summary={"completion_time_s": float("nan"), "success": True}), "x.mcap")


def test_deleted_trial_log_is_reported_missing_with_its_path(study):
    _trial(study, cond="teleop", task="pill", k=2).unlink()
    loaded = load_study(study)
    [miss] = loaded.exclusions
    assert miss.path == "participants/P000000/trials/teleop/pill/trial2.mcap"
    assert miss.reason == ("missing: no log of trial 2 of teleop/pill for participant P000000 "
                           "(trials 1, 3, 4 present; the study has trials 1-4)")
    assert len(loaded.trials) == 31


def test_deleted_condition_folder_is_reported_missing_against_the_group(study):
    shutil.rmtree(_trial(study, cond="ilsa", task="pill").parent)
    [miss] = load_study(study).exclusions
    assert miss.path == "participants/P000000"
    assert miss.reason == "missing: no trial log of ilsa/pill for participant P000000 (it ran ilsa on the other tasks)"


def test_aborted_attempt_without_its_rerun_leaves_the_trial_missing(study):
    p = _trial(study, k=3)
    p.rename(p.with_name("trial3.aborted1.mcap"))
    reasons = sorted(e.reason for e in load_study(study).exclusions)
    assert len(reasons) == 2 and reasons[0].startswith("aborted attempt") and "a resumed session reruns the trial" in reasons[0]
    assert reasons[1].startswith("missing: no log of trial 3 of ilsa/cereal for participant P000000")


def test_deleted_or_cut_questionnaire_is_reported_missing_and_a_cut_one_recovered(study):
    qdir = study / "participants" / "P000000" / "questionnaires"
    (qdir / "teleop-cereal.mcap").unlink()
    cut = qdir / "ilsa-pill.mcap"
    with open(cut, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    cut.write_bytes(cut.read_bytes()[: chunks[0].chunk_start_offset + chunks[0].chunk_length])  # a kill before the footer
    loaded = load_study(study)
    by_path = {e.path: e.reason for e in loaded.exclusions}
    assert by_path["participants/P000000/questionnaires/teleop-cereal.mcap"].startswith(
        "missing: Likert answers of P000000 after teleop/cereal: no answers (missing: feel_in_control,")
    assert loaded.recovered == ["participants/P000000/questionnaires/ilsa-pill.mcap"]
    kept = loaded.likert.query("participant == 'P000000' and condition == 'ilsa' and task == 'pill'")
    assert 0 < len(kept) <= 7
    if len(kept) < 7:  # the cut lost answers: they are reported, not silently dropped
        assert by_path["participants/P000000/questionnaires/ilsa-pill.mcap"].startswith("missing: Likert answers")


def test_a_log_that_cannot_be_opened_is_excluded_and_the_rest_analysed(study):
    p = _trial(study, k=4)
    p.unlink()
    p.mkdir()  # a folder named like a log: open() fails as it does for an unreadable file
    loaded = load_study(study)
    [exc] = loaded.exclusions
    assert exc.path == "participants/P000000/trials/ilsa/cereal/trial4.mcap"
    assert exc.reason == "unreadable: Is a directory"
    assert len(loaded.trials) == 31


def test_an_unlistable_folder_is_reported_not_silently_skipped(study, monkeypatch):
    import os

    hidden = _trial(study, cond="teleop", task="cereal").parent
    real = os.scandir

    def scandir(path="."):
        if Path(path).resolve() == hidden.resolve():
            raise PermissionError(13, "Permission denied", str(path))
        return real(path)

    monkeypatch.setattr(os, "scandir", scandir)
    loaded = load_study(study)
    reasons = {e.path: e.reason for e in loaded.exclusions}
    assert reasons["participants/P000000/trials/teleop/cereal"] == (
        "unreadable folder (Permission denied): any logs in it are not analysed")
    assert len(loaded.trials) == 28


def test_a_stray_copy_loses_to_the_log_at_its_trial_name(study):
    src = _trial(study, k=2)
    shutil.copy(src, src.with_name("trial9.mcap"))  # sorts after trial2.mcap
    [exc] = load_study(study).exclusions
    assert exc.path.endswith("trial9.mcap") and exc.reason.startswith("duplicate of participants/P000000/trials/ilsa/cereal/trial2.mcap")


def test_a_participant_with_answers_but_no_trial_log_is_reported(study):
    shutil.rmtree(study / "participants" / "P000001" / "trials")
    loaded = load_study(study)
    reasons = {e.path: e.reason for e in loaded.exclusions}
    assert reasons["participants/P000001"] == "missing: no trial log of participant P000001, whose Likert answers are present"


def test_the_readmes_python_query_runs_on_a_study(study, monkeypatch, capsys):
    """The analysts' snippet in README.md, run as written on a study laid out as its paths say."""
    text = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    code = text.split("```python\n", 1)[1].split("```", 1)[0]
    assert "read_trial(" in code and "make_reader(" in code
    shutil.copytree(study / "participants" / "P000000", study / "participants" / "P3KX7QF")
    (study / "data").mkdir()
    (study / "data" / "study1").symlink_to(study)
    monkeypatch.chdir(study)
    exec(compile(code, "README.md", "exec"), {})
    out = capsys.readouterr().out
    log = read_trial(_trial(study, pid="P3KX7QF"))
    assert f"ilsa {log.summary['completion_time_s']}" in out
    assert f"/trial/summary {log.summary['completion_time_s']} {log.summary['pauses']}" in out


@pytest.mark.parametrize("field", ["layout_json", "variant_definition_json", "extra_json"])
def test_a_log_whose_json_field_does_not_parse_is_excluded_naming_the_field(study, monkeypatch, field):
    """Every chunk's CRC holds (the writer wrote the bad text), so only the field itself tells."""
    import study.logs.mcap_log as ml

    p = _trial(study, task="pill", k=3)
    old = read_trial(p)
    make_meta, make_summary = ml.metadata_message, ml.summary_message

    def bad(make):
        def inner(*a, **kw):
            m = make(*a, **kw)
            if hasattr(m, field):
                setattr(m, field, "{not json")
            return m
        return inner

    monkeypatch.setattr(ml, "metadata_message", bad(make_meta))
    monkeypatch.setattr(ml, "summary_message", bad(make_summary))
    p.unlink()
    log = TrialLogger(p, old.metadata)
    log.finish({**old.summary, "steps": 0})  # written without its steps: the summary must count none
    monkeypatch.undo()
    assert read_trial(p).metadata.get("unreadable_fields", []) + read_trial(p).summary.get("unreadable_fields", []) == [field]
    loaded = load_study(study)
    [exc] = loaded.exclusions
    assert exc.path.endswith("pill/trial3.mcap") and exc.reason == f"damaged: {field} in the log is not valid JSON; excluded"
    assert len(loaded.trials) == 31


@pytest.mark.parametrize("offset, change", [(12, b"\xff"), (20, b"\xff\xff\xff\xff"), (21, b"X")])
def test_a_log_with_a_changed_byte_in_its_header_is_excluded_as_damaged(study, offset, change):
    # the header lies outside every chunk and the footer's CRC: the platform's reader refuses a
    # garbled one, and a profile that is not the platform's is a changed byte too
    p = _trial(study, task="pill", k=2)
    data = bytearray(p.read_bytes())
    data[offset:offset + len(change)] = bytes(a ^ b for a, b in zip(data[offset:offset + len(change)], change))
    p.write_bytes(bytes(data))
    [exc] = load_study(study).exclusions
    assert exc.path.endswith("ilsa/pill/trial2.mcap")
    assert exc.reason.startswith(("damaged: the header record is garbled; excluded",
                                  "damaged: the header names profile '1lsa-study', not 'ilsa-study'; excluded "
                                  "(the 60 steps after it are not trusted)")), exc.reason


def test_a_questionnaire_with_a_changed_byte_is_excluded_as_damaged_not_recovered(study):
    q = study / "participants" / "P000000" / "questionnaires" / "ilsa-cereal.mcap"
    with open(q, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) == 7  # one per answer: the answers before the damaged one are readable
    data = bytearray(q.read_bytes())
    data[chunks[3].chunk_start_offset + chunks[3].chunk_length - 5] ^= 0xFF
    q.write_bytes(bytes(data))
    loaded = load_study(study)
    assert loaded.recovered == []
    [exc] = [e for e in loaded.exclusions if e.path.endswith("ilsa-cereal.mcap")]
    assert exc.reason.startswith("damaged: the file is complete, but a record in its data fails its check; "
                                 "questionnaire excluded (3 complete answers precede the damage)")
    assert loaded.likert.query("participant == 'P000000' and condition == 'ilsa' and task == 'cereal'").empty
    assert len(loaded.likert) == 2 * 2 * 2 * 7 - 7


def test_a_questionnaire_damaged_in_its_first_answer_is_damaged_not_unreadable(study):
    """A changed byte in the first chunk leaves no answer to read; the file was still written to its
    end, so it is damaged (a changed byte), not unreadable like a file that is no MCAP at all."""
    q = study / "participants" / "P000000" / "questionnaires" / "ilsa-cereal.mcap"
    with open(q, "rb") as f:
        first = make_reader(f).get_summary().chunk_indexes[0]
    data = bytearray(q.read_bytes())
    data[first.chunk_start_offset + first.chunk_length - 5] ^= 0xFF
    q.write_bytes(bytes(data))
    loaded = load_study(study)
    [exc] = [e for e in loaded.exclusions if e.path.endswith("ilsa-cereal.mcap")]
    assert exc.reason == ("damaged: the file is complete, but a record in its data fails its check; "
                          "questionnaire excluded (no complete answer precedes the damage)")
    assert loaded.recovered == [] and len(loaded.likert) == 2 * 2 * 2 * 7 - 7


def test_a_questionnaire_damaged_only_in_its_index_keeps_every_answer(study):
    q = study / "participants" / "P000000" / "questionnaires" / "ilsa-cereal.mcap"
    with open(q, "rb") as f:
        start = make_reader(f).get_summary()  # noqa: F841 - the summary section exists
        f.seek(-8 - 20, 2)
        summary_start = struct.unpack("<Q", f.read(8))[0]
    data = bytearray(q.read_bytes())
    data[summary_start + 3] ^= 0xFF
    q.write_bytes(bytes(data))
    loaded = load_study(study)
    assert loaded.recovered == ["participants/P000000/questionnaires/ilsa-cereal.mcap"]
    assert len(loaded.likert) == 2 * 2 * 2 * 7 and loaded.exclusions == []


def test_a_log_copied_outside_the_trial_folders_is_named_never_analysed(study):
    (study / "backup").mkdir()
    shutil.copy(_trial(study, k=4), study / "backup" / "copy.mcap")
    folder = study / "participants" / "P000000" / "backup"
    folder.mkdir()
    shutil.copy(_trial(study, k=3), folder / "trial3.mcap")
    loaded = load_study(study)
    assert len(loaded.trials) == 32
    reasons = {e.path: e.reason for e in loaded.exclusions}
    assert set(reasons) == {"backup/copy.mcap", "participants/P000000/backup/trial3.mcap"}
    assert all(r.startswith("ignored: not where the platform keeps trial logs") for r in reasons.values())


def test_a_repeated_likert_answer_keeps_the_later_one_and_names_both_files(study):
    qdir = study / "participants" / "P000000" / "questionnaires"
    item = "no_errors"
    q = QuestionnaireLogger(qdir / "a-again.mcap")  # sorts before ilsa-cereal.mcap, answered later
    q.answer("P000000", "G1", "ilsa", "cereal", item, 2, simulated=True, answered_utc="2999-01-01T00:00:00Z")
    q.finish()
    loaded = load_study(study)
    [exc] = loaded.exclusions
    assert exc.path == "participants/P000000/questionnaires/ilsa-cereal.mcap"
    assert exc.reason == (f"repeated answer of P000000 for ilsa/cereal/{item}: the one in "
                          "participants/P000000/questionnaires/a-again.mcap is kept (answered last, or as late and "
                          "in the questionnaire's own file)")
    got = loaded.likert.query(f"participant == 'P000000' and condition == 'ilsa' and task == 'cereal' and item == '{item}'")
    assert list(got["response"]) == [2] and len(loaded.likert) == 2 * 2 * 2 * 7


def test_trials_csv_names_each_trials_environment_and_the_report_warns_of_two(study, tmp_path):
    from analysis import analyze

    for k, mujoco in ((1, "4.0.1"), (2, "4.2.0")):
        p = _trial(study, k=k)
        old = read_trial(p)
        p.unlink()
        env = {"python": "3.11.7", "numpy": "2.4.6", "torch": "2.13.0+cpu", "mujoco": mujoco, "cpu": "AVX2", "machine": "x86_64"}
        TrialLogger(p, {**old.metadata, "environment": env}).finish(old.summary)
    res = analyze(study, tmp_path / "out", log=None)
    t = res.trials.set_index("file")["environment"]
    assert t["participants/P000000/trials/ilsa/cereal/trial1.mcap"] == (
        "python=3.11.7; numpy=2.4.6; torch=2.13.0+cpu; mujoco=4.0.1; cpu=AVX2; machine=x86_64")
    assert t.isna().sum() == 30  # logs from before the field: empty
    report = (tmp_path / "out" / "report.md").read_text()
    assert "- **The trials ran in 2 environments**; the same seed gives the same trials only within one: 1 trials under" in report


def test_a_byte_copy_of_a_questionnaire_loses_to_the_original_and_missing_data_is_still_checked(study):
    qdir = study / "participants" / "P000001" / "questionnaires"
    shutil.copy(qdir / "static-pill.mcap", qdir / "static-pill.old.mcap")  # same answers, same times
    shutil.rmtree(study / "participants" / "P000001" / "trials" / "static" / "pill")
    loaded = load_study(study)
    repeated = [e for e in loaded.exclusions if e.reason.startswith("repeated answer")]
    assert len(repeated) == 7 and {e.path for e in repeated} == {"participants/P000001/questionnaires/static-pill.old.mcap"}
    missing = [e.reason for e in loaded.exclusions if e.reason.startswith("missing:")]
    assert any("P000001" in r and "static" in r and "pill" in r for r in missing), missing


def test_hidden_folders_are_not_searched_for_stray_logs(study):
    (study / ".git" / "annex" / "x.mcap").mkdir(parents=True)  # git-annex keeps objects in folders named so
    (study / ".snapshot").mkdir()
    shutil.copy(_trial(study, k=1), study / ".snapshot" / "trial1.mcap")
    assert load_study(study).exclusions == []


def test_a_log_cut_inside_its_header_is_unreadable_not_damaged(study):
    p = _trial(study, k=2)
    p.write_bytes(p.read_bytes()[:20])  # magic and a part of the header record: a crash at creation
    [exc] = load_study(study).exclusions
    assert exc.reason.startswith("unreadable") and "damaged" not in exc.reason
