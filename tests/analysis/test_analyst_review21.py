"""Round 21's analyst review: files whose end, bytes or place disagree with what they claim are
reported, and a recording rebuilt from a log shows what the log holds."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from analysis.synthetic import write_synthetic_study


@pytest.fixture(scope="module")
def base_study(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("study")
    write_synthetic_study(root, participants=2, tasks=("cereal",), trials=2, steps_per_trial=30, seed=4)
    return root


@pytest.fixture
def study(base_study, tmp_path) -> Path:
    shutil.copytree(base_study, tmp_path / "study")
    return tmp_path / "study"


def _trial(root: Path, pid="P000000", cond="ilsa", task="cereal", k=1) -> Path:
    return root / "participants" / pid / "trials" / cond / task / f"trial{k}.mcap"


@pytest.mark.parametrize("cut", [1, 4, 5, 7])
def test_a_log_that_lost_part_of_its_closing_magic_is_listed_as_recovered(study, cut):
    """The footer record is whole but the file's last bytes are gone (a crash in the final write):
    the file is not as written, so it is read as recovered and said so, never passed as intact."""
    from analysis.load import load_study
    from study.logs.mcap_log import read_trial

    p = _trial(study, k=2)
    p.write_bytes(p.read_bytes()[:-cut])
    assert read_trial(p, recover=True).recovered
    loaded = load_study(study)
    rel = "participants/P000000/trials/ilsa/cereal/trial2.mcap"
    assert loaded.recovered == [rel] and loaded.exclusions == []
    assert bool(loaded.trials.set_index("file").loc[rel, "recovered"])


def test_a_questionnaire_that_lost_part_of_its_closing_magic_is_listed_as_recovered(study):
    from analysis.load import load_study

    q = study / "participants" / "P000000" / "questionnaires" / "ilsa-cereal.mcap"
    q.write_bytes(q.read_bytes()[:-5])
    loaded = load_study(study)
    assert loaded.recovered == ["participants/P000000/questionnaires/ilsa-cereal.mcap"]
    assert len(loaded.likert) == 4 * 7


def _data_end_crc(p: Path) -> int:
    from mcap.records import DataEnd
    from mcap.stream_reader import StreamReader

    with open(p, "rb") as f:
        return next(r.data_section_crc for r in StreamReader(f).records if isinstance(r, DataEnd))


def test_a_changed_byte_in_the_logs_metadata_record_is_excluded_as_damaged(study):
    """Neither a chunk's CRC nor the footer's covers the MCAP Metadata record (what Foxglove shows
    as the file's metadata) or the message indexes: the writer records the data section's CRC,
    and the analysis checks it."""
    from mcap.reader import make_reader

    from analysis.load import load_study

    p = _trial(study, cond="ilsa", k=1)
    assert _data_end_crc(p) != 0
    with open(p, "rb") as f:
        [meta] = make_reader(f).get_summary().metadata_indexes
    data = bytearray(p.read_bytes())
    data[meta.offset + meta.length - 20] ^= 0x20  # inside a value of the "trial" metadata record
    p.write_bytes(bytes(data))
    loaded = load_study(study)
    [exc] = loaded.exclusions
    assert exc.path == "participants/P000000/trials/ilsa/cereal/trial1.mcap"
    assert exc.reason.startswith("damaged: the data section fails its CRC check")
    assert len(loaded.trials) == 7


def test_a_changed_byte_in_a_message_index_is_excluded_as_damaged(study):
    from mcap.reader import make_reader

    from analysis.load import load_study

    p = _trial(study, cond="teleop", k=2)
    with open(p, "rb") as f:
        ci = make_reader(f).get_summary().chunk_indexes[0]
    data = bytearray(p.read_bytes())
    data[ci.chunk_start_offset + ci.chunk_length + ci.message_index_length - 3] ^= 0x01  # the last index entry
    p.write_bytes(bytes(data))
    [exc] = load_study(study).exclusions
    assert exc.path.endswith("teleop/cereal/trial2.mcap") and exc.reason.startswith("damaged: the data section fails")


def test_a_log_moved_into_another_participants_folder_is_excluded_as_misfiled_and_its_trial_missing(study):
    """A log whose place disagrees with what it says it is (another participant's folder, another
    trial's name) has no clear provenance: it is named, never analysed as if it were in place."""
    from analysis.load import load_study

    src = _trial(study, pid="P000001", cond="teleop", k=2)
    dst = _trial(study, pid="P000000", cond="teleop", k=5)
    src.rename(dst)
    loaded = load_study(study)
    reasons = {e.path: e.reason for e in loaded.exclusions}
    rel = "participants/P000000/trials/teleop/cereal/trial5.mcap"
    assert reasons[rel] == ("misfiled: the log is P000001's teleop/cereal trial 2, which the platform keeps at "
                            "participants/P000001/trials/teleop/cereal/trial2.mcap; not analysed (move it there "
                            "to include it)")
    assert reasons["participants/P000001/trials/teleop/cereal/trial2.mcap"].startswith("missing: no log of trial 2")
    assert rel not in set(loaded.trials["file"]) and len(loaded.trials) == 7


def test_a_participants_folder_linked_from_another_disk_is_not_misfiled(study, tmp_path):
    """A participant's folder moved elsewhere and linked back (another disk, a study assembled
    from several machines' folders): its logs are where the platform keeps them, and are analysed
    as before the misfiled check (the resolved path lay outside the study, so no log was 'home')."""
    from analysis.load import load_study

    elsewhere = tmp_path / "other-disk" / "P000001"
    elsewhere.parent.mkdir()
    (study / "participants" / "P000001").rename(elsewhere)
    (study / "participants" / "P000001").symlink_to(elsewhere, target_is_directory=True)
    loaded = load_study(study)
    assert loaded.exclusions == [] and len(loaded.trials) == 8
    assert "participants/P000001/trials/teleop/cereal/trial2.mcap" in set(loaded.trials["file"])


def test_a_renamed_log_in_its_own_folder_is_excluded_as_misfiled(study):
    from analysis.load import load_study

    p = _trial(study, k=2)
    p.rename(p.with_name("trial 2 (copy).mcap"))
    reasons = {e.path: e.reason for e in load_study(study).exclusions}
    assert reasons["participants/P000000/trials/ilsa/cereal/trial 2 (copy).mcap"].startswith(
        "misfiled: the log is P000000's ilsa/cereal trial 2")


def test_a_copy_in_a_later_participants_folder_does_not_displace_the_log_at_its_own_place(study):
    """Duplicates keep the copy at the platform's path for the log, not the last in path order."""
    from analysis.load import load_study

    src = _trial(study, pid="P000000", cond="ilsa", k=1)
    dst = _trial(study, pid="P999999", cond="ilsa", k=1)
    dst.parent.mkdir(parents=True)
    shutil.copy(src, dst)
    loaded = load_study(study)
    [exc] = loaded.exclusions
    assert exc.path == "participants/P999999/trials/ilsa/cereal/trial1.mcap"
    assert exc.reason.startswith("duplicate of participants/P000000/trials/ilsa/cereal/trial1.mcap")
    assert "participants/P000000/trials/ilsa/cereal/trial1.mcap" in set(loaded.trials["file"])


def test_ablation_logs_at_their_own_place_are_not_misfiled(tmp_path):
    from analysis.load import load_study
    from analysis.synthetic import write_synthetic_ablation

    write_synthetic_ablation(tmp_path / "abl", experiments=2, variants=("ilsa", "A"), trials=2, steps_per_trial=5)
    loaded = load_study(tmp_path / "abl")
    assert loaded.exclusions == [] and len(loaded.trials) > 0


def test_a_stray_copy_of_a_log_that_names_no_participant_still_loses_to_the_log_at_its_trial_name(tmp_path):
    """Older ablation logs name no participant, so where the platform keeps them cannot be told: a
    duplicate then keeps the copy at the trial's own name (trial<k>.mcap), as before the misfiled
    check, not the one last in path order (trial2_old.mcap sorts after trial2.mcap)."""
    import numpy as np

    from analysis.load import load_study
    from analysis.synthetic import _meta, _write_trial

    rng = np.random.default_rng(0)
    cell = tmp_path / "abl" / "participants" / "PABLATE" / "trials" / "exp1" / "ilsa" / "cereal"
    for k in (1, 2):
        _write_trial(cell / f"trial{k}.mcap", _meta("", None, "ilsa", "cereal", k, 7, "ablation", 1, "ilsa"), 50.0, 3, rng)
    shutil.copy(cell / "trial2.mcap", cell / "trial2_old.mcap")
    loaded = load_study(tmp_path / "abl")
    [exc] = loaded.exclusions
    assert exc.path.endswith("trial2_old.mcap") and exc.reason.startswith(
        "duplicate of participants/PABLATE/trials/exp1/ilsa/cereal/trial2.mcap")
    assert sorted(loaded.trials["file"]) == [f"participants/PABLATE/trials/exp1/ilsa/cereal/trial{k}.mcap" for k in (1, 2)]


def _rrd_events_and_entities(rrd: Path) -> tuple[list[str], set[str]]:
    from rerun.chunk import RrdReader

    texts: list[str] = []
    entities: set[str] = set()
    for chunk in RrdReader(rrd).store().stream():
        entities.add(str(chunk.entity_path))
        if str(chunk.entity_path) == "/events":
            cols = chunk.to_record_batch().to_pydict()
            [key] = [k for k in cols if k.endswith("TextLog:text")]
            texts += [str(v[0]) for v in cols[key]]
    return texts, entities


def test_a_recording_rebuilt_from_a_log_holds_its_grasps_phases_success_and_arm_as_the_live_one(tmp_path):
    """`replay` rebuilds a missing recording from the MCAP log: the grasp, release, phase and success
    events the log holds on /events, and the arm drawn from the logged joints, are in it as in the
    recording the session writes (they came from the step events and the observation, which the
    rebuild does not have)."""
    from ilsa.robot import StepEvents
    from study.logs.mcap_log import TrialLogger
    from study.logs.replay import rebuild_rrd
    from study.logs.rerun_log import RerunTrialRecorder
    from study.session import _arm_points_for
    from tests.study.conftest import synth_records, synth_summary

    records = synth_records(60)
    happen = {10: StepEvents(grasped="cup"), 11: StepEvents(phase_done="reach_cup"),
              40: StepEvents(released="cup"), 59: StepEvents(phase_done="pour", success=True)}
    meta = {"participant": "P1", "group": "G1", "condition": "ilsa", "task": "cereal", "trial": 1,
            "layout": {}, "seed": 1, "study_kind": "user_study"}
    log = TrialLogger(tmp_path / "trial1.mcap", meta, threaded=False)
    from ilsa.sim.env import SimConfig

    arm = _arm_points_for(type("R", (), {"config": SimConfig()})())
    live = RerunTrialRecorder(tmp_path / "live.rrd", meta, link_positions=arm)
    for i, r in enumerate(records):
        obs = type("Obs", (), {"joints": r.joints, "ee_pos": r.ee_pos})()
        log.on_step(r, obs, happen.get(i))
        live.on_step(r, obs, happen.get(i))
    log.finish(synth_summary(records))
    live.flush(synth_summary(records))
    rebuilt = rebuild_rrd(tmp_path / "trial1.mcap", tmp_path / "rebuilt.rrd")
    want, want_entities = _rrd_events_and_entities(tmp_path / "live.rrd")
    got, got_entities = _rrd_events_and_entities(rebuilt)
    assert {"grasp cup", "phase reach_cup done", "release cup", "phase pour done", "task success"} <= set(want)
    assert got == want
    assert "/world/arm" in want_entities and got_entities == want_entities


def test_the_session_recordings_arm_is_drawn_at_the_steps_own_pose_not_the_next_one(tmp_path):
    """The trial loop hands each sink the step's record and the observation *after* the step: the
    arm drawn from that observation led the end effector (world/ee, from the record) by one step."""
    from rerun.chunk import RrdReader

    import numpy as np

    from ilsa.sim.env import SimConfig
    from study.logs.rerun_log import RerunTrialRecorder
    from study.session import _arm_points_for
    from tests.study.conftest import synth_records

    records = synth_records(20)
    rec = RerunTrialRecorder(tmp_path / "live.rrd", {"participant": "P1", "trial": 1},
                             link_positions=_arm_points_for(type("R", (), {"config": SimConfig()})()))
    for r, nxt in zip(records, records[1:] + records[:1]):
        rec.on_step(r, type("Obs", (), {"joints": nxt.joints, "ee_pos": nxt.ee_pos})())
    rec.flush()
    strips = []
    for chunk in RrdReader(tmp_path / "live.rrd").store().stream():
        cols = chunk.to_record_batch().to_pydict()
        if str(chunk.entity_path) == "/world/arm" and "LineStrips3D:strips" in cols:
            strips += [np.asarray(s[0]) for s in cols["LineStrips3D:strips"]]
    assert len(strips) == len(records)
    for pts, r in zip(strips, records):
        assert np.allclose(pts[-1], r.ee_pos) and np.allclose(pts[:-1], _arm_points_for(
            type("R", (), {"config": SimConfig()})())(r)[:-1])


@pytest.mark.parametrize("where", [".", "participants", "participants/P000000/trials", "models/x"])
def test_analyze_refuses_an_out_that_is_the_study_directory_or_inside_its_records(study, where):
    """`--out D/analysis` is the documented place; D itself, or a folder among the recorded data,
    would mix the tables with the records: a usage error, exit 2, one line, nothing written."""
    from typer.testing import CliRunner

    from study.cli import app

    before = sorted(str(p.relative_to(study)) for p in study.rglob("*"))
    out = study / where
    res = CliRunner().invoke(app, ["analyze", str(study), "--out", str(out)])
    assert res.exit_code == 2, res.output
    [line] = res.stderr.strip().splitlines()
    assert line.startswith(f"error: --out {str(out)!r} ") and "Traceback" not in res.output
    assert "--out" in line and "analysis" in line
    assert sorted(str(p.relative_to(study)) for p in study.rglob("*")) == before


def test_analyze_into_a_folder_of_the_study_beside_its_records_still_works(study):
    from typer.testing import CliRunner

    from study.cli import app

    res = CliRunner().invoke(app, ["analyze", str(study), "--out", str(study / "analysis")])
    assert res.exit_code == 0, res.output
    assert (study / "analysis" / "report.md").is_file()
