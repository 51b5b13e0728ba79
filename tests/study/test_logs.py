"""MCAP trial logs: round trip, crash recovery, Rerun decoding; Rerun recordings verify."""

from __future__ import annotations

import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from ilsa.exceptions import DataError
from ilsa.geometry import Box, rpy_to_matrix
from study.logs.mcap_log import (QuestionnaireLogger, TrialLogger, iter_trial_logs, read_questionnaires,
                                 read_trial, rpy_to_quaternion)
from study.logs.rerun_log import RerunTrialRecorder
from tests.study.conftest import synth_summary, trial_metadata

SHELF = Box("shelf", (0.5, 0.0, 0.2), (0.1, 0.3, 0.01))


def _same(a, b) -> bool:
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    return a == b


def _write(path: Path, records, summary=True, **kw) -> TrialLogger:
    lg = TrialLogger(path, trial_metadata(), obstacles=[SHELF], **kw)
    for r in records:
        lg(r, None, None)
    if summary:
        lg.finish(synth_summary(records))
    return lg


def test_a_trial_log_reads_back_exactly_with_the_mcap_reader(tmp_path, records):
    path = tmp_path / "trial1.mcap"
    _write(path, records)
    log = read_trial(path, recover=False)
    assert not log.recovered and not log.aborted
    assert log.metadata["participant"] == "PABC123" and log.metadata["experiment"] is None
    assert log.metadata["layout"]["seed"] == 3 and log.metadata["study_kind"] == "user_study"
    assert log.summary == synth_summary(records).to_dict()
    assert len(log.steps) == len(records)
    for got, want in zip(log.steps, records, strict=True):
        w = want.to_dict()
        assert got.keys() == w.keys()
        assert all(_same(got[k], w[k]) for k in w), [k for k in w if not _same(got[k], w[k])]
    # the contact onset is an event at its step's time
    assert (1.0, "contact shelf") in log.events


def test_the_official_mcap_reader_decodes_every_protobuf_channel(tmp_path, records):
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    path = tmp_path / "trial1.mcap"
    _write(path, records)
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        topics = {}
        for _schema, channel, _message, proto in reader.iter_decoded_messages():
            topics.setdefault(channel.topic, proto)
    assert set(topics) >= {"/trial/metadata", "/scene", "/step", "/tf", "/ee_start", "/events", "/trial/summary"}
    assert topics["/tf"].transforms[0].child_frame_id == "ee"
    assert topics["/step"].user_x == pytest.approx(records[0].user_action[0])


def test_the_files_metadata_record_holds_the_trials_values_and_no_none_strings(tmp_path, records):
    """What Foxglove shows as the file's metadata: a user-study log showed experiment 'None'."""
    import json

    from mcap.reader import make_reader

    path = tmp_path / "trial1.mcap"
    _write(path, records)
    with open(path, "rb") as f:
        [record] = list(make_reader(f).iter_metadata())
    assert record.name == "trial" and "None" not in record.metadata.values() and "experiment" not in record.metadata
    assert record.metadata["participant"] == "PABC123" and json.loads(record.metadata["layout"])["seed"] == 3


def test_a_file_cut_by_a_crash_keeps_every_flushed_step(tmp_path, records):
    path = tmp_path / "trial1.mcap"
    lg = TrialLogger(path, trial_metadata(), flush_interval_s=1e9, threaded=False)  # flush only when asked
    for r in records[:40]:
        lg(r, None, None)
    lg.flush()
    first = path.stat().st_size
    for r in records[40:80]:
        lg(r, None, None)
    lg.flush()
    flushed = path.stat().st_size
    for r in records[80:]:
        lg(r, None, None)  # these sit in the open chunk, as when the process is killed
    cut = tmp_path / "cut.mcap"
    shutil.copyfile(path, cut)  # what the disk holds at the moment of a SIGKILL
    assert cut.stat().st_size == flushed
    with pytest.raises(DataError, match="recover=True"):
        read_trial(cut, recover=False)
    log = read_trial(cut, recover=True)
    assert log.recovered and log.aborted and log.summary is None
    assert [s["t"] for s in log.steps] == [r.t for r in records[:80]]
    # a cut in the middle of the second chunk: the complete chunk before it is returned
    half = tmp_path / "half.mcap"
    half.write_bytes(cut.read_bytes()[: first + (flushed - first) // 2])
    part = read_trial(half, recover=True)
    assert part.recovered and [s["t"] for s in part.steps] == [r.t for r in records[:40]]


def test_the_writer_thread_flushes_by_wall_time_so_a_kill_loses_at_most_that(tmp_path, records):
    import time

    path = tmp_path / "trial1.mcap"
    lg = TrialLogger(path, trial_metadata(), flush_interval_s=0.2)
    for r in records:
        lg(r, None, None)
    time.sleep(0.6)  # the writer flushes on its own within the interval
    cut = tmp_path / "cut.mcap"
    shutil.copyfile(path, cut)
    assert len(read_trial(cut, recover=True).steps) == len(records)
    lg.finish(synth_summary(records))
    assert len(read_trial(path, recover=False).steps) == len(records)


def test_garbage_is_a_data_error(tmp_path):
    p = tmp_path / "junk.mcap"
    p.write_bytes(b"not an mcap file at all")
    with pytest.raises(DataError):
        read_trial(p)


def test_rerun_decodes_the_mcap_into_transforms_and_plottable_fields(tmp_path, records):
    from rerun.chunk import McapReader

    path = tmp_path / "trial1.mcap"
    _write(path, records)
    comps: dict[str, set[str]] = {}
    types: dict[str, str] = {}
    for chunk in McapReader(path).stream().to_chunks():
        rb = chunk.to_record_batch()
        comps.setdefault(chunk.entity_path, set()).update(rb.schema.names)
        for f in rb.schema:
            types[f"{chunk.entity_path}:{f.name}"] = str(f.type)
    assert "Transform3D:translation" in comps["/tf"]
    assert "InstancePoses3D:translations" in comps["/ee_start"]
    assert "TextLog:text" in comps["/events"]
    step_type = types["/step:ilsa_study.StepRecord:message"]
    for field in ("user_x: double", "robot_x: double", "cosine: double", "executed_code: int32"):
        assert field in step_type.replace("non-null ", "")
    assert not any("McapMessage" in c or "raw" in c.lower() for cs in comps.values() for c in cs)


def test_rerun_recovers_a_cut_mcap(tmp_path, records):
    from rerun.chunk import McapReader

    path = tmp_path / "trial1.mcap"
    lg = TrialLogger(path, trial_metadata(), flush_interval_s=1e9)
    for r in records:
        lg(r, None, None)
    lg.flush()  # waits for the writer thread
    cut = tmp_path / "cut.mcap"
    shutil.copyfile(path, cut)
    n = sum(c.num_rows for c in McapReader(cut, recover=True).stream().to_chunks()
            if c.entity_path == "/step" and "ilsa_study.StepRecord:message" in c.to_record_batch().schema.names)
    assert n == len(records)


def test_quaternions_match_the_project_rotation_convention():
    rng = np.random.default_rng(0)
    for _ in range(20):
        rpy = rng.uniform(-3, 3, 3)
        x, y, z, w = rpy_to_quaternion(rpy)
        r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                      [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                      [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        np.testing.assert_allclose(r, rpy_to_matrix(rpy), atol=1e-12)


def test_rerun_recording_passes_rrd_verify(tmp_path, records):
    rec = RerunTrialRecorder(tmp_path / "trial1.rrd", trial_metadata(), obstacles=[SHELF],
                             link_positions=lambda _o: np.zeros((7, 3)))
    for r in records:
        rec(r, object(), None)
    out = rec.flush(synth_summary(records))
    exe = shutil.which("rerun")
    if exe is None:
        pytest.skip("rerun CLI not installed")
    r = subprocess.run([exe, "rrd", "verify", str(out)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr


def test_questionnaires_and_trial_logs_are_found_under_a_study(tmp_path, records):
    root = tmp_path
    t = root / "participants" / "PABC123" / "trials" / "ilsa" / "cereal"
    _write(t / "trial1.mcap", records[:10])
    _write(t / "trial2.aborted1.mcap", records[:10], summary=False).close_aborted("test")
    q = QuestionnaireLogger(root / "participants" / "PABC123" / "questionnaires" / "ilsa-cereal.mcap")
    q.answer("PABC123", "G1", "ilsa", "cereal", "feel_in_control", 6, True)
    q.answer("PABC123", "G1", "ilsa", "cereal", "no_errors", 3, True, answered_utc="2026-12-19T10:00:00Z")
    q.finish()
    assert [p.name for p in iter_trial_logs(root)] == ["trial1.mcap"]
    assert len(list(iter_trial_logs(root, include_aborted=True))) == 2
    answers = read_questionnaires(root)
    assert answers == [
        {"participant": "PABC123", "group": "G1", "condition": "ilsa", "task": "cereal", "item": "feel_in_control",
         "response": 6, "simulated": True, "answered_utc": ""},
        {"participant": "PABC123", "group": "G1", "condition": "ilsa", "task": "cereal", "item": "no_errors",
         "response": 3, "simulated": True, "answered_utc": "2026-12-19T10:00:00Z"}]
    assert read_trial(t / "trial2.aborted1.mcap").aborted


def test_the_reused_step_encoder_gives_the_bytes_of_a_fresh_message(records):
    from study.logs.mcap_log import _StepEncoder, step_message

    enc = _StepEncoder()
    for r in records[:30]:
        assert enc.encode(r) == step_message(r).SerializeToString()


def test_arm_forward_kinematics_matches_the_mujoco_bodies():
    mujoco = pytest.importorskip("mujoco")
    from ilsa.sim import MujocoRobot, SimConfig
    from ilsa.tasks import get_task
    from study.logs.rerun_log import gen3_link_points

    task = get_task("cereal")
    robot = MujocoRobot(task, SimConfig())
    obs = robot.reset(task.sample_layouts(4, 1)[0])
    if not hasattr(robot, "_require"):
        pytest.skip("the simulator no longer exposes its MjModel/MjData")
    m, d = robot._require()
    pts = gen3_link_points(obs.joints, robot.config.base_pos)
    names = ["base", "shoulder", "bicep", "forearm", "wrist1", "wrist2", "bracelet", "hand"]
    want = np.array([d.xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n)] for n in names])
    np.testing.assert_allclose(pts, want, atol=1e-9)
    robot.close()


def test_the_arm_is_drawn_at_flush_all_steps_at_once_and_as_pose_by_pose(tmp_path, records):
    """Drawn pose by pose in the control loop, the Gen3 forward kinematics took 72 us a step, more
    than the rest of the logging together (bench_logging's loop-thread share 11.5-13.4 % with the arm,
    4.6 % without); the recorder now keeps the poses and draws them in one batch at flush."""
    from study.logs.rerun_log import Gen3ArmPoints, RerunTrialRecorder, gen3_link_points, gen3_link_points_batch

    base = (-0.25, -0.03, 0.0)
    q = np.random.default_rng(3).uniform(-3.0, 3.0, (50, 6))
    batch = gen3_link_points_batch(q, base)
    assert np.array_equal(batch, np.stack([gen3_link_points(x, base) for x in q]))  # the same arithmetic, bit for bit

    calls = {"batch": 0, "pose": 0}

    class Counting(Gen3ArmPoints):
        def __call__(self, pose):
            calls["pose"] += 1
            return super().__call__(pose)

        def batch(self, joints, ee_pos):
            calls["batch"] += 1
            return super().batch(joints, ee_pos)

    arm = Counting(base)
    rec = RerunTrialRecorder(tmp_path / "t.rrd", {"participant": "P1"}, link_positions=arm)
    for r in records:
        rec.on_step(r, None, None)
    assert calls == {"batch": 0, "pose": 0}  # nothing drawn in the loop
    times, strips = rec._arm_strips()
    assert calls == {"batch": 1, "pose": 0} and times == [r.t for r in records]
    for pts, r in zip(strips, records, strict=True):
        assert pts.shape == (9, 3) and np.array_equal(pts, Gen3ArmPoints(base)(r))
        assert np.array_equal(pts[-1], np.asarray(r.ee_pos, dtype=float))


def test_replay_of_an_interrupted_trial_says_it_was_interrupted_not_damaged(tmp_path, records):
    """A trial stopped by Ctrl-C is closed without a footer on purpose; rebuilding its recording
    names the interruption, not a cut or damaged file."""
    from study.logs.replay import rebuild_rrd

    p = tmp_path / "trial1.mcap"
    _write(p, records[:10], summary=False).close_aborted("interrupted (Ctrl-C)")
    said: list[str] = []
    rebuild_rrd(p, tmp_path / "trial1.rrd", warn=said.append)
    assert len(said) == 1 and "is an interrupted attempt (trial aborted: interrupted (Ctrl-C))" in said[0], said
    assert "cut or damaged" not in said[0] and "holds its 10 readable steps and no summary" in said[0]


def _chunked(path: Path, records, parts: int = 4, summary: bool = True) -> list[tuple[int, int]]:
    """Write `records` in `parts` flushed chunks (and a summary); the (start, end) byte range of
    every chunk of the file, from its index."""
    from mcap.reader import make_reader

    lg = TrialLogger(path, trial_metadata(), flush_interval_s=1e9, threaded=False)
    for part in np.array_split(np.arange(len(records)), parts):
        for i in part:
            lg(records[i], None, None)
        lg.flush()
    if not summary:  # an aborted log has no index: its chunks are found by their opcode
        lg.close_aborted("test")
        return []
    lg.finish(synth_summary(records))
    with open(path, "rb") as f:
        idx = make_reader(f).get_summary().chunk_indexes
    return [(c.chunk_start_offset, c.chunk_start_offset + c.chunk_length) for c in idx]


def _spliced(path: Path, out: Path, ranges: list[tuple[int, int]]) -> Path:
    data = path.read_bytes()
    out.write_bytes(b"".join(data[a:b] for a, b in ranges))
    return out


@pytest.mark.parametrize("splice, error", [
    ("lose a middle chunk", "control steps are missing between t"),
    ("repeat a chunk", "control steps go back in time"),
    ("lose the last steps", "it holds 30 control steps where its summary records 40"),
    ("repeat the first chunk", "message twice"),
])
def test_a_log_spliced_from_whole_chunks_is_damaged_not_a_trial(tmp_path, records, splice, error):
    # Every chunk passes its own CRC check, and the reader stops only at the data section's CRC,
    # which a cut file lacks too: before, such a file was read as a recovered trial with its
    # summary, whatever steps it held
    path = tmp_path / "trial1.mcap"
    c = _chunked(path, records[:40])  # metadata, 4 x 10 steps, summary: in 4 or more chunks
    end, last = path.stat().st_size, len(c) - 2  # the last chunk holds the summary, the one before steps
    assert len(c) >= 5
    keep = {"lose a middle chunk": [(0, c[2][0]), (c[2][1], end)],
            "repeat a chunk": [(0, c[2][1]), c[1], (c[2][1], end)],
            "lose the last steps": [(0, c[last][0]), (c[last][1], end)],
            "repeat the first chunk": [(0, c[0][1]), c[0], (c[0][1], end)]}[splice]
    bad = _spliced(path, tmp_path / "bad.mcap", keep)
    assert read_trial(path).steps and not read_trial(path).recovered  # the original reads whole
    with pytest.raises(DataError, match=error):
        read_trial(bad, recover=True)


def test_an_aborted_log_that_lost_a_middle_chunk_is_damaged(tmp_path, records):
    # no summary to count the steps against: the gap in their times tells
    path = tmp_path / "trial1.aborted1.mcap"
    _chunked(path, records[:40], summary=False)
    data = path.read_bytes()
    ranges, pos = [], len(b"\x89MCAP0\r\n")  # every record: opcode (1 byte), length (8), content
    while pos + 9 <= len(data):
        op, n = data[pos], int.from_bytes(data[pos + 1:pos + 9], "little")
        if op == 0x06:  # a Chunk
            ranges.append((pos, pos + 9 + n))
        pos += 9 + n
    assert len(ranges) >= 4
    a, b = ranges[2]
    bad = tmp_path / "bad.aborted1.mcap"
    bad.write_bytes(data[:a] + data[b:])
    assert read_trial(path).aborted and len(read_trial(path).steps) == 40
    with pytest.raises(DataError, match="control steps are missing between t"):
        read_trial(bad, recover=True)


def test_irregular_steps_of_a_real_time_robot_are_not_taken_for_a_lost_chunk(tmp_path, records):
    # a real arm's control steps come at uneven times, and a hiccup of a few steps is no lost chunk;
    # on the simulator's fixed step one missing step is
    import dataclasses

    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.03, 0.07, size=40))
    t[20:] += 0.3  # a 0.3 s hiccup
    uneven = [dataclasses.replace(r, t=float(x)) for r, x in zip(records[:40], t)]
    path = tmp_path / "trial1.mcap"
    _write(path, uneven)
    assert len(read_trial(path).steps) == 40
    path = tmp_path / "trial2.mcap"
    _write(path, records[:20] + records[21:40])
    with pytest.raises(DataError, match="control steps are missing between t"):
        read_trial(path)


def test_a_file_with_the_platforms_topics_but_other_bodies_is_named_as_not_decoding(tmp_path):
    # a valid MCAP file from another tool that uses the same topic and schema names: before, it
    # was said to lack its metadata message, which it has
    from mcap.writer import Writer

    path = tmp_path / "trial1.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema(name="ilsa_study.TrialMetadata", encoding="jsonschema", data=b"{}")
        cid = w.register_channel(topic="/trial/metadata", message_encoding="json", schema_id=sid)
        w.add_message(cid, log_time=0, publish_time=0, data=b'{"participant": "P000000", "trial": 1}')
        w.finish()
    with pytest.raises(DataError, match="a /trial/metadata message does not decode as ilsa_study.TrialMetadata"):
        read_trial(path)
