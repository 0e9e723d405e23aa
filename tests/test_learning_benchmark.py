"""Tests for the learning benchmark pipeline (benchmarks/learning.py, aggregate.py, make_report.py)."""

import json
import math
import os
import sys
from pathlib import Path

import numpy as np
import pytest

import maritime_env

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks import aggregate as agg  # noqa: E402
from benchmarks import learning, make_report  # noqa: E402

CONTESTANT_NAMES = {"erppo", "erppo_detection", "erppo_sample", "erppo_noamb", "erppo_sigma", "mappo", "ippo", "sac",
                    "ddqn", "qmix", "random", "lawnmower", "datum", "greedy", "oracle", "erppo_off",
                    "erppo_scratch"}


def test_plan_covers_every_contestant_and_chains_the_retraining():
    profile = learning.PROFILES["quick"]
    tasks, chains = learning.plan(profile, None, reward_check=False)
    all_tasks = tasks + [t for c in chains for t in c]
    assert {t["contestant"] for t in all_tasks} == CONTESTANT_NAMES
    assert not any(t["contestant"] == "sac" and t["action_type"] == "discrete" for t in all_tasks)
    assert not any(t["contestant"] in ("ddqn", "qmix") and t["action_type"] == "continuous" for t in all_tasks)
    for t in all_tasks:
        assert Path(t["dir"]).name == f"seed_{t['seed']}"
    assert len({t["dir"] for t in all_tasks}) == len(all_tasks)
    for pre, re in chains:  # pretraining is the main run, which keeps its model; retraining loads it
        assert pre["scenario"] == "main" and pre["save_model"]
        assert re["load_from"] == str(Path(pre["dir"]) / "model.zip")
        assert re["ocean"] == profile.retrain["ocean"]
    assert len(learning.PROFILES["full"].seeds) >= 5


def test_hyperparameters_come_from_the_yamls():
    profile = learning.PROFILES["quick"]
    hp = learning.effective_hyperparameters("mappo", "continuous", profile)
    raw = learning.load_hyperparameters("mappo", "continuous")
    assert hp["n_epochs"] == raw["n_epochs"] and hp["max_grad_norm"] == raw["max_grad_norm"]
    assert hp["n_timesteps"] == profile.ppo_timesteps and hp["n_envs"] == profile.n_envs
    assert learning.effective_hyperparameters("erppo_sample", "discrete", profile)["er_gating"] == "sample"
    sigma = learning.effective_hyperparameters("erppo_sigma", "continuous", profile)
    assert sigma["er_gating"] == "sample" and sigma["ambiguity_threshold"] == 0.1 and "dsa" in sigma
    assert "dsa" not in learning.effective_hyperparameters("erppo_noamb", "discrete", profile)
    assert learning.effective_hyperparameters("erppo", "discrete", profile)["dsa"]["survey_samples"] == \
        profile.dsa_overrides["survey_samples"]
    sac = learning.effective_hyperparameters("sac", "continuous", profile)
    assert sac["learning_starts"] == profile.off_policy_overrides["learning_starts"]
    with pytest.raises(ValueError, match="no entry"):
        learning.load_hyperparameters("sac", "discrete")


def _task(tmp_path, contestant, action_type="continuous", **extra):
    return {"profile": "smoke", "contestant": contestant, "action_type": action_type, "seed": 0,
            "dir": str(tmp_path / action_type / contestant / "seed_0"), **extra}


def test_reference_run_writes_its_folder_and_failures_are_reported(tmp_path):
    task = _task(tmp_path, "random")
    outcome = learning.run_one(task)
    assert outcome["status"] == "ok" and learning.is_done(task)
    result = json.loads((Path(task["dir"]) / "result.json").read_text())
    assert result["contestant"] == "random" and len(result["episodes"]) == learning.PROFILES["smoke"].eval_episodes
    failed = learning.run_one(_task(tmp_path, "sac", "discrete"))  # SAC has no discrete-action entry
    assert failed["status"] == "failed" and "no entry" in failed["error"]
    assert (tmp_path / "discrete" / "sac" / "seed_0" / "error.txt").read_text().startswith("ValueError")
    assert not learning.is_done(_task(tmp_path, "sac", "discrete"))


@pytest.mark.slow
def test_learner_run_end_to_end(tmp_path):
    task = _task(tmp_path, "erppo_noamb", "discrete", timesteps=1_200)
    assert learning.run_one(task)["status"] == "ok"
    result = json.loads((Path(task["dir"]) / "result.json").read_text())
    assert result["timesteps"] >= 1_200 and result["hyperparameters"]["gamma"] == 0.99
    assert (Path(task["dir"]) / "curve.csv").read_text().startswith("timesteps")
    assert not (Path(task["dir"]) / learning.PROGRESS_FILE).exists()


@pytest.mark.slow
def test_qmix_runs_or_says_why(tmp_path):
    task = _task(tmp_path, "qmix", "discrete", timesteps=600)
    outcome = learning.run_one(task)
    try:
        import torchrl  # noqa: F401
    except ImportError:
        assert outcome["status"] == "failed" and "QMIX not run" in outcome["error"]
    else:
        assert outcome["status"] == "ok", outcome
        assert json.loads((Path(task["dir"]) / "result.json").read_text())["timesteps"] >= 600


def _fake_run(root, action_type, contestant, seed, ret, confirmed, sampled=None, pos=None):
    folder = root / action_type / contestant / f"seed_{seed}"
    folder.mkdir(parents=True)
    summary = {"return": ret, "confirmed": confirmed, "confirmed_fraction": confirmed / 2, "time_to_confirm": 10.0,
               "false_confirmations": 0.0, "length": 50.0}
    if pos is not None:
        summary["pos_at_horizon"] = pos
    result = {"seed": seed, "summary": summary, "timesteps": 100, "wall_s": 1.0}
    if sampled is not None:
        result["summary_stochastic"] = {**summary, "confirmed": sampled}
    (folder / "result.json").write_text(json.dumps(result))
    (folder / "curve.csv").write_text(f"timesteps,return\n50,{ret / 2:f}\n100,{ret:f}\n")


def test_the_sampled_action_evaluation_is_aggregated_beside_the_scored_one(tmp_path, monkeypatch):
    monkeypatch.setattr(agg, "RESULTS_ROOT", tmp_path)
    monkeypatch.setattr(agg, "REPS", 50)
    root = tmp_path / "unit"
    for seed in range(2):
        _fake_run(root, "continuous", "random", seed, 0.1, 0.5, pos=0.05)
        _fake_run(root, "continuous", "oracle", seed, 1.0, 2.0, pos=0.9)
        _fake_run(root, "continuous", "lawnmower", seed, 0.6, 1.5, pos=0.5)
        _fake_run(root, "continuous", "erppo", seed, 0.5, 1.0, sampled=1.2 + seed, pos=0.3)
    result = agg.aggregate("unit")
    table = result["action_types"]["continuous"]["contestants"]
    assert table["erppo"]["confirmed_stochastic"]["mean"] == pytest.approx(1.7)
    assert "confirmed_stochastic" not in table["random"]  # a reference has no sampled-action evaluation
    assert table["erppo"]["confirmed"]["iqm"] == pytest.approx(1.0)  # the scored number stays the deterministic one
    # the README block in the task's units: one row per contestant, the sampled-action line, the profile's page
    readme = tmp_path / "README.md"
    readme.write_text("intro\n<!-- results:start (x) -->\nSTALE\n<!-- results:end -->\nafter\n")
    monkeypatch.setattr(make_report, "RESULTS_ROOT", tmp_path)
    assert make_report.main(["--profile", "unit", "--readme-only", "--readme", str(readme)]) == 0
    text = readme.read_text()
    assert "STALE" not in text and text.startswith("intro\n<!-- results:start") and text.endswith("end -->\nafter\n")
    (row,) = [line for line in text.splitlines() if line.startswith("| `lawnmower`")]
    assert "1.50" in row and "0.50" in row  # objects confirmed and POS at the horizon
    assert "`erppo` 1.70" in text and "docs/benchmarks_unit.md" in text


def test_aggregate_normalizes_per_seed_and_reports(tmp_path, monkeypatch):
    monkeypatch.setattr(agg, "RESULTS_ROOT", tmp_path)
    monkeypatch.setattr(agg, "REPS", 200)
    root = tmp_path / "unit"
    for seed in range(3):
        _fake_run(root, "continuous", "random", seed, 0.1 * (seed + 1), 0.5)
        _fake_run(root, "continuous", "oracle", seed, 1.0 + seed, 2.0)
        _fake_run(root, "continuous", "erppo", seed, 0.5 + seed, 1.5)
        _fake_run(root, "continuous", "mappo", seed, 0.2 + seed, 1.0)
    (root / "continuous" / "sac" / "seed_0").mkdir(parents=True)
    (root / "continuous" / "sac" / "seed_0" / "error.txt").write_text("RuntimeError: boom\n")
    result = agg.aggregate("unit")
    rows = {(r["contestant"], r["seed"]): r for r in result["per_seed"]}
    for seed in range(3):
        assert rows[("random", seed)]["normalized_return"] == pytest.approx(0.0)
        assert rows[("oracle", seed)]["normalized_return"] == pytest.approx(1.0)
        expected = (0.5 + seed - 0.1 * (seed + 1)) / (1.0 + seed - 0.1 * (seed + 1))
        assert rows[("erppo", seed)]["normalized_return"] == pytest.approx(expected)
    table = result["action_types"]["continuous"]
    assert table["failed"] == [{"contestant": "sac", "seed": 0, "error": "RuntimeError: boom"}]
    poi = table["probability_of_improvement"]["normalized_return"]["mappo"]
    x = np.array([rows[("erppo", s)]["normalized_return"] for s in range(3)])
    y = np.array([rows[("mappo", s)]["normalized_return"] for s in range(3)])
    expected_poi = np.mean((x[:, None] > y[None, :]) + 0.5 * (x[:, None] == y[None, :]))  # Mann-Whitney, all pairs
    assert poi["probability"] == pytest.approx(expected_poi) and 0.0 <= poi["ci_low"] <= poi["ci_high"] <= 1.0
    iqm = table["contestants"]["erppo"]["normalized_return"]
    assert iqm["ci_low"] <= iqm["iqm"] <= iqm["ci_high"]
    assert (root / "aggregate" / "per_seed.csv").exists() and (root / "aggregate" / "curves_continuous.png").exists()
    assert "git_commit" in result["machine"]
    assert agg.aggregate("unit")["action_types"] == json.loads(json.dumps(result["action_types"]))  # deterministic

    readme = tmp_path / "README.md"
    readme.write_text("# title\n\nbefore\n<!-- results:start (x) -->\nSTALE-BLOCK\n<!-- results:end -->\nafter\n")
    block = make_report.readme_block(json.loads((root / "aggregate" / "aggregate.json").read_text()))
    assert make_report.replace_block(readme, block)
    text = readme.read_text()
    assert text.startswith("# title\n\nbefore\n<!-- results:start") and text.endswith("<!-- results:end -->\nafter\n")
    assert "STALE-BLOCK" not in text and "`erppo`" in text and "`sac`" in text
    assert np.isfinite(iqm["iqm"])


def test_no_retrain_keeps_the_fingerprints_of_the_pretraining_runs():
    # --no-retrain trims the scenario from the command, not from the profile: finished runs must stay finished
    from dataclasses import replace

    for name in ("quick", "full"):
        profile = learning.PROFILES[name]
        tasks, chains = learning.plan(profile, None, reward_check=True)
        with_retrain = {t["dir"]: learning.fingerprint(t) for t in tasks + [c[0] for c in chains]}
        trimmed, no_chains = learning.plan(replace(profile, retrain=None), None, reward_check=True)
        assert not no_chains
        assert {t["dir"]: learning.fingerprint(t) for t in trimmed} == with_retrain


def test_gate_summary_per_sigma():
    gate = {
        "continuous/erppo": {"mean": 0.02, "max": 0.38, "threshold": 0.5, "fraction_at_or_above_threshold": 0.0,
                             "n_runs": 3},
        "discrete/erppo": {"mean": 0.02, "max": 0.31, "threshold": 0.5, "fraction_at_or_above_threshold": 0.0,
                           "n_runs": 3},
        "continuous/erppo_sigma": {"mean": 0.05, "max": 0.41, "threshold": 0.1, "fraction_at_or_above_threshold": 0.14,
                                   "n_runs": 3},
        "discrete/erppo_sigma": {"mean": 0.03, "max": 0.34, "threshold": 0.1, "fraction_at_or_above_threshold": 0.04,
                                 "n_runs": 3},
    }
    (text,) = [line for line in make_report._gate_lines(gate) if line]
    assert "with σ = 0.50 (`erppo`) M̂ never reached σ" in text and "largest M̂ 0.380" in text
    assert "with σ = 0.10 (`erppo_sigma`) M̂ reached σ on 4.00–14.00 % of evaluation steps" in text
    one = make_report._gate_lines({"continuous/erppo": {**gate["continuous/erppo_sigma"], "threshold": 0.5}})
    assert "reached σ on 14.00 % of" in one[-1]
    assert make_report._gate_lines({}) == []


def test_run_order_is_seed_major_with_references_last():
    tasks, chains = learning.plan(learning.PROFILES["full"], None, reward_check=True)
    ordered_chains, ordered = learning.run_order(tasks, chains)
    assert [c[0]["seed"] for c in ordered_chains] == sorted(c[0]["seed"] for c in chains)
    refs = [learning.CONTESTANTS[t["contestant"]]["algo"] == "reference" for t in ordered]
    assert refs == sorted(refs)  # every learner before every reference
    learners = [t for t, r in zip(ordered, refs, strict=True) if not r]
    assert [t["seed"] for t in learners] == sorted(t["seed"] for t in learners)
    seed0 = {(t["contestant"], t["action_type"]) for t in learners if t["seed"] == 0}
    assert {c for c, _ in seed0} >= {"erppo_sigma", "ippo", "sac", "ddqn"}  # the first seed has every learner


def test_plateau_analysis_tells_rising_from_flat_curves():
    rows, runs = [], []
    for seed in range(4):
        for ref, ret in (("random", 0.0), ("oracle", 1.0)):
            rows.append({"action_type": "continuous", "contestant": ref, "seed": seed, "status": "ok", "return": ret})
        for contestant, slope in (("erppo", 0.5), ("mappo", 0.0)):
            steps = np.linspace(10_000, 100_000, 10)
            noise = 0.01 * np.cos(seed + np.arange(10))
            curve = [{"timesteps": float(t), "return": 0.2 + slope * t / 100_000 + e}
                     for t, e in zip(steps, noise, strict=True)]
            runs.append({"action_type": "continuous", "contestant": contestant, "seed": seed, "status": "ok",
                         "curve": curve, "result": {"timesteps": 100_000}})
    plateau = agg.plateau_analysis(runs, rows, "continuous")
    assert plateau["erppo"]["verdict"] == "rising"
    assert plateau["erppo"]["slope_per_10pct_budget"] == pytest.approx(0.05, abs=0.01)  # 0.5 over the whole budget
    assert plateau["mappo"]["verdict"] == "flat" and plateau["mappo"]["n_runs"] == 4
    assert -agg.FLAT_MARGIN <= plateau["mappo"]["ci_low"] and plateau["mappo"]["ci_high"] <= agg.FLAT_MARGIN
    # the late spread is the residual SD around the trend: the noise put in (cosine, amplitude 0.01), not the slope
    assert 0.003 < plateau["erppo"]["late_spread"] < 0.012 and 0.003 < plateau["mappo"]["late_spread"] < 0.012
    assert "sac" not in plateau  # no curves, no entry
    # seeds that disagree on the trend: no slope shown, but one past the margin not ruled out either
    for r in runs:
        if r["contestant"] == "mappo":
            sign = 1 if r["seed"] % 2 else -1
            r["curve"] = [{**p, "return": 0.2 + sign * 0.3 * p["timesteps"] / 100_000} for p in r["curve"]]
    noisy = agg.plateau_analysis(runs, rows, "continuous")["mappo"]
    assert noisy["ci_low"] < 0 < noisy["ci_high"] and noisy["verdict"] == "undecided"
    # a slope the CI shows to be above 0 but inside the margin is flat: too small to matter
    for r in runs:
        if r["contestant"] == "mappo":
            r["curve"] = [{**p, "return": 0.2 + 0.02 * p["timesteps"] / 100_000 + 0.001 * math.sin(r["seed"] + i)}
                          for i, p in enumerate(r["curve"])]
    tiny = agg.plateau_analysis(runs, rows, "continuous")["mappo"]
    assert 0 < tiny["ci_low"] and tiny["verdict"] == "flat"


def test_seeds_option_splits_a_profile_and_rejects_seeds_outside_it(capsys):
    assert learning.main(["--profile", "full", "--only", "sac", "--seeds", "3,4", "--list"]) == 0
    listed = [line.split()[-1] for line in capsys.readouterr().out.splitlines()]
    assert sorted(Path(d).name for d in listed) == ["seed_3", "seed_4"]
    assert all("/continuous/sac/" in d for d in listed)
    with pytest.raises(SystemExit):
        learning.main(["--profile", "full", "--seeds", "7", "--list"])
    assert "--seeds [7] not in profile 'full': allowed [0, 1, 2, 3, 4]" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        learning.main(["--profile", "full", "--seeds", "one", "--list"])
    assert "expected comma-separated integers" in capsys.readouterr().err


def test_run_one_skips_a_run_finished_meanwhile(tmp_path, monkeypatch):
    task = {"profile": "smoke", "contestant": "random", "action_type": "continuous", "seed": 0, "scenario": "main",
            "reward_check": False, "dir": str(tmp_path / "run")}
    Path(task["dir"]).mkdir()
    learning.write_json_atomic(Path(task["dir"]) / "result.json", {"fingerprint": learning.fingerprint(task)})
    monkeypatch.setattr(learning, "_run", lambda *a: pytest.fail("a finished run was redone"))
    assert learning.run_one(task)["status"] == "skipped"


def _fake_retrain(root, contestant, seed, slope_per_budget, level, budget=100_000):
    folder = root / "retrain" / "continuous" / contestant / f"seed_{seed}"
    folder.mkdir(parents=True)
    steps = np.linspace(0, budget, 11)
    noise = 0.01 * np.sin(3 * seed + np.arange(11))
    rows = "\n".join(f"{t:.0f},{level + slope_per_budget * t / budget + e:f}" for t, e in zip(steps, noise, strict=True))
    (folder / "curve.csv").write_text("timesteps,return\n" + rows + "\n")
    (folder / "result.json").write_text(json.dumps({"seed": seed, "timesteps": budget,
                                                    "summary": {"return": level, "confirmed": 1.0}}))


def test_retrain_analysis_slopes_gap_and_ratio(tmp_path):
    from scipy import stats

    for seed in range(4):
        _fake_retrain(tmp_path, "erppo", seed, 0.4, 0.3 + 0.02 * seed)
        _fake_retrain(tmp_path, "mappo", seed, 0.2, 0.1 + 0.03 * seed)
    out = agg.retrain_analysis(tmp_path)
    e, m = out["contestants"]["erppo"], out["contestants"]["mappo"]
    assert m["slope_per_10pct_budget"] == pytest.approx(0.02, abs=0.003)
    assert e["slope_per_10pct_budget"] == pytest.approx(0.04, abs=0.003)  # 0.4 over the budget = 0.04 per 10 %
    slopes = [r["slope_per_10pct_budget"] for r in out["runs"] if r["contestant"] == "erppo"]
    ref_ci = stats.t.interval(0.95, len(slopes) - 1, loc=np.mean(slopes), scale=stats.sem(slopes))
    assert e["slope_per_10pct_budget_ci"] == pytest.approx(list(ref_ci))
    assert out["slope_ratio"] == pytest.approx(2.0, rel=0.15)  # MAPPO's slope is detectably positive
    late = {c: [r["late_return"] for r in out["runs"] if r["contestant"] == c] for c in ("erppo", "mappo")}
    ref = stats.ttest_ind(late["erppo"], late["mappo"], equal_var=False).confidence_interval(0.95)
    assert out["reward_gap_late_return_ci"] == pytest.approx([ref.low, ref.high])
    assert out["reward_gap_late_return"] == pytest.approx(np.mean(late["erppo"]) - np.mean(late["mappo"]))

    flat = tmp_path / "flat"
    for seed in range(4):  # MAPPO flat: its slope CI holds 0, so no "k times as fast"
        _fake_retrain(flat, "erppo", seed, 0.4, 0.3)
        _fake_retrain(flat, "mappo", seed, 0.0, 0.3)
    out = agg.retrain_analysis(flat)
    assert out["contestants"]["mappo"]["slope_per_10pct_budget_ci"][0] <= 0.0
    assert not np.isfinite(out["slope_ratio"])
    out.pop("_curves")
    agg_like = {"retrain": out, "action_types": {}, "settings": {}, "profile": "unit"}
    text = "\n".join(make_report._retrain_lines(agg_like["retrain"]))
    assert "no slope ratio (\"how many times as fast\"): MAPPO's retraining slope is not detectably positive" in text
    assert "per 10 % of the retraining budget" in text

    one = tmp_path / "one"  # one seed: no CI, and the report says so instead of blaming the slope
    _fake_retrain(one, "erppo", 0, 0.4, 0.3)
    _fake_retrain(one, "mappo", 0, 0.2, 0.3)
    out = agg.retrain_analysis(one)
    assert not np.isfinite(out["slope_ratio"]) and "fewer than 2 seeds" in out["slope_ratio_reason"]
    short = tmp_path / "short"  # a curve of one point has no slope: left out of the mean, not NaN-poisoning it
    for seed in range(3):
        _fake_retrain(short, "erppo", seed, 0.4, 0.3)
        _fake_retrain(short, "mappo", seed, 0.2, 0.3)
    (short / "retrain" / "continuous" / "mappo" / "seed_2" / "curve.csv").write_text("timesteps,return\n0,0.3\n")
    out = agg.retrain_analysis(short)
    assert out["contestants"]["mappo"]["slope_per_10pct_budget_n"] == 2
    assert np.isfinite(out["contestants"]["mappo"]["slope_per_10pct_budget"])


def test_short_commit_keeps_the_dirty_mark():
    from benchmarks._machine import short_commit

    assert short_commit("0123456789abcdef0123") == "0123456789ab"
    assert short_commit("0123456789abcdef0123-dirty") == "0123456789ab-dirty"


def test_write_json_atomic_keeps_the_old_file_when_a_write_fails(tmp_path):
    path = tmp_path / "runs.json"
    learning.write_json_atomic(path, {"sessions": [1]})
    loop: dict = {}
    loop["self"] = loop
    with pytest.raises(ValueError, match="Circular reference"):
        learning.write_json_atomic(path, {"sessions": [2, loop]})  # fails half-way through the dump
    assert json.loads(path.read_text()) == {"sessions": [1]}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["runs.json"]  # no temporary left behind


def test_session_log_updates_are_serialized(tmp_path):
    # two processes saving their sessions into one runs.json at once: neither update is lost
    import multiprocessing as mp

    log = tmp_path / "runs.json"
    ctx = mp.get_context("spawn")
    start = ctx.Barrier(2)  # both past their imports before either writes
    procs = [ctx.Process(target=_append_sessions, args=(str(log), name, 25, start)) for name in ("a", "b")]
    for p in procs:
        p.start()
    for p in procs:
        p.join(60)
        assert p.exitcode == 0
    ids = sorted(s["id"] for s in json.loads(log.read_text())["sessions"])
    assert ids == sorted(f"{name}{i}" for name in ("a", "b") for i in range(25))


def _append_sessions(log: str, name: str, n: int, start) -> None:
    import json as json_module

    sys.path.insert(0, str(ROOT))
    from benchmarks import learning as lrn

    path = Path(log)
    slow_read = Path.read_text

    def read_text(self, *args, **kwargs):  # widen the read-modify-write window: without the lock, updates get lost
        text = slow_read(self, *args, **kwargs)
        import time

        time.sleep(0.005)
        return text

    Path.read_text = read_text
    start.wait(30)
    for i in range(n):
        lrn.append_session(path, {"id": f"{name}{i}"})
    json_module.loads(path.read_text())


def test_a_run_folder_has_one_writer(tmp_path, monkeypatch):
    task = {"profile": "smoke", "contestant": "random", "action_type": "continuous", "seed": 0, "scenario": "main",
            "reward_check": False, "dir": str(tmp_path / "run")}
    monkeypatch.setattr(learning, "_run", lambda *a: pytest.fail("a run held by another process was started"))
    with learning._locked(Path(task["dir"]) / "run") as held:  # as if another process were running it
        assert held
        outcome = learning.run_one(task)
    assert outcome["status"] == "busy" and "another process" in outcome["error"]
    assert not (Path(task["dir"]) / "result.json").exists() and not (Path(task["dir"]) / "error.txt").exists()


def test_seeds_option_keeps_the_retraining_chain_of_its_seeds(capsys):
    assert learning.main(["--profile", "full", "--only", "erppo", "--seeds", "3", "--list"]) == 0
    listed = sorted(line.split()[-1].split("/full/")[1] for line in capsys.readouterr().out.splitlines())
    assert listed == ["continuous/erppo/seed_3", "discrete/erppo/seed_3", "retrain/continuous/erppo/seed_3"]
    with pytest.raises(SystemExit):  # an empty value (an unset shell variable) must not mean "every seed"
        learning.main(["--profile", "full", "--seeds", "", "--list"])
    assert "--seeds '': expected comma-separated integers" in capsys.readouterr().err


def test_claims_table_verdicts_follow_the_cis():
    def entry(iqm, low, high, n=5):
        return {"normalized_return": {"iqm": iqm, "ci_low": low, "ci_high": high, "n_runs": n}}

    agg_like = {
        "profile_settings": {"ppo_timesteps": 2_000_000, "off_policy_timesteps": 1_000_000},
        "action_types": {
            "continuous": {"contestants": {"erppo": entry(0.85, 0.81, 0.9), "mappo": entry(0.5, 0.4, 0.6)},
                           "probability_of_improvement": {"normalized_return": {
                               "mappo": {"probability": 0.9, "ci_low": 0.7, "ci_high": 1.0}}},
                           "plateau": {"erppo": {"late_spread": 0.01, "late_spreads": [0.01, 0.012, 0.009, 0.011]},
                                       "mappo": {"late_spread": 0.05, "late_spreads": [0.05, 0.06, 0.04, 0.05]}}},
            "discrete": {"contestants": {"erppo": entry(0.2, 0.1, 0.3), "ddqn": entry(0.7, 0.65, 0.75),
                                         "qmix": entry(0.3, 0.2, 0.4, n=2)},
                         "probability_of_improvement": {"normalized_return": {
                             "ddqn": {"probability": 0.1, "ci_low": 0.0, "ci_high": 0.3},
                             "qmix": {"probability": 0.5, "ci_low": 0.2, "ci_high": 0.8}}}},
        },
        "retrain": {"contestants": {"erppo": {}, "mappo": {}}, "reward_gap_late_return": 0.1,
                    "reward_gap_late_return_ci": [0.02, 0.18], "slope_ratio": math.nan,
                    "slope_ratio_reason": "MAPPO has fewer than 2 seeds with a slope, so its slope has no CI"},
    }
    rows = {line.split(" | ")[0].lstrip("| "): line for line in make_report.claims_lines(agg_like) if line.startswith("| ")}
    assert rows["ERPPO's normalized return stays above 0.8 (continuous)"].endswith("| reproduced |")
    assert "`sac` not run yet" in rows["MASAC converges to about 0.65 (continuous)"]
    assert "MAPPO: reproduced; SAC: not measured yet" in rows["ERPPO beats MAPPO and MASAC (continuous)"]
    assert rows["MAPPO oscillates more than ERPPO (continuous)"].endswith("| reproduced |")
    assert rows["ERPPO reaches about 0.75 (discrete)"].endswith("| not reproduced (CI below) |")
    assert "DDQN: reversed; QMIX: inconclusive (CI holds 0.5)" in rows["ERPPO beats DDQN and QMIX (discrete)"]
    assert "consistent (CI holds it); vs QMIX: DDQN higher" in rows["DDQN reaches nearly 0.7 and ends above QMIX"]
    assert "fewer than 2 seeds" in rows["Retraining in an unseen ocean: ERPPO's slope 2.13 × MAPPO's"]
    assert rows["Retraining: ERPPO's late reward above MAPPO's"].endswith("| reproduced |")
    assert make_report.claims_lines({"action_types": {}}) == []


def test_session_table_lists_every_session_and_the_summary_gives_the_range():
    machine = {"cpu_count": 2, "cpu_model": "CPU A"}
    sessions = [{"wall_s": 600.0, "max_concurrent": 1, "finished_at": "2026-01-01T00:00:00Z", "state": "finished",
                 "git_commit": "a" * 40, "machine": machine, "n_ok": 3, "n_failed": 1,
                 "cost_estimate": {"wall_s": 540.0, "unknown_runs": 2}},
                {"wall_s": 120.0, "max_concurrent": 2, "finished_at": None, "state": "running",
                 "git_commit": "b" * 12 + "-dirty", "machine": {"cpu_count": 2, "cpu_model": "CPU B"}, "n_ok": 1,
                 "n_failed": 0}]
    rows = [line for line in make_report.session_lines(sessions) if line.startswith("| ") and line[2].isdigit()]
    assert rows == ["| 1 | 2026-01-01T00:00:00Z | finished | 2 × CPU A | `aaaaaaaaaaaa` | 1 | 9.0 (+2 unknown) | 10.0 | 3 "
                    "| 1 |",
                    "| 2 | – | not finished | 2 × CPU B | `bbbbbbbbbbbb-dirty` | 2 | – | 2.0 | 1 | 0 |"]
    assert make_report._concurrency(sessions) == "1–2"
    assert make_report._concurrency(sessions[:1]) == "1"
    assert make_report.session_lines([]) == []
    assert make_report._machines(sessions) == "2 × CPU A (1 session), 2 × CPU B (1 session)"


def _wait_for(predicate, timeout=10.0):
    import time

    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.01)


def _progress(path):
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def test_progress_heartbeat_beats_while_training_and_list_tells_running_from_stopped(tmp_path, monkeypatch):
    import socket
    import subprocess
    import time

    task = {"profile": "smoke", "contestant": "random", "action_type": "continuous", "seed": 0, "scenario": "main",
            "reward_check": False, "dir": str(tmp_path / "run")}
    out = Path(task["dir"])
    out.mkdir()
    path = out / learning.PROGRESS_FILE
    with pytest.raises(ValueError, match="total_timesteps must be positive, got 0"):
        learning.Progress(out, 0)
    with pytest.raises(ValueError, match="interval_s must be positive, got 0"):
        learning.Progress(out, 10, interval_s=0)
    with learning.Progress(out, 1_000, interval_s=0.02) as progress:
        first = _progress(path)  # written on entry
        assert first["timesteps"] == 0 and first["eta_s"] is None and first["pid"] == os.getpid()
        progress.update(400)  # the thread writes it without another call
        _wait_for(lambda: (_progress(path) or {}).get("timesteps") == 400)
        saved = _progress(path)
        assert saved["fraction"] == 0.4 and saved["eta_s"] == pytest.approx(saved["elapsed_s"] * 1.5)
        state, detail = learning.run_state(task)  # this process writes it and is alive
        assert state == "running" and detail.startswith("40% (400/1000 steps") and "training ETA" in detail
        (out / "error.txt").write_text("RuntimeError: an earlier try\n")  # a retry of a failed run is running
        assert learning.run_state(task)[0] == "running"
    assert not path.exists()  # gone with the run
    assert learning.run_state(task)[0] == "failed"
    (out / "error.txt").unlink()

    dead = subprocess.Popen(["true"])
    dead.wait()
    saved["updated_unix"] = time.time()
    path.write_text(json.dumps({**saved, "pid": dead.pid}))
    state, detail = learning.run_state(task)
    assert state == "stopped" and "ETA" not in detail
    path.write_text(json.dumps({**saved, "pid": 0}))  # os.kill(0, 0) would succeed: not a live writer
    assert learning.run_state(task)[0] == "stopped"
    # on another host only the heartbeat's age tells
    path.write_text(json.dumps({**saved, "host": socket.gethostname() + "-other"}))
    assert learning.run_state(task)[0] == "running"
    path.write_text(json.dumps({**saved, "host": "elsewhere", "updated_unix": saved["updated_unix"] - 3600}))
    assert learning.run_state(task)[0] == "stopped"
    path.write_text(json.dumps({"timesteps": 3}))  # a file without the fields does not break --list
    assert learning.run_state(task) == ("stopped", "(unreadable progress.json)")

    # a run that ends, however it ends, takes its heartbeat with it; a killed run's old one goes when it restarts
    def failing_run(task_, out_, start):
        assert not path.exists()
        learning.Progress(out_, 10).write()
        raise RuntimeError("diverged")

    monkeypatch.setattr(learning, "_run", failing_run)
    assert learning.run_one(task)["status"] == "failed"
    assert not path.exists() and learning.run_state(task)[0] == "failed"


def test_curve_callback_reports_the_timesteps_to_the_heartbeat(tmp_path):
    from types import SimpleNamespace

    progress = learning.Progress(tmp_path, 1_000)
    callback = learning.CurveCallback.make(10**9, None, 1, [], 0.0, progress)
    callback.model = SimpleNamespace(num_timesteps=640)
    assert callback.on_step() and progress.timesteps == 640


def test_list_prints_the_state_and_the_progress_of_each_run(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(learning, "RESULTS_ROOT", tmp_path)
    assert learning.main(["--profile", "full", "--only", "sac", "--seeds", "2,3", "--list"]) == 0
    assert [line.split()[0] for line in capsys.readouterr().out.splitlines()] == ["todo", "todo"]
    folder = tmp_path / "full" / "continuous" / "sac" / "seed_3"
    folder.mkdir(parents=True)
    progress = learning.Progress(folder, 1_000_000)
    progress.update(250_000)
    progress.write()
    assert learning.main(["--profile", "full", "--only", "sac", "--seeds", "2,3", "--list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("todo ") and lines[1].startswith("running 25% (250000/1000000 steps")
    assert lines[1].endswith(str(folder))


def test_every_evaluation_of_a_normalized_run_uses_the_training_statistics(tmp_path, monkeypatch):
    """The curve's evaluations and the final one see the training env's VecNormalize statistics of that moment."""
    from stable_baselines3.common.vec_env import VecNormalize

    from sb3_erppo import evaluation

    runs, checks = [], []
    spec_of, build = learning.contestant_spec, learning.build_learner_run

    def normalized_spec(*args, **kwargs):
        spec = spec_of(*args, **kwargs)
        return spec.replace(hyperparams={**spec.hyperparams, "normalize": True, "n_steps": 16, "batch_size": 32})

    def recording_build(task, out):
        runs.append(build(task, out))
        return runs[-1]

    real_evaluate = evaluation.evaluate_episodes

    def checked_evaluate(policy, venv, episodes, **kwargs):
        train = runs[0].env
        assert isinstance(venv, VecNormalize) and not venv.training
        checks.append(all(np.array_equal(venv.obs_rms[k].mean, train.obs_rms[k].mean)
                          and np.array_equal(venv.obs_rms[k].var, train.obs_rms[k].var) for k in train.obs_rms))
        return real_evaluate(policy, venv, episodes, **kwargs)

    monkeypatch.setattr(learning, "contestant_spec", normalized_spec)
    monkeypatch.setattr(learning, "build_learner_run", recording_build)
    monkeypatch.setattr(evaluation, "evaluate_episodes", checked_evaluate)
    task = _task(tmp_path, "mappo", timesteps=256)
    outcome = learning.run_one(task)
    assert outcome["status"] == "ok", outcome
    # the curve points, then the final evaluation, deterministic and with sampled actions
    assert len(checks) == learning.PROFILES["smoke"].curve_points + 2 and all(checks), checks


def test_an_erppo_run_records_what_explains_it(tmp_path):
    """ERPPO's own metrics per update (L1 fraction, σ in force, unknown fraction) and M̂ on evaluation."""
    profile = learning.PROFILES["smoke"]
    dsa_path = tmp_path / "dsa_learner.pt"
    learning.fit_dsa_learner(profile, dsa_path)
    task = _task(tmp_path, "erppo", dsa_learner=str(dsa_path))
    assert learning.run_one(task)["status"] == "ok"
    result = json.loads((Path(task["dir"]) / "result.json").read_text())
    updates = result["er_metrics"]["per_update"]
    assert updates and all(0.0 <= u["er_l1_fraction"] <= 1.0 for u in updates)
    assert all(u["ambiguity_threshold"] == result["hyperparameters"]["ambiguity_threshold"] for u in updates)
    assert "ambiguity_unknown_fraction" in result["er_metrics"]["mean"]
    evaluation = result["ambiguity_on_evaluation"]
    assert evaluation["threshold"] == result["hyperparameters"]["ambiguity_threshold"]
    assert 0.0 <= evaluation["unknown_fraction"] <= 1.0 and set(evaluation["quantiles"]) == {"q0.1", "q0.5", "q0.9"}


def test_contestants_and_references_are_scored_on_the_same_episodes(tmp_path, monkeypatch):
    """A learner's final evaluation and every reference's see identical initial states, listed in the results; the
    training copies use the seed's own stream, disjoint from the evaluation episodes."""
    from sb3_erppo.evaluation import EpisodeList, stream_seed

    profile = learning.PROFILES["smoke"]
    monkeypatch.setattr(profile, "eval_episodes", 5)  # more episodes than the smoke profile's two eval copies
    results = {}
    for contestant in ("mappo", "datum", "lawnmower", "random"):
        task = _task(tmp_path, contestant, timesteps=256) if contestant == "mappo" else _task(tmp_path, contestant)
        assert learning.run_one(task)["status"] == "ok"
        results[contestant] = json.loads((Path(task["dir"]) / "result.json").read_text())
    states = {c: [e["initial_state"] for e in r["episodes"]] for c, r in results.items()}
    assert len(states["mappo"]) == 5 and len(set(states["mappo"])) == 5
    assert all(s == states["mappo"] for s in states.values()), states
    expected = EpisodeList.for_seed(0, 5)
    for r in results.values():
        assert r["episode_list"] == expected.to_dict()
        assert [e["episode_seed"] for e in r["episodes"]] == expected.seeds
    assert results["mappo"]["train_seed"] == stream_seed(0, "train", 0)
    assert not set(range(results["mappo"]["train_seed"], results["mappo"]["train_seed"] + 1024)) & set(expected.seeds)


def test_normalization_by_the_best_non_privileged_reference():
    """0 = random, 1 = the better of lawnmower and datum rule (by mean return over seeds) on the same seed."""
    from benchmarks import aggregate

    def run(contestant, seed, ret):
        return {"action_type": "continuous", "contestant": contestant, "seed": seed, "status": "ok", "dir": "",
                "result": {"summary": {m: 0.0 for m in aggregate.METRICS} | {"return": ret, "confirmed": 0.0}}}

    runs = [run("random", 0, 1.0), run("random", 1, 2.0), run("oracle", 0, 11.0), run("oracle", 1, 12.0),
            run("lawnmower", 0, 3.0), run("lawnmower", 1, 4.0), run("datum", 0, 5.0), run("datum", 1, 2.5),
            run("mappo", 0, 3.0), run("mappo", 1, 4.0)]
    rows = {(r["contestant"], r["seed"]): r for r in aggregate.per_seed_table(runs)}
    assert aggregate.best_reference(runs) == {"continuous": "datum"}  # mean 3.75 against 3.5
    assert rows[("mappo", 0)]["normalized_return_reference"] == pytest.approx((3 - 1) / (5 - 1))
    assert rows[("mappo", 1)]["normalized_return_reference"] == pytest.approx((4 - 2) / (2.5 - 2))
    assert rows[("mappo", 0)]["normalized_return"] == pytest.approx((3 - 1) / (11 - 1))  # the oracle's, next to it
    assert rows[("mappo", 0)]["normalization_reference"] == "datum"


def test_a_dirty_tree_is_refused_unless_allowed(monkeypatch, capsys):
    from benchmarks import _machine

    monkeypatch.setattr(_machine, "git_commit", lambda: "0123abc-dirty")
    with pytest.raises(SystemExit):
        learning.main(["--profile", "smoke", "--only", "random", "--no-retrain"])
    err = capsys.readouterr().err
    assert "0123abc-dirty" in err and "uncommitted changes" in err and "--allow-dirty" in err


@pytest.mark.slow
def test_runs_spread_over_a_two_node_ray_cluster_on_the_loopback(tmp_path, monkeypatch):
    """``--ray-address`` against a real cluster: a head and a second node, each with 1 CPU of its own, both bound to
    127.0.0.1 (Ray's ``cluster_utils.Cluster``, which runs ``ray start`` for each node). The driver's tasks run on
    both nodes and write their results where the driver expects them."""
    pytest.importorskip("ray")
    from ray.cluster_utils import Cluster

    monkeypatch.setattr(learning, "RESULTS_ROOT", tmp_path)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "node_ip_address": "127.0.0.1",
                                                            "include_dashboard": False})
    try:
        cluster.add_node(num_cpus=1, node_ip_address="127.0.0.1")
        cluster.wait_for_nodes()
        assert learning.main(["--profile", "smoke", "--only", "random,lawnmower,datum,oracle", "--no-retrain",
                              "--no-reward-check", "--allow-dirty", "--ray-address", cluster.address]) == 0
    finally:
        import ray

        ray.shutdown()
        cluster.shutdown()
    results = [json.loads(p.read_text()) for p in sorted(tmp_path.glob("smoke/*/*/seed_*/result.json"))]
    planned = {d.parent.name for d in tmp_path.glob("smoke/*/*/seed_*")}
    assert {"random", "lawnmower", "datum", "oracle"} <= planned
    assert len(results) >= 4 and all(r["summary"]["episodes"] > 0 for r in results)
    assert len({r["ray_node_id"] for r in results}) == 2, [r["ray_node_id"] for r in results]


def test_the_cost_estimate_comes_from_measured_speeds(tmp_path, monkeypatch):
    monkeypatch.setattr(learning, "RESULTS_ROOT", tmp_path)

    def finished(profile, contestant, seed, timesteps, wall_s, preset="sar"):
        folder = tmp_path / profile / "continuous" / contestant / f"seed_{seed}"
        folder.mkdir(parents=True)
        (folder / "result.json").write_text(json.dumps({"contestant": contestant, "timesteps": timesteps,
                                                        "wall_s": wall_s, "env_config": {"preset": preset}}))

    finished("old", "erppo", 0, 1000, 10.0)  # 0.01 s per agent-step
    finished("old", "erppo", 1, 1000, 30.0)
    finished("old", "erppo", 2, 1000, 20.0)  # median 0.02
    finished("old", "mappo", 0, 1000, 5.0, preset="paper")  # another preset: not a measure of sar
    finished("old", "greedy", 0, 0, 40.0)
    finished("old/references_paper", "greedy", 0, 0, 7.0, preset="paper")  # a reference of another preset
    finished("old", "ddqn", 0, 1000, 3.0)  # off-policy: sac borrows it
    profile = learning.PROFILES["sar"]
    tasks = [{"contestant": "erppo", "dir": "a", "timesteps": 5000}, {"contestant": "mappo", "dir": "b"},
             {"contestant": "greedy", "dir": "c"}, {"contestant": "greedy", "dir": "e", "preset": "paper"},
             {"contestant": "sac", "dir": "d"}, {"contestant": "ippo", "dir": "f", "preset": "storm"}]
    cost = learning.estimate_cost(tasks, profile, concurrent=2)
    # erppo 0.02 × 5000; mappo borrows its family's (erppo's) speed at the profile's budget; greedy its wall time on
    # each preset; sac the off-policy family's at the off-policy budget; ippo on storm (never run there) is unknown
    expected = 0.02 * 5000 + 0.02 * profile.ppo_timesteps + 40.0 + 7.0 + 0.003 * profile.off_policy_timesteps
    assert cost["run_seconds"] == pytest.approx(expected) and cost["wall_s"] == pytest.approx(expected / 2)
    assert cost["unknown_runs"] == 1 and cost["sessions"] == pytest.approx(expected / 2 / learning.SESSION_S)
    assert "of its family" in cost["basis"]["mappo"] and "of its family" in cost["basis"]["sac"]
    text = learning.describe_cost(cost)
    assert f"{expected / 2 / 60:.0f} min with 2 at once" in text and "1 of unknown cost" in text


def test_results_of_other_settings_are_left_out_of_the_aggregate(tmp_path, monkeypatch):
    profile = learning.PROFILES["smoke"]
    tasks, _ = learning.plan(profile, {"random", "lawnmower"}, reward_check=True)
    monkeypatch.setattr(agg, "_rel", lambda path: str(path))
    runs = []
    for i, task in enumerate(tasks[:2]):
        fingerprint = learning.fingerprint(task) if i == 0 else "0123456789abcdef"  # the second: other settings
        runs.append({"action_type": task["action_type"], "contestant": task["contestant"], "seed": task["seed"],
                     "dir": str(Path(task["dir"])), "status": "ok", "result": {"fingerprint": fingerprint}, "curve": []})
    marked = agg.mark_stale(runs, "smoke")
    assert [r["status"] for r in marked] == ["ok", "stale"]
    assert "0123456789abcdef" in marked[1]["error"] and "result" not in marked[1]
    assert agg.mark_stale(runs, "not-a-profile") == runs  # a folder of no known profile is taken as it is


def test_a_learner_trained_with_other_hyperparameters_is_stale(tmp_path, monkeypatch):
    profile = learning.PROFILES["smoke"]
    tasks, _ = learning.plan(profile, {"mappo"}, reward_check=False)
    task = {**tasks[0], "dir": str(tmp_path / "run")}
    hp = learning.effective_hyperparameters(task["contestant"], task["action_type"], profile, task.get("timesteps"))
    result = {"kind": "learner", "fingerprint": learning.fingerprint(task), "hyperparameters": hp}
    (tmp_path / "run").mkdir()
    learning.write_json_atomic(tmp_path / "run" / "result.json", result)
    assert learning.is_done(task) and not learning.hyperparameters_changed(task, result)
    # the YAML's step size changes after the run: its result is stale, for the runner and for the aggregate
    changed = {**result, "hyperparameters": {**hp, "learning_rate": 123.0}}
    learning.write_json_atomic(tmp_path / "run" / "result.json", changed)
    assert learning.hyperparameters_changed(task, changed) and not learning.is_done(task)
    monkeypatch.setattr(agg, "_rel", lambda path: str(path))
    monkeypatch.setattr(learning, "plan", lambda *a, **k: ([task], []))
    run = {"action_type": task["action_type"], "contestant": task["contestant"], "seed": task["seed"],
           "dir": task["dir"], "status": "ok", "result": changed, "curve": []}
    marked = agg.mark_stale([run], "smoke")
    assert marked[0]["status"] == "stale" and "other hyperparameters" in marked[0]["error"]
    # a profile outside HYPERPARAMETERS_CHECKED keeps its runs (each ran with its commit's YAML)
    assert not learning.hyperparameters_changed({**task, "profile": "full"}, changed)


def test_action_types_option_splits_a_profile_and_rejects_others(capsys):
    assert learning.main(["--profile", "sar", "--only", "greedy", "--action-types", "discrete", "--list"]) == 0
    listed = [line.split()[-1] for line in capsys.readouterr().out.splitlines()]
    assert len(listed) == 5 and all("/discrete/greedy/" in d for d in listed)
    with pytest.raises(SystemExit):
        learning.main(["--profile", "sar", "--action-types", "hover", "--list"])
    assert "--action-types ['hover'] not in profile 'sar': allowed ['continuous', 'discrete']" in capsys.readouterr().err


def test_the_paper_retraining_has_references_in_its_unseen_ocean_and_redoes_no_other_run(monkeypatch):
    from dataclasses import replace

    profile = learning.PROFILES["paper"]
    ocean = profile.retrain["ocean"]
    base = maritime_env.make_config("paper")
    for key, (low, high) in ocean.items():  # outside the pretraining ranges, not their harsher half
        assert low > getattr(base, key)[1] or high < getattr(base, key)[0], key
    tasks, chains = learning.plan(profile, None, reward_check=False)
    refs = [t for t in tasks if t["scenario"] == "retrain"]
    assert {t["contestant"] for t in refs} == set(learning.RETRAIN_REFERENCES)
    assert all(t["ocean"] == ocean and "/retrain/discrete/" in t["dir"] for t in refs)
    assert len(chains) == 2 * len(profile.seeds)
    # the scenario changes no fingerprint but those of the runs that pretrain it (they keep their model)
    after = {t["dir"]: learning.fingerprint(t) for t in tasks + [c[0] for c in chains]}
    monkeypatch.setitem(learning.PROFILES, "paper", replace(profile, retrain=None))  # the profile without it
    bare, _ = learning.plan(learning.PROFILES["paper"], None, reward_check=False)
    before = {t["dir"]: learning.fingerprint(t) for t in bare}
    changed = {d for d in before if before[d] != after[d]}
    assert changed == {c[0]["dir"] for c in chains}


def test_retrain_analysis_scores_the_references_of_the_unseen_ocean(tmp_path):
    for seed in range(3):
        _fake_retrain(tmp_path, "erppo", seed, 0.4, 0.3)
        _fake_retrain(tmp_path, "mappo", seed, 0.2, 0.3)
        folder = tmp_path / "retrain" / "continuous" / "greedy" / f"seed_{seed}"
        folder.mkdir(parents=True)
        (folder / "result.json").write_text(json.dumps({
            "seed": seed, "kind": "reference", "env_config": {"preset": "paper", "wave_amplitude_range": [90.0, 150.0]},
            "summary": {"return": 0.5, "confirmed": 1.0 + 0.5 * seed, "pos_at_horizon": 0.4}}))
    out = agg.retrain_analysis(tmp_path)
    assert set(out["contestants"]) == {"erppo", "mappo"}  # a reference has no curve: it is not a retraining contestant
    greedy = out["references"]["continuous/greedy"]
    assert greedy["confirmed"] == pytest.approx(1.5) and greedy["n_runs"] == 3 and greedy["confirmed_ci"][0] < 1.5
    out.pop("_curves")
    text = "\n".join(make_report._retrain_lines(out))
    assert "`wave_amplitude_range` (90.0, 150.0)" in text and "`continuous/greedy` 1.50" in text


def test_a_retraining_chain_reruns_its_pretraining_run_when_its_model_is_gone(tmp_path, monkeypatch):
    profile = learning.PROFILES["paper"]
    monkeypatch.setattr(learning, "RESULTS_ROOT", tmp_path)
    _, chains = learning.plan(profile, {"erppo"}, reward_check=False)
    pre, re = chains[0]
    out = Path(pre["dir"])
    out.mkdir(parents=True)
    # the pretraining run finished (its result carries the current fingerprint), its model never left its machine
    (out / "result.json").write_text(json.dumps({"fingerprint": learning.fingerprint(pre)}))
    assert learning.is_done(pre) and learning.pretraining_files_missing(pre)
    assert learning.mark_pretraining_redo([[pre, re]], lambda t: not learning.is_done(t)) == 1
    assert pre["redo_for_retrain"] and learning.run_state(pre)[0] == "redo"
    # the flag that reruns it is not part of what the run measures
    assert learning.fingerprint(pre) == learning.fingerprint({k: v for k, v in pre.items() if k != "redo_for_retrain"})
    del pre["redo_for_retrain"]
    (out / "model.zip").write_bytes(b"x")
    assert learning.pretraining_files_missing(pre)  # erppo has a DSA learner: its file is needed too
    (out / "dsa_learner.pt").write_bytes(b"x")
    assert not learning.pretraining_files_missing(pre)
    assert learning.mark_pretraining_redo([[pre, re]], lambda t: not learning.is_done(t)) == 0
    # nothing to redo once the retraining run is done
    (out / "model.zip").unlink()
    assert learning.mark_pretraining_redo([[pre, re]], lambda t: False) == 0


def test_a_missing_pretrained_dsa_learner_is_an_error_not_the_shared_one(tmp_path, monkeypatch):
    monkeypatch.setattr(learning, "RESULTS_ROOT", tmp_path)
    _, chains = learning.plan(learning.PROFILES["smoke"], {"erppo"}, reward_check=False)
    _, re = chains[0]
    re = {**re, "load_from": str(tmp_path / "pre" / "model.zip"), "dsa_learner": str(tmp_path / "shared.pt")}
    with pytest.raises(FileNotFoundError, match="the pretraining run's DSA learner is missing"):
        learning.build_learner_run(re, tmp_path / "out")
