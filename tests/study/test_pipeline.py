"""The pipelines: the simulated ablation (shared layouts per experiment, one researcher, parallel
experiments) and the demo (base-model cache, a small study, its analysis)."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest
from typer.testing import CliRunner

from study.cli import app
from study.logs.mcap_log import iter_trial_logs, read_trial
from study.pipeline import derive_protocol, run_demo
from study.protocol import load_protocol, parse_protocol, protocol_toml
from tests.study.conftest import write_tiny_protocol

runner = CliRunner()

TINY_ABLATION = """
[study]
kind = "ablation"
name = "tiny ablation"
[seeds]
study = 9
layouts = "shared"
[tasks]
names = ["cereal", "pill"]
trials_per_block = 2
timeout_s = 3.0
[ablation]
experiments = 3
variants = ["ilsa", "C2", "static"]
[model]
config = "test"
train_config = "test"
[pretrain]
steps = 4
n_trajectories = 3
[finetune]
epochs = 1
[logging]
rerun = false
"""


def test_protocols_round_trip_through_toml_text():
    for name in ("user_study.toml", "ablation.toml"):
        p = load_protocol(Path("protocols") / name)
        assert parse_protocol(tomllib.loads(protocol_toml(p, "a header"))) == p


def test_ablation_runs_each_experiment_as_a_session_on_shared_layouts(tmp_path):
    proto = tmp_path / "ablation.toml"
    proto.write_text(TINY_ABLATION)
    study = tmp_path / "abl"
    r = runner.invoke(app, ["ablation", str(study), "--protocol", str(proto), "--task", "cereal",
                            "--experiments", "2", "--jobs", "2"], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    derived = load_protocol(study / "protocol.toml")
    assert derived.tasks.names == ["cereal"] and derived.ablation.experiments == 2
    logs = [read_trial(p) for p in iter_trial_logs(study)]
    assert len(logs) == 2 * 3 * 2  # experiments x variants x trials
    layouts: dict[tuple, set] = {}
    for log in logs:
        m = log.metadata
        assert m["study_kind"] == "ablation" and m["task"] == "cereal"
        layouts.setdefault((m["experiment"], m["trial"]), set()).add(json.dumps(m["layout"], sort_keys=True))
    assert all(len(v) == 1 for v in layouts.values())  # every variant saw the same layout
    assert layouts[(1, 1)] != layouts[(2, 1)]  # experiments differ
    first = {}
    for log in logs:  # trial 1 runs the base model: the same trial under every variant
        if log.metadata["trial"] == 1:
            steps = [(s["executed"], s["user_action"]) for s in log.steps]
            first.setdefault(log.metadata["experiment"], []).append((log.summary["completion_time_s"], steps))
    for runs in first.values():
        assert len(runs) == 3 and all(r == runs[0] for r in runs[1:])
    states = [json.loads(p.read_text()) for p in study.glob("participants/*/state.json")]
    assert sorted(b["experiment"] for s in states for b in s["blocks"]) == [1] * 3 + [2] * 3
    for s in states:
        assert s["status"] == "completed"
        for b in s["blocks"]:  # no update after an ablation block's last trial (never used)
            assert b["updates_done"] == (1 if b["variant"] != "static" else 0)
    r = runner.invoke(app, ["status", str(study)], catch_exceptions=False)
    assert r.exit_code == 0, r.output  # an ablation has no allocation slots to fill (it read "2 enrolled, 38 ... left")
    assert r.output.strip().splitlines()[-1] == "2 of 2 experiment(s) enrolled (an ablation enrols them itself)"


def test_ablation_rejects_a_user_study_protocol_in_one_line(tmp_path):
    r = runner.invoke(app, ["ablation", str(tmp_path / "x"), "--protocol", str(write_tiny_protocol(tmp_path))])
    assert r.exit_code != 0
    assert "is a user_study, not an ablation" in str(r.exception) + r.output


def test_derived_protocol_is_validated():
    p = load_protocol("protocols/ablation.toml")
    assert derive_protocol(p, ablation={"experiments": 2}).ablation.experiments == 2
    try:
        derive_protocol(p, tasks={"names": ["soup"]})
    except Exception as e:  # noqa: BLE001
        assert "soup" in str(e)
    else:
        raise AssertionError("an unknown task was accepted")


def test_demo_reuses_cached_base_models_and_writes_the_analysis(tmp_path):
    proto = write_tiny_protocol(tmp_path, timeout=3.0, rerun=False)
    cache = tmp_path / "cache"
    first = run_demo(tmp_path / "d1", cache, participants=4, jobs=1, protocol_path=proto)
    cached = sorted(cache.glob("base-*/cereal.pt"))
    assert len(cached) == 1
    stamp = cached[0].stat().st_mtime_ns
    second = run_demo(tmp_path / "d2", cache, participants=4, jobs=1, protocol_path=proto)
    assert cached[0].stat().st_mtime_ns == stamp
    assert (tmp_path / "d2/models/base/cereal.pt").read_bytes() == cached[0].read_bytes()
    for res in (first, second):
        assert (res.out_dir / "trials.csv").is_file() and (res.out_dir / "report.md").is_file()
        assert len(res.trials) == 4 * 2 * 2  # participants x conditions x trials
        assert set(res.trials["group"]) == {"G1", "G2"}
    assert "Completion time" in first.summary_text() or "completion" in first.summary_text().lower()


def test_demo_refuses_a_non_empty_directory_in_one_line(tmp_path):
    d = tmp_path / "busy"
    d.mkdir()
    (d / "keep.txt").write_text("data")
    r = runner.invoke(app, ["demo", str(d), "--cache", str(tmp_path / "c")])
    assert r.exit_code != 0
    assert (d / "keep.txt").read_text() == "data"


def test_an_ablation_with_more_experiments_than_slots_gets_a_slot_for_each(tmp_path):
    from study.management import init_study

    text = (Path(__file__).parents[2] / "protocols" / "ablation.toml").read_text()
    p = tmp_path / "abl.toml"
    p.write_text(text.replace("experiments = 5", "experiments = 45"))
    assert "experiments = 45" in p.read_text()
    init_study(tmp_path / "s", p, make_base_model=lambda task, out: out.write_bytes(b"not run"))
    assert len(json.loads((tmp_path / "s" / "allocation.json").read_text())["slots"]) >= 45  # protocol slots: 40


def test_ablation_takes_the_protocols_tasks_and_experiments_unless_told_and_a_variant_list(tmp_path):
    proto = tmp_path / "ablation.toml"
    proto.write_text(TINY_ABLATION.replace("experiments = 3", "experiments = 1"))
    study = tmp_path / "abl"
    r = runner.invoke(app, ["ablation", str(study), "--protocol", str(proto), "--variants", "C2, static"],
                      catch_exceptions=False)
    assert r.exit_code == 0, r.output
    derived = load_protocol(study / "protocol.toml")
    assert derived.ablation.variants == ["C2", "static"] and derived.ablation.experiments == 1
    assert derived.tasks.names == ["cereal", "pill"]  # the protocol's, not a default of the command
    ran = {(read_trial(p).metadata["variant"], read_trial(p).metadata["task"]) for p in study.rglob("trial1.mcap")}
    assert ran == {("C2", "cereal"), ("C2", "pill"), ("static", "cereal"), ("static", "pill")}
    from study.management import run_environment

    env = run_environment()  # every trial records what ran it, beside the code's version
    assert {k for k in env} == {"python", "numpy", "torch", "mujoco", "cpu", "machine"} and all(env.values())
    assert all(read_trial(p).metadata["environment"] == env for p in study.rglob("trial*.mcap"))
    from ilsa.exceptions import ConfigError

    with pytest.raises(ConfigError, match="protocol ablation.toml with --variants: key 'ablation.variants': "
                                          "unknown variant 'B9'; allowed: ilsa, static"):
        runner.invoke(app, ["ablation", str(tmp_path / "b"), "--protocol", str(proto), "--variants", "ilsa,B9"],
                      catch_exceptions=False)
    assert not (tmp_path / "b").exists()
