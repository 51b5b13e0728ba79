"""Sessions with a learning model on a tiny protocol: the model chain, resume after a kill with
the model of the last completed update, a redone update, Likert re-asking, `simulate` not
depending on --jobs, and the ablation plan."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from study.cli import app
from study.logs.mcap_log import iter_trial_logs, read_questionnaires, read_trial
from study.protocol import load_protocol
from tests.bench_scripts import load_bench
from tests.study.test_resume import kill_and_resume

pytest.importorskip("ilsa.checkpoint")
runner = CliRunner()

ILSA_ONLY = """
[study]
kind = "user_study"
name = "ilsa only"
[seeds]
study = 3
[tasks]
names = ["cereal"]
trials_per_block = {trials}
timeout_s = {timeout}
[groups.G1]
conditions = ["ilsa"]
[allocation]
block_size = 1
slots = 6
[questionnaire]
after_trial = {trials}
[model]
config = "test"
train_config = "test"
[pretrain]
steps = 4
n_trajectories = 3
[finetune]
epochs = 1
{finetune_extra}
[logging]
rerun = false
"""


def _model_hash(path: Path) -> str:
    from ilsa.checkpoint import load_checkpoint, model_sha256

    ck = load_checkpoint(path)
    return model_sha256(ck.model, ck.config, ck.normalizer)


def _invoke(*args):
    r = runner.invoke(app, [str(a) for a in args], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    return r


@pytest.fixture(scope="module")
def base_dir(tmp_path_factory) -> Path:
    """One pretrained tiny base model, reused by every study in this module (--base)."""
    tmp = tmp_path_factory.mktemp("base")
    p = tmp / "p.toml"
    p.write_text(ilsa_protocol_text())
    _invoke("init", tmp / "s", "--protocol", p)
    return tmp / "s" / "models" / "base"


def ilsa_protocol_text(trials: int = 2, timeout: float = 5.0, finetune_extra: str = "") -> str:
    return ILSA_ONLY.format(trials=trials, timeout=timeout, finetune_extra=finetune_extra)


def ilsa_study(tmp: Path, base: Path, trials: int = 2, timeout: float = 5.0, finetune_extra: str = "") -> Path:
    tmp.mkdir(parents=True, exist_ok=True)
    p = tmp / "ilsa.toml"
    p.write_text(ilsa_protocol_text(trials, timeout, finetune_extra))
    d = tmp / "study"
    _invoke("init", d, "--protocol", p, "--base", base)
    return d


def test_init_refuses_a_base_checkpoint_it_could_not_run(tmp_path, base_dir):
    import shutil

    from ilsa.exceptions import StudyError
    from study.management import init_study

    p = tmp_path / "ilsa.toml"
    p.write_text(ilsa_protocol_text())
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint at all")
    with pytest.raises(StudyError, match=r"base checkpoint for cereal is not usable: .*not a checkpoint file"):
        init_study(tmp_path / "a", p, checkpoints={"cereal": garbage})
    other = tmp_path / "other"
    other.mkdir()
    shutil.copy(base_dir / "cereal.pt", other / "cereal.pt")
    from ilsa.checkpoint import load_checkpoint, save_checkpoint

    ck = load_checkpoint(base_dir / "cereal.pt")
    save_checkpoint(other / "pill.pt", ck.model, ck.config, ck.normalizer, {**ck.meta, "task": "pill"})
    with pytest.raises(StudyError, match="was pretrained for 'pill', not 'cereal'"):
        init_study(tmp_path / "b", p, checkpoints={"cereal": other / "pill.pt"})
    wrong = p.read_text().replace('config = "test"', 'config = "default"')
    (tmp_path / "default.toml").write_text(wrong)
    with pytest.raises(StudyError, match="another model configuration than the protocol's \\[model\\] config = 'default'"):
        init_study(tmp_path / "c", tmp_path / "default.toml", base_dir=base_dir)
    assert not any((tmp_path / d).exists() for d in "abc")


@pytest.mark.slow
def test_each_ilsa_trial_runs_the_model_of_the_previous_update(tmp_path, base_dir):
    d = ilsa_study(tmp_path, base_dir, trials=3)
    pid = _invoke("enroll", d).output.strip().splitlines()[-1]
    _invoke("session", d, "--participant", pid, "--operator", "sim")
    models = d / "participants" / pid / "models" / "ilsa-cereal"
    want = [_model_hash(base_dir / "cereal.pt"), _model_hash(models / "update1.pt"), _model_hash(models / "update2.pt")]
    logs = [read_trial(p) for p in iter_trial_logs(d)]
    assert [lg.metadata["trial"] for lg in logs] == [1, 2, 3]
    assert [lg.metadata["model_hash"] for lg in logs] == want
    assert all(lg.metadata["variant"] == "ilsa" and lg.metadata["operator_kind"] == "simulated" for lg in logs)
    events = [json.loads(x) for x in (d / "audit.jsonl").read_text().splitlines()]
    ups = [e["data"] for e in events if e["type"] == "model_update"]
    assert [u["after_trial"] for u in ups] == [1, 2, 3]
    assert ups[1]["from_sha256"] == ups[0]["sha256"]  # a chain: each update starts from the last
    assert len(read_questionnaires(d)) == 7


def test_after_last_trial_false_skips_the_update_no_trial_uses(tmp_path, base_dir):
    """`[finetune] after_last_trial = false` (the shipped protocols): no update after the block's
    last trial; every trial still runs the model of the update before it."""
    from study.management import next_step, open_study
    from study.session import load_state

    d = ilsa_study(tmp_path, base_dir, trials=2, finetune_extra="after_last_trial = false")
    pid = _invoke("enroll", d).output.strip().splitlines()[-1]
    _invoke("session", d, "--participant", pid)
    study = open_study(d)
    state = load_state(study.paths, pid)
    asked_before = {**state, "status": "in_progress", "blocks": [{**state["blocks"][0], "questionnaire_done": False}]}
    assert next_step(asked_before, study.protocol) == "ilsa/cereal questionnaire"  # not an update after trial 2
    events = [json.loads(x) for x in (d / "audit.jsonl").read_text().splitlines()]
    assert [e["data"]["after_trial"] for e in events if e["type"] == "model_update"] == [1]
    models = d / "participants" / pid / "models" / "ilsa-cereal"
    assert sorted(p.name for p in models.iterdir()) == ["update1.pt"]
    log2 = read_trial(d / "participants" / pid / "trials" / "ilsa" / "cereal" / "trial2.mcap")
    assert log2.metadata["model_hash"] == _model_hash(models / "update1.pt")
    assert state["status"] == "completed" and state["blocks"][0]["updates_done"] == 1
    assert len(read_questionnaires(d)) == 7


def test_after_last_trial_unset_keeps_the_old_behaviour_per_kind():
    """Unset, a user study updates after its last trial (studies made before the key) and an
    ablation does not; set, the key decides for both."""
    from study.protocol import parse_protocol
    import tomllib

    user = tomllib.loads(ilsa_protocol_text())
    assert parse_protocol(user, "u").updates_after_last_trial() is True
    user["finetune"]["after_last_trial"] = False
    assert parse_protocol(user, "u").updates_after_last_trial() is False
    for name in ("user_study.toml", "ablation.toml"):
        assert load_protocol(Path(__file__).parents[2] / "protocols" / name).updates_after_last_trial() is False
    abl = tomllib.loads((Path(__file__).parents[2] / "protocols" / "ablation.toml").read_text())
    del abl["finetune"]["after_last_trial"]
    assert parse_protocol(abl, "a").updates_after_last_trial() is False
    abl["finetune"]["after_last_trial"] = True
    assert parse_protocol(abl, "a").updates_after_last_trial() is True


@pytest.mark.slow
def test_sigkill_mid_ilsa_session_resumes_with_the_last_completed_update(tmp_path, base_dir):
    d = ilsa_study(tmp_path, base_dir, trials=2, timeout=25.0)
    pid = _invoke("enroll", d).output.strip().splitlines()[-1]
    tdir = d / "participants" / pid / "trials" / "ilsa" / "cereal"
    kill_and_resume(d, pid, tdir, first_block_trials=1)
    up1 = d / "participants" / pid / "models" / "ilsa-cereal" / "update1.pt"
    assert read_trial(tdir / "trial2.mcap").metadata["model_hash"] == _model_hash(up1)
    assert read_trial(tdir / "trial2.aborted1.mcap").metadata["model_hash"] == _model_hash(up1)


def _one_trial_then_lose_state(d: Path, **block_changes) -> tuple[str, Path]:
    """Enrol, run one trial (and its update), then change the first block's state as a crash would
    have left it; returns (participant, state file)."""
    pid = _invoke("enroll", d).output.strip().splitlines()[-1]
    _invoke("session", d, "--participant", pid, "--max-trials", "1")
    state_p = d / "participants" / pid / "state.json"
    state = json.loads(state_p.read_text())
    assert state["blocks"][0]["completed"] == [1]
    state["blocks"][0].update(**block_changes)
    if block_changes.get("completed") == []:
        state["status"] = "in_progress"
    state_p.write_text(json.dumps(state))
    return pid, state_p


@pytest.mark.slow
def test_an_update_cut_short_is_redone_from_the_logs_on_resume(tmp_path, base_dir):
    d = ilsa_study(tmp_path, base_dir, trials=2)
    # as if the process died after trial 1 was saved but before its update was recorded
    pid, _ = _one_trial_then_lose_state(d, updates_done=0, checkpoint=None, checkpoint_sha256=None)
    _invoke("session", d, "--participant", pid, "--resume")
    events = [json.loads(x) for x in (d / "audit.jsonl").read_text().splitlines()]
    assert [e["data"]["after_trial"] for e in events if e["type"] == "model_update"] == [1, 1, 2]
    log2 = read_trial(d / "participants" / pid / "trials" / "ilsa" / "cereal" / "trial2.mcap")
    assert log2.metadata["model_hash"] == _model_hash(d / "participants" / pid / "models" / "ilsa-cereal" / "update1.pt")


def test_a_trial_finished_before_its_state_save_is_kept_not_run_again(tmp_path, base_dir):
    """A kill after trial 1's log was finished and audited (trial_end) but before the state file
    recorded it: the resume counts the trial (trial_recovered), runs its update, and goes on."""
    d = ilsa_study(tmp_path, base_dir, trials=2)
    pid, state_p = _one_trial_then_lose_state(d, completed=[], updates_done=0, checkpoint=None, checkpoint_sha256=None)
    tdir = d / "participants" / pid / "trials" / "ilsa" / "cereal"
    before = (tdir / "trial1.mcap").read_bytes()
    _invoke("session", d, "--participant", pid, "--resume")
    assert (tdir / "trial1.mcap").read_bytes() == before and not list(tdir.glob("*.aborted*"))
    events = [json.loads(x) for x in (d / "audit.jsonl").read_text().splitlines()]
    [rec] = [e["data"] for e in events if e["type"] == "trial_recovered"]
    assert rec["trial"] == 1 and rec["block"] == "ilsa/cereal"
    assert [e["data"]["trial"] for e in events if e["type"] == "trial_start"] == [1, 2]
    assert [e["data"]["after_trial"] for e in events if e["type"] == "model_update"] == [1, 1, 2]
    assert json.loads(state_p.read_text())["status"] == "completed"


def test_a_changed_finished_log_is_still_kept_aside_and_run_again(tmp_path, base_dir):
    """Only a log whose SHA-256 is the one its trial_end recorded is kept as completed."""
    d = ilsa_study(tmp_path, base_dir, trials=1)
    pid, _ = _one_trial_then_lose_state(d, completed=[], questionnaire_done=False)
    log = d / "participants" / pid / "trials" / "ilsa" / "cereal" / "trial1.mcap"
    log.write_bytes(log.read_bytes()[:-100])  # no longer the file trial_end recorded
    _invoke("session", d, "--participant", pid, "--resume")
    events = [json.loads(x) for x in (d / "audit.jsonl").read_text().splitlines()]
    assert not [e for e in events if e["type"] == "trial_recovered"]
    assert [e["data"]["trial"] for e in events if e["type"] == "trial_start"] == [1, 1]
    assert (log.parent / "trial1.aborted1.mcap").exists()


def test_invalid_likert_answers_are_asked_again():
    from study.session import ask_likert_terminal

    answers = iter(["8", "x", "", " 6 ", "0", "2.5", "3"])
    told: list[str] = []
    got = ask_likert_terminal(["feel_in_control", "no_errors"], lambda item, prompt: next(answers), told.append)
    assert got == {"feel_in_control": 6, "no_errors": 3}
    assert len(told) == 5
    assert told[0] == "'8' is not an answer here: type a whole number from 1 (strongly disagree) to 7 (strongly agree), then Enter"
    assert [t.split(" is not")[0] for t in told] == ["'8'", "'x'", "''", "'0'", "'2.5'"]


@pytest.mark.slow
def test_simulate_gives_the_same_data_whatever_the_number_of_jobs(tmp_path, base_dir):
    def run(sub: str, jobs: int) -> dict:
        d = ilsa_study(tmp_path / sub, base_dir, trials=2, timeout=4.0)
        out = _invoke("simulate", d, "--participants", "2", "--jobs", str(jobs)).output.strip().splitlines()
        ids = out[-2:]
        res = {}
        for p in iter_trial_logs(d):
            lg = read_trial(p)
            res[(lg.metadata["participant"], lg.metadata["trial"])] = (
                lg.summary["steps"], [s["ee_pos"] for s in lg.steps[::20]], lg.metadata["model_hash"])  # the same models too
        return {"ids": ids, "res": res}

    a, b = run("a", 1), run("b", 2)
    assert a["ids"] == b["ids"] and len(a["res"]) == 4
    assert a["res"] == b["res"]


def test_the_ablation_plan_shares_layouts_within_an_experiment_and_shuffles_variants():
    from study.session import plan_blocks

    root = Path(__file__).resolve().parents[2]
    p = load_protocol(root / "protocols" / "ablation.toml")
    variants = tuple(p.ablation.variants)
    blocks = plan_blocks(p, study_seed=1, pseed=99, order=variants)
    assert len(blocks) == 5 * len(variants)
    for e in range(1, 6):
        bs = [b for b in blocks if b["experiment"] == e]
        assert sorted(b["variant"] for b in bs) == sorted(variants)
        assert len({b["layout_seed"] for b in bs}) == 1  # same layout sequence for every variant
    assert len({b["layout_seed"] for b in blocks}) == 5  # 5 experiments x 4 trials = 20 layouts
    orders = [tuple(b["variant"] for b in blocks if b["experiment"] == e) for e in range(1, 6)]
    assert len(set(orders)) > 1  # randomized, interleaved
    assert all(b["condition"] == ("static" if b["variant"] == "static" else "ilsa") for b in blocks)


def test_ablation_updates_share_their_seed_across_variants_and_variant_lists():
    # common random numbers for the updates: a variant's update after trial k of an experiment has
    # the same seed whichever other variants run beside it, and in whatever order
    from study.session import _seed, plan_blocks, update_seed_of

    root = Path(__file__).resolve().parents[2]
    p = load_protocol(root / "protocols" / "ablation.toml")

    def seeds(order, pseed):
        state = {"seed": pseed, "blocks": plan_blocks(p, study_seed=1, pseed=pseed, order=order)}
        return {(b["experiment"], b["variant"], k): update_seed_of(state, i, k)
                for i, b in enumerate(state["blocks"]) for k in (1, 2, 3)}

    full = seeds(tuple(p.ablation.variants), 99)
    few = seeds(("C2", "ilsa"), 7)  # another session seed: the layouts are shared (seeds.layouts)
    assert p.seeds.layouts == "shared"
    assert all(full[key] == value for key, value in few.items())
    assert len({v for (e, _, k), v in full.items() if (e, k) == (1, 2)}) == 1
    assert len(set(full.values())) == 5 * 3  # experiments and trials still differ
    # a state planned before the key came in keeps its seeds (a resumed ablation is not changed half way)
    old = {"seed": 99, "blocks": [{k: v for k, v in b.items() if k != "update_seed"}
                                  for b in plan_blocks(p, study_seed=1, pseed=99, order=("ilsa", "C2"))]}
    assert update_seed_of(old, 3, 2) == _seed(99, 29, 3, 2)


@pytest.mark.slow
def test_a_study_replayed_with_its_stored_models_gives_the_logged_times(tmp_path, base_dir):
    # bench/replay_study.py measures a participant or arbitration change on a study's own models;
    # that only means something if the unchanged code gives back exactly what the study logged
    replay_study = load_bench("replay_study")
    d = ilsa_study(tmp_path, base_dir, trials=3, timeout=8.0)
    pid = _invoke("enroll", d).output.strip().splitlines()[-1]
    _invoke("session", d, "--participant", pid, "--operator", "sim")
    keys = ("completion_time_s",) + replay_study.COUNTS
    logs = {lg.metadata["trial"]: lg for lg in map(read_trial, iter_trial_logs(d))}
    rows = replay_study.replay(str(d), {"cereal"}, {"ilsa"})
    assert [r["trial"] for r in rows] == [1, 2, 3]
    assert [r["model_hash"] for r in rows] == [logs[k].metadata["model_hash"] for k in (1, 2, 3)]
    logged = {k: [lg.summary[x] for x in keys] for k, lg in logs.items()}
    assert {r["trial"]: [r[x] for x in keys] for r in rows} == logged


def _bench_module(name: str):
    return load_bench(name)


@pytest.mark.slow
def test_the_study_probes_count_every_logged_step_once_and_score_the_base_model_as_it_ran(tmp_path, base_dir):
    # bench/study_time_budget.py splits each trial's time over phase, region and mode;
    # bench/study_agreement.py scores trial 1 with the base model the study ran
    import numpy as np

    budget_mod, agree_mod = _bench_module("study_time_budget"), _bench_module("study_agreement")
    d = ilsa_study(tmp_path, base_dir, trials=3, timeout=8.0)
    pid = _invoke("enroll", d).output.strip().splitlines()[-1]
    _invoke("session", d, "--participant", pid, "--operator", "sim")
    logs = {lg.metadata["trial"]: lg for lg in map(read_trial, iter_trial_logs(d))}
    secs, n = budget_mod.budget(d, ["cereal"], ["ilsa"], [1, 2, 3])
    assert dict(n) == {("cereal", "ilsa", k): 1 for k in (1, 2, 3)}
    for k, lg in logs.items():
        total = sum(v for key, v in secs.items() if key[:3] == ("cereal", "ilsa", k))
        assert abs(total - (lg.steps[-1]["t"] - lg.steps[0]["t"])) < 1e-9
        assert {key[5] for key in secs if key[2] == k} <= set(budget_mod.MODES)
    scores, walls = agree_mod.agreement_curves(d, "cereal", log=lambda s: None)
    assert scores.shape == (1, 3) and len(walls) == 2 and np.all((0 <= scores) & (scores <= 1))
    moving = [s for s in logs[1].steps if np.linalg.norm(s["user_action"]) >= 1e-3]
    drive = [s for s in moving if np.linalg.norm(s["a_f"][:3]) >= 0.25
             and np.dot(s["user_action"], s["a_f"][:3]) / (np.linalg.norm(s["user_action"]) * np.linalg.norm(s["a_f"][:3]))
             >= 0.5]
    assert scores[0, 0] == pytest.approx(len(drive) / len(moving))  # from the a_f the study logged


def _bench_on_a_session(tmp_path, base_dir, monkeypatch, name: str):
    """The bench script `name` loaded, and a tiny study with one simulated 3-trial ILSA session:
    (module, study directory, participant)."""
    monkeypatch.syspath_prepend(str(Path(__file__).parents[2] / "bench"))
    mod = _bench_module(name)
    d = ilsa_study(tmp_path, base_dir, trials=3, timeout=8.0)
    pid = _invoke("enroll", d).output.strip().splitlines()[-1]
    _invoke("session", d, "--participant", pid, "--operator", "sim")
    return mod, d, pid


@pytest.mark.slow
def test_the_retention_probe_scores_every_update_as_the_session_policy_would_act(tmp_path, base_dir, monkeypatch):
    # bench/ablation_retention.py scores each update checkpoint on held-out kinematic trajectories
    # in one batch; the batch must give the a_f the step-by-step session policy gives
    import numpy as np

    from ilsa.kinematic import generate_kinematic
    from ilsa.policy import Policy
    from ilsa.tasks import get_task

    mod, d, pid = _bench_on_a_session(tmp_path, base_dir, monkeypatch, "ablation_retention")
    task, base, rows = mod.retention(str(d), heldout_seed=5, n=2)
    assert task == "cereal" and [r["update"] for r in rows] == [1, 2, 3]  # one after every trial
    path = d / "participants" / pid / "models" / "ilsa-cereal" / "update2.pt"
    trajs = generate_kinematic(get_task("cereal"), n=2, seed=5)
    n_moving = sum(int((np.linalg.norm(t.actions[:, :3], axis=1) > 1e-6).sum()) for t in trajs)
    pushes = iter(mod.random_pushes(n_moving, 5))
    pol, pol_p = Policy.from_checkpoint(path), Policy.from_checkpoint(path)  # fed the same states
    f, r, p, f_p = [], [], [], []
    for traj in trajs:
        pol.reset()
        pol_p.reset()
        for s, u, a_r in zip(traj.states, traj.user, traj.actions):
            a_f = pol.act(s, u)[1]
            if np.linalg.norm(a_r[:3]) > 1e-6:
                push = next(pushes)
                f_p.append(pol_p.act(s, push)[1])  # the context holds states only
                f.append(a_f)
                r.append(a_r)
                p.append(push)
            else:
                pol_p.act(s, u)
    f, r, p, f_p = map(np.array, (f, r, p, f_p))
    assert rows[1]["mse"] == pytest.approx(float(np.mean((f[:, :3] - r[:, :3]) ** 2)), rel=1e-4)
    cos = (f[:, :3] * r[:, :3]).sum(1) / (np.linalg.norm(f[:, :3], axis=1) * np.linalg.norm(r[:, :3], axis=1))
    assert rows[1]["drives"] == pytest.approx(float(np.mean((cos >= 0.5) & (np.linalg.norm(f[:, :3], axis=1) >= 0.25))))
    cos_p = (f_p[:, :3] * p).sum(1) / (np.linalg.norm(f_p[:, :3], axis=1) * np.linalg.norm(p, axis=1))
    along = (cos_p >= 0.5) & (np.linalg.norm(f_p[:, :3], axis=1) >= 0.25)
    assert rows[1]["follows"] == pytest.approx(float(along.mean()))
    assert rows[1]["follows_against"] == pytest.approx(float(along[(p * r[:, :3]).sum(1) < 0].mean()))
    assert base["mse"] > 0
    with pytest.raises(mod.ConfigError, match="pretraining seed"):
        mod.retention(str(d), heldout_seed=0, n=2)
    with pytest.raises(mod.ConfigError, match="'pill' is not one of the study's: cereal"):
        mod.retention(str(d), heldout_seed=5, n=2, task="pill")


def test_near_target_scores_count_progress_only_where_the_arbitration_would_drive(monkeypatch):
    import numpy as np

    from ilsa.state import SLICES, STATE_DIM

    monkeypatch.syspath_prepend(str(Path(__file__).parents[2] / "bench"))
    mod = _bench_module("near_target_probe")
    states = np.zeros((5, STATE_DIM))
    states[:, SLICES["phase"].start] = 1.0  # all phase 0; the phase ends at the last step's position
    states[:, 0] = [0.0, 0.01, 0.015, 0.02, 0.03]
    user = np.array([[1.0, 0, 0], [0, 0, 1.0], [1.0, 0, 0], [1.0, 0, 0], [0, 0, 0]])
    a_f = np.array([[0.5, 0, 0.5, 0, 0, 0], [0.5, 0, 0.1, 0, 0, 0], [0.4, 0, 0, 0, 0, 0], [0.2, 0, 0, 0, 0, 0], [0] * 6])
    x = mod.near_target_scores(states, user, a_f, radius=0.025)[0]
    # step 0 is 3 cm away (out of the radius), step 4 has no input and is at the aim: steps 1-3 remain
    assert x.shape == (3, 3)
    # step 1: the push is +z, a_f mostly +x (cos 0.196): not driven, no progress; across = its x part
    np.testing.assert_allclose(x[0], [0.0, 0.0, 0.5], atol=1e-9)
    # step 2: driven, all of a_f toward the aim, nothing across
    np.testing.assert_allclose(x[1], [0.4, 1.0, 0.0], atol=1e-9)
    # step 3: along the push but below the arbitration's stillness threshold (0.25): a pause
    np.testing.assert_allclose(x[2], [0.0, 0.0, 0.0], atol=1e-9)
    assert mod.near_target_scores(states, user, a_f, radius=0.025, completed=False) == {}  # timed out in it


@pytest.mark.slow
def test_the_near_target_probe_replays_the_updates_the_study_logged(tmp_path, base_dir, monkeypatch):
    import shutil

    mod, d, pid = _bench_on_a_session(tmp_path, base_dir, monkeypatch, "near_target_probe")
    scores = mod.near_target_scores  # the tiny model's trials time out: score their last phase too
    monkeypatch.setattr(mod, "near_target_scores", lambda s, u, a, r, completed=True: scores(s, u, a, r, True))
    task, rows = mod.probe(str(d), replay=True, radius=0.5)
    assert task == "cereal"
    assert {r["model"] for r in rows} == {"base", "trial's", "replayed"}
    replayed = [r for r in rows if r["model"] == "replayed"]
    assert replayed and all(r["replay_max_diff"] < 1e-4 for r in replayed)  # the same code, the same models
    for r in rows:
        assert r["trials"] == 1 and r["steps"] > 0 and 0.0 <= r["accepted"] <= 1.0 and r["across"] >= 0.0
    with pytest.raises(mod.ConfigError, match="'pill' is not one of the study's: cereal"):
        mod.probe(str(d), task_name="pill")
    with pytest.raises(mod.ConfigError, match="--trial must be 2..3"):
        mod.probe(str(d), trial=1)
    with pytest.raises(mod.ConfigError, match="--trial must be 2..3"):
        mod.probe(str(d), trial=0)
    with pytest.raises(mod.ConfigError, match="--radius must be a positive distance"):
        mod.probe(str(d), radius=0.0)
    models = d / "participants" / pid / "models" / "ilsa-cereal"
    shutil.copy(base_dir / "cereal.pt", models / "update2.pt")  # not the checkpoint trial 3 ran
    with pytest.raises(mod.DataError, match="does not give back the a_f"):
        mod.probe(str(d))
