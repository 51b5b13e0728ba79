"""bench/ablation_transfer.py: every variant's trial-4 model on held-out layouts, paired."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from ilsa.exceptions import IlsaError
from study.cli import app
from tests.bench_scripts import load_bench
from tests.study.conftest import write_tiny_protocol
from tests.study.test_pipeline import TINY_ABLATION

runner = CliRunner()


@pytest.fixture(scope="module")
def ablation(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("transfer")
    proto = tmp / "ablation.toml"
    proto.write_text(TINY_ABLATION.replace("timeout_s = 3.0", "timeout_s = 2.0"))
    study = tmp / "abl"
    r = runner.invoke(app, ["ablation", str(study), "--protocol", str(proto), "--task", "cereal",
                            "--experiments", "2"], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    return study


@pytest.fixture(scope="module")
def mod():
    return load_bench("ablation_transfer")


@pytest.mark.parametrize("family", ["open", "scene"])
def test_every_variant_runs_its_trial_4_model_on_the_same_held_out_layouts(ablation, mod, family):
    rows = mod.transfer(str(ablation), family, 2, 55, max_time_s=80.0)
    assert sorted((r["experiment"], r["variant"], r["layout"]) for r in rows) == sorted(
        (e, v, j) for e in (1, 2) for v in ("ilsa", "C2", "static") for j in (0, 1))
    for r in rows:  # the update after trial 1 (trials_per_block 2); static keeps the base model
        assert r["model"] == ("models/base/cereal.pt" if r["variant"] == "static"
                              else f"participants/{r['model'].split('/')[1]}/models/exp{r['experiment']}-{r['variant']}-cereal/update1.pt")
    pairs = {}
    for r in rows:  # layout j of an experiment: the same layout and trial seed under every variant
        pairs.setdefault((r["experiment"], r["layout"]), set()).add((r["layout_seed"], r["trial_seed"]))
    assert all(len(v) == 1 for v in pairs.values())
    assert len({next(iter(v)) for v in pairs.values()}) == 4  # and new ones per experiment and layout
    assert any(r["success"] for r in rows)  # trials that finish, not only time-outs
    again = mod.transfer(str(ablation), family, 1, 55, max_time_s=80.0)  # seeded: the same first trials again
    assert again == [r for r in rows if r["layout"] == 0]
    lines = mod.report(rows)
    assert lines[0].startswith("| variant |") and len(lines) == 2 + 3


def test_the_report_pairs_each_variant_with_ilsa_on_the_same_layout(mod):
    rows = [{"experiment": e, "variant": v, "layout": j, "completion_time_s": t, "success": True,
             "timed_out": False, "pauses": 0, "overrides": 0}
            for e in (1, 2) for j in (0, 1) for v, t in (("ilsa", 10.0 + e + j), ("C1", 13.0 + e + 2 * j))]
    line = next(x for x in mod.report(rows) if x.startswith("| C1 |"))
    assert "| +3.5, +3.5 |" in line  # differences 3, 4, 3, 4 over the four pairs


def test_a_user_study_and_a_task_without_an_open_table_are_refused(tmp_path, mod):
    study = tmp_path / "s"
    r = runner.invoke(app, ["init", str(study), "--protocol", str(write_tiny_protocol(tmp_path))])
    assert r.exit_code == 0, r.output
    with pytest.raises(IlsaError, match="is a user_study study; this probe reads an ablation"):
        mod.transfer(str(study), "open", 1, 0)
    with pytest.raises(IlsaError, match="cereal task only"):
        mod.held_out_layouts("pill", "open", 0, 1)
    assert json.dumps(mod.held_out_layouts("pill", "scene", 0, 1)[0].objects)
