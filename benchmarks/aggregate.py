"""Aggregate a learning-benchmark profile: per-seed numbers, rliable statistics, plots.

Reads only the run folders written by ``benchmarks/learning.py`` and writes
``benchmarks/results/learning/<profile>/aggregate/``:

- ``per_seed.csv``: one row per run (failed runs included, with their error), every metric of its evaluation and
  the normalized scores;
- ``aggregate.json``: the same per-seed numbers plus, per action type and contestant, the interquartile mean (IQM)
  with a stratified-bootstrap 95 % CI of the normalized return and of objects confirmed per episode, the means of
  time to confirm and false confirmations, the probability of improvement of ERPPO over every other contestant
  (with its CI), the retraining scenario's slopes and reward gap, the machine and the git commit;
- per action type and learner, ``plateau``: the slope of the normalized return over the second half of training
  (per 10 % of the budget, CI over seeds): whether the curves flattened (rising, falling, flat within
  ±``FLAT_MARGIN``, or undecided);
- ``curves_<action_type>.png`` (normalized return during training), ``profile_<action_type>.png`` (performance
  profiles), ``retrain.png`` (the retraining scenario).

Normalized return (issue 6): (R − R_random) / (R_oracle − R_random), with R_random and R_oracle the references'
returns on the *same* evaluation episodes (same seed, same action type). ``normalized_confirmed`` applies the same
formula to objects confirmed per episode.

Statistics follow rliable (Agarwal et al. 2021): IQM over runs, percentile stratified bootstrap (``reps`` resamples,
``random_state`` fixed), probability of improvement P(X > Y) of the Mann-Whitney kind. With one task per action type,
the stratification is over seeds only.

Run: ``python benchmarks/aggregate.py --profile quick``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.learning import CONTESTANTS, PROFILES, RESULTS_ROOT, write_json_atomic  # noqa: E402

METRICS = ("return", "confirmed", "confirmed_fraction", "time_to_confirm", "time_to_first_confirm", "pos_at_horizon",
           "false_confirmations", "length")
REFERENCE = "erppo"
RANDOM_STATE = 0
#: which code drew the bootstrap resamples (recorded in aggregate.json)
BOOTSTRAP_IMPLEMENTATION = "rliable.library.get_interval_estimates (percentile, stratified over runs)"
REPS = 2_000  # rliable's default for profiles; 10 000 took minutes on 2 shared cores


def _load_runs(profile_dir: Path) -> list[dict[str, Any]]:
    """Every main-scenario run: its result.json, or its error."""
    runs = []
    for action_dir in sorted(p for p in profile_dir.iterdir() if p.is_dir() and p.name in ("continuous", "discrete")):
        for contestant_dir in sorted(p for p in action_dir.iterdir() if p.is_dir()):
            for seed_dir in sorted(contestant_dir.glob("seed_*")):
                result_path, error_path = seed_dir / "result.json", seed_dir / "error.txt"
                base = {"action_type": action_dir.name, "contestant": contestant_dir.name,
                        "seed": int(seed_dir.name.split("_")[1]), "dir": _rel(seed_dir)}
                if result_path.exists():
                    result = json.loads(result_path.read_text())
                    curve = _read_curve(seed_dir / "curve.csv")
                    runs.append({**base, "status": "ok", "result": result, "curve": curve})
                elif error_path.exists():
                    runs.append({**base, "status": "failed", "error": error_path.read_text().splitlines()[0]})
    return runs


def mark_stale(runs: list[dict[str, Any]], profile: str) -> list[dict[str, Any]]:
    """The runs, each finished one whose result was made with other settings than the profile's plan holds now (its
    fingerprint differs: another simulator version, budget or protocol; or, in a profile of
    :data:`benchmarks.learning.HYPERPARAMETERS_CHECKED`, its YAML's hyperparameters) marked ``"stale"`` with the
    reason, so that
    no aggregate mixes it with current results. Profiles outside :data:`PROFILES` are taken as they are."""
    from benchmarks import learning

    if profile not in PROFILES:
        return runs
    tasks, chains = learning.plan(PROFILES[profile], None, reward_check=True)
    by_dir = {_rel(Path(t["dir"])): t for t in tasks + [t for chain in chains for t in chain]}
    out = []
    for run in runs:
        task = by_dir.get(run["dir"])
        if run["status"] == "ok" and task is not None:
            other = {**task, "reward_check": not task.get("reward_check")}  # finished with or without the check
            current = {learning.fingerprint(task), learning.fingerprint(other)}
            if run["result"].get("fingerprint") not in current:
                run = {k: v for k, v in run.items() if k not in ("result", "curve")} | {
                    "status": "stale", "error": f"stale: made with other settings (fingerprint "
                                                f"{run['result'].get('fingerprint')}); rerun it"}
            elif learning.hyperparameters_changed(task, run["result"]):
                run = {k: v for k, v in run.items() if k not in ("result", "curve")} | {
                    "status": "stale", "error": "stale: trained with other hyperparameters than its YAML gives now; "
                                                "rerun it"}
        out.append(run)
    return out


def _rel(path: Path) -> str:
    try:
        return str(path.relative_to(ROOT))
    except ValueError:
        return str(path)


def _read_curve(path: Path) -> list[dict[str, float]]:
    if not path.exists() or path.stat().st_size == 0:
        return []
    with open(path) as handle:
        return [{k: float(v) if v not in ("", "nan") else math.nan for k, v in row.items()} for row in csv.DictReader(handle)]


def _normalize(value: float, low: float, high: float) -> float:
    if not (np.isfinite(value) and np.isfinite(low) and np.isfinite(high)) or high == low:
        return math.nan
    return (value - low) / (high - low)


#: the references that know no more than the agents; the best of them (highest mean return over the seeds, per action
#: type) is the 1 of ``normalized_return_reference``
NON_PRIVILEGED = ("lawnmower", "datum", "greedy")


def best_reference(runs: list[dict[str, Any]]) -> dict[str, str]:
    """Per action type, the non-privileged reference with the highest mean return over its seeds."""
    means: dict[tuple[str, str], list[float]] = {}
    for run in runs:
        if run["status"] == "ok" and run["contestant"] in NON_PRIVILEGED:
            means.setdefault((run["action_type"], run["contestant"]), []).append(run["result"]["summary"]["return"])
    best: dict[str, str] = {}
    for (action_type, name), values in sorted(means.items()):
        if action_type not in best or np.mean(values) > np.mean(means[(action_type, best[action_type])]):
            best[action_type] = name
    return best


def per_seed_table(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per run. ``normalized_return`` / ``normalized_confirmed``: 0 = random, 1 = the oracle (privileged: it
    knows the true positions); ``normalized_return_reference``: 0 = random, 1 = the best non-privileged reference
    (:func:`best_reference`, named in ``normalization_reference``), on the same seed's episodes."""
    refs: dict[tuple[str, str, int], dict[str, float]] = {}
    for run in runs:
        if run["status"] == "ok" and run["contestant"] in ("random", "oracle", *NON_PRIVILEGED):
            refs[(run["action_type"], run["contestant"], run["seed"])] = run["result"]["summary"]
    best = best_reference(runs)
    rows = []
    for run in runs:
        row: dict[str, Any] = {k: run[k] for k in ("action_type", "contestant", "seed", "status", "dir")}
        if run["status"] != "ok":
            row["error"] = run["error"]
            rows.append(row)
            continue
        summary = run["result"]["summary"]
        for metric in METRICS:
            row[metric] = summary.get(metric, math.nan)
        # a learner's final evaluation with sampled actions, beside the scored deterministic one
        row["confirmed_stochastic"] = (run["result"].get("summary_stochastic") or {}).get("confirmed", math.nan)
        rnd = refs.get((run["action_type"], "random", run["seed"]))
        orc = refs.get((run["action_type"], "oracle", run["seed"]))
        for name, metric in (("normalized_return", "return"), ("normalized_confirmed", "confirmed")):
            row[name] = (_normalize(summary[metric], rnd[metric], orc[metric]) if rnd and orc else math.nan)
        ref_name = best.get(run["action_type"])
        ref = refs.get((run["action_type"], ref_name, run["seed"])) if ref_name else None
        row["normalization_reference"] = ref_name or ""
        row["normalized_return_reference"] = _normalize(summary["return"], rnd["return"], ref["return"]) \
            if rnd and ref else math.nan
        row["timesteps"] = run["result"].get("timesteps", 0)
        row["wall_s"] = run["result"].get("wall_s", math.nan)
        row["git_commit"] = run["result"].get("git_commit", "")
        row["error"] = ""
        rows.append(row)
    return rows


def _rliable_library() -> Any:
    """rliable's library, made to work with arch >= 8 (needed with pandas 3: arch 7 does not import there).

    rliable 1.2 passes ``random_state=`` to arch's bootstrap classes, which arch 8 renamed ``seed=`` (and now takes
    any unknown keyword for data). The shim maps the one onto the other. rliable draws its resampling indices from
    numpy's global generator, so every call here also seeds it with :data:`RANDOM_STATE`.
    """
    import inspect

    try:
        import arch.bootstrap as arch_bs
        from rliable import library as rly
    except (ImportError, TypeError) as exc:  # arch 7 under pandas 3 fails at import (TypeError in a decorator)
        global BOOTSTRAP_IMPLEMENTATION
        BOOTSTRAP_IMPLEMENTATION = (f"numpy percentile stratified bootstrap; rliable.library did not import "
                                    f"({type(exc).__name__} inside arch: arch < 8 with pandas >= 3)")
        return None

    for cls in (arch_bs.IIDBootstrap, arch_bs.IndependentSamplesBootstrap):
        init = cls.__init__
        if "random_state" in inspect.signature(init).parameters or getattr(init, "_random_state_shim", False):
            continue

        def wrapped(self: Any, *args: Any, random_state: Any = None, seed: Any = None, _init: Any = init,
                    **kwargs: Any) -> None:
            _init(self, *args, seed=seed if seed is not None else random_state, **kwargs)

        wrapped._random_state_shim = True  # type: ignore[attr-defined]
        cls.__init__ = wrapped
    np.random.seed(RANDOM_STATE)
    return rly


def _interval_estimates(score_dict: dict[str, Any], func: Any) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """rliable's ``get_interval_estimates`` (percentile CIs, stratified bootstrap over runs); the same computation in
    numpy when rliable.library cannot be imported. Values: one (runs × tasks) array, or a list of them (one per
    argument of ``func``, each resampled independently, as rliable's StratifiedIndependentBootstrap does)."""
    rly = _rliable_library()
    if rly is not None:
        return rly.get_interval_estimates(score_dict, func, reps=REPS, random_state=np.random.RandomState(RANDOM_STATE))
    rng = np.random.RandomState(RANDOM_STATE)
    point, interval = {}, {}
    for key, value in score_dict.items():
        arrays = value if isinstance(value, (list, tuple)) else [value]
        point[key] = np.asarray(func(*arrays))
        samples = []
        for _ in range(REPS):
            resampled = []
            for array in arrays:  # resample runs within each task (the strata)
                rows = rng.randint(0, array.shape[0], size=array.shape)
                resampled.append(np.take_along_axis(array, rows, axis=0))
            samples.append(func(*resampled))
        interval[key] = np.percentile(np.asarray(samples), [2.5, 97.5], axis=0)
    return point, interval


def _iqm_with_ci(scores: dict[str, np.ndarray]) -> dict[str, dict[str, float]]:
    from rliable import metrics

    finite = {k: v for k, v in scores.items() if v.size and np.all(np.isfinite(v))}
    if not finite:
        return {}
    point, interval = _interval_estimates(finite, lambda x: np.array([metrics.aggregate_iqm(x)]))
    return {k: {"iqm": float(point[k][0]), "ci_low": float(interval[k][0, 0]), "ci_high": float(interval[k][1, 0]),
                "n_runs": int(finite[k].shape[0])} for k in finite}


def _probability_of_improvement(scores: dict[str, np.ndarray], reference: str) -> dict[str, dict[str, float]]:
    from rliable import metrics

    if reference not in scores or not np.all(np.isfinite(scores[reference])):
        return {}
    pairs = {name: [scores[reference], s] for name, s in scores.items()
             if name != reference and s.size and np.all(np.isfinite(s))}
    if not pairs:
        return {}
    point, interval = _interval_estimates(pairs, lambda x, y: np.array([metrics.probability_of_improvement(x, y)]))
    return {k: {"probability": float(point[k][0]), "ci_low": float(interval[k][0, 0]),
                "ci_high": float(interval[k][1, 0])} for k in pairs}


def aggregate_action_type(rows: list[dict[str, Any]], action_type: str) -> dict[str, Any]:
    ok = [r for r in rows if r["action_type"] == action_type and r["status"] == "ok"]
    contestants = [c for c in CONTESTANTS if any(r["contestant"] == c for r in ok)]
    out: dict[str, Any] = {"contestants": {}}
    score_sets = {}
    scores = ["normalized_return", "normalized_confirmed", "confirmed"]
    if any(np.isfinite(r.get("pos_at_horizon", math.nan)) for r in ok):  # the task's own units, beside confirmations
        scores.append("pos_at_horizon")
    if any(np.isfinite(r.get("normalized_return_reference", math.nan)) for r in ok):  # results with the datum rule
        scores.append("normalized_return_reference")
    for score in scores:
        score_sets[score] = {c: np.array([[r[score]] for r in ok if r["contestant"] == c], dtype=np.float64)
                             for c in contestants}
    iqm = {score: _iqm_with_ci(s) for score, s in score_sets.items()}
    for c in contestants:
        mine = [r for r in ok if r["contestant"] == c]
        entry: dict[str, Any] = {"n_runs": len(mine), "seeds": sorted(r["seed"] for r in mine)}
        for score in score_sets:
            entry[score] = iqm[score].get(c)
        for metric in ("return", "time_to_confirm", "false_confirmations", "length", "confirmed_stochastic"):
            values = np.array([r[metric] for r in mine], dtype=np.float64)
            values = values[np.isfinite(values)]
            if metric == "confirmed_stochastic" and not values.size:  # references, and results from before it
                continue
            entry[metric] = {"mean": float(values.mean()) if values.size else math.nan,
                             "std": float(values.std(ddof=1)) if values.size > 1 else math.nan,
                             "n_runs": int(values.size)}
        entry["wall_s_mean"] = float(np.mean([r["wall_s"] for r in mine]))
        out["contestants"][c] = entry
    out["probability_of_improvement"] = {
        score: _probability_of_improvement(score_sets[score], REFERENCE)
        for score in ("normalized_return", "confirmed", "pos_at_horizon") if score in score_sets}
    out["failed"] = [{"contestant": r["contestant"], "seed": r["seed"], "error": r["error"]}
                     for r in rows if r["action_type"] == action_type and r["status"] == "failed"]
    # results of other settings (mark_stale): left out of every number above; the plan lists them as still to do
    out["stale"] = [{"contestant": r["contestant"], "seed": r["seed"]}
                    for r in rows if r["action_type"] == action_type and r["status"] == "stale"]
    return out


# ====================================================================== retraining scenario
def retrain_analysis(profile_dir: Path, profile: str | None = None) -> dict[str, Any] | None:
    """The retraining scenario's runs under ``profile_dir/retrain``: per contestant the slopes, late returns and
    final scores, the ERPPO − MAPPO gap and slope ratio, and the references scored in the same ocean (keyed by
    action type / name). With ``profile`` (a name in :data:`PROFILES`), results of other settings than its plan
    holds now are left out as stale (:func:`mark_stale`), and the ocean is the profile's."""
    base = profile_dir / "retrain"
    if not base.exists():
        return None
    stale: set[str] = set()
    if profile in PROFILES:
        found = [{"dir": _rel(p.parent), "status": "ok", "result": json.loads(p.read_text())}
                 for p in base.glob("*/*/seed_*/result.json")]
        stale = {r["dir"] for r in mark_stale(found, profile) if r["status"] == "stale"}
    out: dict[str, Any] = {"runs": [], "contestants": {}}
    curves: dict[str, list[list[dict[str, float]]]] = {}
    for action_dir in sorted(p for p in base.iterdir() if p.is_dir()):
        for contestant_dir in sorted(p for p in action_dir.iterdir() if p.is_dir() and not p.name.startswith("pretrain_")):
            for seed_dir in sorted(contestant_dir.glob("seed_*")):
                result_path = seed_dir / "result.json"
                if _rel(seed_dir) in stale:
                    out["runs"].append({"contestant": contestant_dir.name, "seed_dir": seed_dir.name,
                                        "error": "stale: made with other settings; rerun it"})
                    continue
                if not result_path.exists():
                    error = (seed_dir / "error.txt").read_text().splitlines()[0] if (seed_dir / "error.txt").exists() else \
                        "not finished"
                    out["runs"].append({"contestant": contestant_dir.name, "seed_dir": seed_dir.name, "error": error})
                    continue
                result = json.loads(result_path.read_text())
                if not out.get("ocean"):  # the ocean's ranges, from the first result that records them
                    out["ocean"] = {k: v for k, v in (result.get("env_config") or {}).items() if k.endswith("_range")}
                if result.get("kind") == "reference":  # scored in the same ocean, on the same episodes
                    key = f"{action_dir.name}/{contestant_dir.name}"
                    out.setdefault("_references", {}).setdefault(key, []).append(result["summary"])
                    continue
                curve = _read_curve(seed_dir / "curve.csv")
                steps = np.array([p["timesteps"] for p in curve], dtype=np.float64)
                returns = np.array([p["return"] for p in curve], dtype=np.float64)
                budget = float(result.get("timesteps") or (steps[-1] if len(steps) else math.nan))
                slope = float(np.polyfit(steps / (0.1 * budget), returns, 1)[0]) if len(curve) >= 2 else math.nan
                tail = returns[len(returns) // 2:] if len(returns) else np.array([math.nan])
                out["runs"].append({"contestant": contestant_dir.name, "action_type": action_dir.name,
                                    "seed": result["seed"], "slope_per_10pct_budget": slope,
                                    "retrain_timesteps": budget,
                                    "late_return": float(np.mean(tail)), "final_eval_return": result["summary"]["return"],
                                    "final_eval_confirmed": result["summary"]["confirmed"],
                                    "first_curve_return": float(returns[0]) if len(returns) else math.nan})
                curves.setdefault(contestant_dir.name, []).append(curve)
    for c in sorted({r["contestant"] for r in out["runs"] if "slope_per_10pct_budget" in r}):
        mine = [r for r in out["runs"] if r["contestant"] == c and "slope_per_10pct_budget" in r]
        entry: dict[str, Any] = {}
        for key in ("slope_per_10pct_budget", "late_return", "final_eval_return", "final_eval_confirmed",
                    "first_curve_return"):
            values = [r[key] for r in mine if np.isfinite(r[key])]  # a curve with < 2 points has no slope
            mean, low, high = _t_interval(values)
            entry[key] = mean
            if key in ("slope_per_10pct_budget", "late_return"):
                entry[key + "_ci"] = [low, high]
                entry[key + "_n"] = len(values)
        entry["n_runs"] = len(mine)
        out["contestants"][c] = entry
    if "erppo" in out["contestants"] and "mappo" in out["contestants"]:
        e, m = out["contestants"]["erppo"], out["contestants"]["mappo"]
        out["reward_gap_late_return"] = e["late_return"] - m["late_return"]

        def late(c: str) -> list[float]:
            return [r["late_return"] for r in out["runs"] if r.get("contestant") == c and np.isfinite(
                r.get("late_return", math.nan))]

        out["reward_gap_late_return_ci"] = list(_welch_interval(late("erppo"), late("mappo")))
        # "ERPPO retrains k times as fast" needs a MAPPO slope that is detectably positive: a ratio to a slope whose
        # CI holds zero (or to a negative one) is noise
        mappo_low = m["slope_per_10pct_budget_ci"][0]
        if not np.isfinite(e["slope_per_10pct_budget"]) or not np.isfinite(m["slope_per_10pct_budget"]):
            reason = "a retraining curve has fewer than 2 points, so there is no slope"
        elif m["slope_per_10pct_budget_n"] < 2:
            reason = "MAPPO has fewer than 2 seeds with a slope, so its slope has no CI"
        elif mappo_low <= 0.0:
            reason = "MAPPO's retraining slope is not detectably positive (its 95 % CI reaches 0 or below)"
        else:
            reason = None
        out["slope_ratio"] = e["slope_per_10pct_budget"] / m["slope_per_10pct_budget"] if reason is None else math.nan
        out["slope_ratio_reason"] = reason
    if profile in PROFILES and PROFILES[profile].retrain:
        out["ocean"] = dict(PROFILES[profile].retrain["ocean"])
    references = out.pop("_references", {})
    if references:
        out["references"] = {}
        for name, summaries in sorted(references.items()):
            entry = {"n_runs": len(summaries)}
            for key in ("return", "confirmed", "pos_at_horizon"):
                values = [float(x[key]) for x in summaries if key in x and np.isfinite(x[key])]
                mean, low, high = _t_interval(values)
                entry[key], entry[key + "_ci"] = mean, [low, high]
            out["references"][name] = entry
    out["_curves"] = curves
    return out


def _t_interval(values: list[float]) -> tuple[float, float, float]:
    """Mean and t-based 95 % CI over seeds (NaN bounds with fewer than two values)."""
    from scipy import stats

    x = np.asarray(values, dtype=np.float64)
    mean = float(np.mean(x)) if len(x) else math.nan
    if len(x) < 2:
        return mean, math.nan, math.nan
    half = float(stats.t.ppf(0.975, len(x) - 1) * np.std(x, ddof=1) / math.sqrt(len(x)))
    return mean, mean - half, mean + half


def _welch_interval(a: list[float], b: list[float]) -> tuple[float, float]:
    """95 % CI of mean(a) − mean(b), Welch's t (unequal variances); NaN with fewer than two values per side."""
    from scipy import stats

    x, y = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if len(x) < 2 or len(y) < 2:
        return math.nan, math.nan
    vx, vy = np.var(x, ddof=1) / len(x), np.var(y, ddof=1) / len(y)
    se = math.sqrt(vx + vy)
    if se == 0.0:
        d = float(np.mean(x) - np.mean(y))
        return d, d
    dof = (vx + vy) ** 2 / (vx ** 2 / (len(x) - 1) + vy ** 2 / (len(y) - 1))
    half = float(stats.t.ppf(0.975, dof) * se)
    d = float(np.mean(x) - np.mean(y))
    return d - half, d + half


# ====================================================================== plots
FLAT_MARGIN = 0.01  # normalized return per 10 % of the budget: a curve this flat gains < 0.1 over another budget


def plateau_analysis(runs: list[dict[str, Any]], rows: list[dict[str, Any]], action_type: str) -> dict[str, Any]:
    """Did the learning curves flatten? Per learner: the slope of the normalized return over the second half of
    its evaluation curve, per 10 % of the training budget, one slope per seed (least squares), their mean with a
    t-based 95 % CI over seeds, and a verdict, the first that applies: "flat" (CI inside ±``FLAT_MARGIN``: at that
    late rate another whole budget would move the normalized return by less than 0.1, even where the CI excludes 0),
    "rising" (CI above 0), "falling" (below 0), "undecided" (CI holds 0 but reaches past the margin: no trend shown,
    and none of that size ruled out either)."""

    refs = {(r["contestant"], r["seed"]): r for r in rows if r["action_type"] == action_type and r["status"] == "ok"}
    out: dict[str, Any] = {}
    for contestant in CONTESTANTS:
        slopes, spreads = [], []
        for r in runs:
            if not (r["action_type"] == action_type and r["status"] == "ok" and r["contestant"] == contestant
                    and r.get("curve") and len(r["curve"]) >= 4):
                continue
            rnd, orc = refs.get(("random", r["seed"])), refs.get(("oracle", r["seed"]))
            if not (rnd and orc):
                continue
            steps = np.array([p["timesteps"] for p in r["curve"]], dtype=np.float64)
            values = np.array([_normalize(p["return"], rnd["return"], orc["return"]) for p in r["curve"]])
            half = len(steps) // 2
            budget = float(r["result"].get("timesteps") or steps[-1])
            x, y = steps[half:] / (0.1 * budget), values[half:]
            keep = np.isfinite(y)
            if keep.sum() >= 2:
                coef = np.polyfit(x[keep], y[keep], 1)
                slopes.append(float(coef[0]))
                # how much the curve swings around its trend late in training ("oscillation"): the standard deviation
                # of the residuals of that fit (evaluation noise of curve_episodes episodes included)
                fit = np.polyval(coef, x[keep])
                spreads.append(float(np.std(y[keep] - fit, ddof=1)) if keep.sum() >= 3 else math.nan)
        if not slopes:
            continue
        mean, low, high = _t_interval(slopes)
        verdict = ("one seed" if len(slopes) < 2 else "flat" if -FLAT_MARGIN <= low and high <= FLAT_MARGIN
                   else "rising" if low > 0 else "falling" if high < 0 else "undecided")
        finite = [v for v in spreads if np.isfinite(v)]
        out[contestant] = {"slope_per_10pct_budget": mean, "ci_low": low, "ci_high": high, "verdict": verdict,
                           "n_runs": len(slopes), "slopes": slopes,
                           "late_spread": float(np.mean(finite)) if finite else math.nan, "late_spreads": spreads}
    return out


def _plot_curves(runs: list[dict[str, Any]], rows: list[dict[str, Any]], action_type: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    refs = {(r["contestant"], r["seed"]): r for r in rows if r["action_type"] == action_type and r["status"] == "ok"}
    fig, ax = plt.subplots(figsize=(7, 4))
    for contestant in CONTESTANTS:
        curves = [(r["seed"], r["curve"]) for r in runs if r["action_type"] == action_type and r["status"] == "ok"
                  and r["contestant"] == contestant and r["curve"]]
        if not curves:
            continue
        n = min(len(c) for _, c in curves)
        steps = np.array([p["timesteps"] for p in curves[0][1][:n]])
        values = []
        for seed, curve in curves:
            rnd, orc = refs.get(("random", seed)), refs.get(("oracle", seed))
            if not (rnd and orc):
                continue
            values.append([_normalize(p["return"], rnd["return"], orc["return"]) for p in curve[:n]])
        if not values:
            continue
        values_arr = np.array(values)
        mean = np.nanmean(values_arr, axis=0)
        line, = ax.plot(steps, mean, label=contestant, marker="o", markersize=3)
        ax.fill_between(steps, np.nanmin(values_arr, axis=0), np.nanmax(values_arr, axis=0), alpha=0.15,
                        color=line.get_color())
    for ref, style in (("lawnmower", ":"), ("oracle", "--"), ("random", "-.")):
        vals = [r["normalized_return"] for r in rows if r["action_type"] == action_type and r["contestant"] == ref
                and r["status"] == "ok"]
        if vals:
            ax.axhline(float(np.nanmean(vals)), linestyle=style, color="grey", linewidth=1, label=ref)
    ax.set_xlabel("environment steps (agent-steps)")
    ax.set_ylabel("normalized return")
    ax.set_title(f"Learning curves, {action_type} actions (mean over seeds, min-max band)")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_profiles(rows: list[dict[str, Any]], action_type: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from rliable import plot_utils

    rly = _rliable_library()

    scores = {}
    for c in CONTESTANTS:
        vals = [r["normalized_return"] for r in rows if r["action_type"] == action_type and r["contestant"] == c
                and r["status"] == "ok"]
        if vals and np.all(np.isfinite(vals)):
            scores[c] = np.array(vals, dtype=np.float64)[:, None]
    if not scores:
        return
    taus = np.linspace(-0.5, 1.5, 81)
    if rly is not None:
        profiles, cis = rly.create_performance_profile(scores, taus, reps=2000)
    else:  # the score distribution (fraction of runs above tau) with bootstrap CIs, as rliable computes it
        def profile_of(x: np.ndarray) -> np.ndarray:
            return np.array([np.mean(x > tau) for tau in taus])

        profiles, cis = _interval_estimates(scores, profile_of)
    from matplotlib.lines import Line2D

    fig, ax = plt.subplots(figsize=(7, 4))
    colors = dict(zip(scores, plt.cm.tab20(np.linspace(0, 1, len(scores))), strict=True))
    plot_utils.plot_performance_profiles(profiles, taus, performance_profile_cis=cis, ax=ax, colors=colors,
                                         xlabel="normalized return (τ)")
    ax.legend([Line2D([0], [0], color=colors[k], linewidth=2) for k in scores], list(scores), fontsize=7, ncol=2)
    ax.set_title(f"Performance profiles, {action_type} actions")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_retrain(retrain: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for contestant, curves in retrain["_curves"].items():
        for i, curve in enumerate(curves):
            ax.plot([p["timesteps"] for p in curve], [p["return"] for p in curve], alpha=0.8,
                    color="C0" if contestant == "erppo" else "C1", label=contestant if i == 0 else None, marker="o",
                    markersize=3)
    ax.set_xlabel("retraining steps in the unseen ocean")
    ax.set_ylabel("evaluation return (information reward)")
    ax.set_title("Retraining from the pretrained checkpoint (one line per seed)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ====================================================================== main
def aggregate(profile: str) -> dict[str, Any]:
    from benchmarks._machine import machine_info

    profile_dir = RESULTS_ROOT / profile
    if not profile_dir.exists():
        raise SystemExit(f"no results for profile {profile!r} in {profile_dir}")
    out_dir = profile_dir / "aggregate"
    out_dir.mkdir(parents=True, exist_ok=True)
    runs = mark_stale(_load_runs(profile_dir), profile)
    rows = per_seed_table(runs)
    fields = ["action_type", "contestant", "seed", "status", *METRICS, "confirmed_stochastic", "normalized_return",
              "normalized_confirmed",
              "normalized_return_reference", "normalization_reference", "timesteps", "wall_s", "git_commit", "error", "dir"]
    with open(out_dir / "per_seed.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=fields, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    result: dict[str, Any] = {"profile": profile, "settings": {
        "reference": REFERENCE, "bootstrap_reps": REPS, "random_state": RANDOM_STATE, "ci": 0.95,
        "bootstrap_implementation": None,
        "normalization": "(R - R_random) / (R_oracle - R_random), references on the same seed's evaluation episodes",
        "normalization_reference": "(R - R_random) / (R_best - R_random), R_best the best non-privileged reference "
                                   f"({', '.join(NON_PRIVILEGED)}: highest mean return per action type)"},
        "profile_settings": {k: v for k, v in vars(PROFILES[profile]).items()} if profile in PROFILES else {},
        "per_seed": rows, "action_types": {}}
    for action_type in sorted({r["action_type"] for r in rows}):
        result["action_types"][action_type] = aggregate_action_type(rows, action_type)
        result["action_types"][action_type]["plateau"] = plateau_analysis(runs, rows, action_type)
        _plot_curves(runs, rows, action_type, out_dir / f"curves_{action_type}.png")
        _plot_profiles(rows, action_type, out_dir / f"profile_{action_type}.png")
    result["settings"]["bootstrap_implementation"] = BOOTSTRAP_IMPLEMENTATION
    retrain = retrain_analysis(profile_dir, profile)
    if retrain is not None:
        if retrain["_curves"]:
            _plot_retrain(retrain, out_dir / "retrain.png")
        retrain.pop("_curves")
        result["retrain"] = retrain
    # the references under the paper's detection-count reward (why the benchmark uses the information reward)
    detection = {}
    for run in runs:
        if run["status"] == "ok" and "detection_reward" in run["result"]:
            key = f"{run['action_type']}/{run['contestant']}"
            detection.setdefault(key, []).append(run["result"]["detection_reward"])
    result["references_detection_reward"] = {
        key: {m: float(np.nanmean([s[m] for s in summaries])) for m in ("return", "confirmed", "length")}
        for key, summaries in sorted(detection.items())}
    extras = {}
    for run in runs:
        if run["status"] == "ok" and run["contestant"] == "lawnmower":
            extras.setdefault(f"lawnmower_altitude_m/{run['action_type']}", run["result"].get("altitude_m"))
        if run["status"] == "ok" and run["contestant"] == "lawnmower" and "altitude_derivation" in run["result"]:
            extras.setdefault(f"lawnmower_derivation/{run['action_type']}", run["result"]["altitude_derivation"])
        if run["status"] == "ok" and run["contestant"] == "oracle":
            extras.setdefault(f"oracle_altitudes_m/{run['action_type']}", run["result"].get("altitudes_m"))
    result["reference_settings"] = extras
    gate = {}
    for run in runs:
        stats = run.get("result", {}).get("ambiguity_on_evaluation") if run["status"] == "ok" else None
        if stats:
            gate.setdefault(f"{run['action_type']}/{run['contestant']}", []).append(stats)
    result["ambiguity_on_evaluation"] = {
        key: {"mean": float(np.mean([s["mean"] for s in v])), "max": float(np.max([s["max"] for s in v])),
              "threshold": v[0]["threshold"],
              "fraction_at_or_above_threshold": float(np.mean([s["fraction_at_or_above_threshold"] for s in v])),
              "n_runs": len(v)} for key, v in sorted(gate.items())}
    # references-only checks on other presets (e.g. the paper's): mean metrics per reference
    for ref_dir in sorted(profile_dir.glob("references_*")):
        table: dict[str, Any] = {}
        for run in _load_runs(ref_dir):
            if run["status"] != "ok":
                continue
            table.setdefault(f"{run['action_type']}/{run['contestant']}", []).append(run["result"]["summary"])
        result.setdefault("reference_presets", {})[ref_dir.name.split("_", 1)[1]] = {
            key: {m: float(np.nanmean([v[m] for v in summaries])) if any(np.isfinite(v[m]) for v in summaries)
                  else math.nan for m in METRICS} | {"n_runs": len(summaries)}
            for key, summaries in sorted(table.items())}
    runs_log = profile_dir / "runs.json"
    if runs_log.exists():
        sessions = json.loads(runs_log.read_text())["sessions"]
        result["sessions"] = [{k: s[k] for k in ("wall_s", "max_concurrent", "finished_at", "ray_address")}
                              | {"n_outcomes": len(s["outcomes"]), "git_commit": s["machine"].get("git_commit"),
                                 "state": s.get("state", "finished"), "cost_estimate": s.get("cost_estimate"),
                                 "machine": {k: s["machine"].get(k) for k in ("cpu_count", "cpu_model", "platform")},
                                 "n_ok": sum(o["status"] == "ok" for o in s["outcomes"]),
                                 "n_failed": sum(o["status"] == "failed" for o in s["outcomes"])} for s in sessions]
    result["machine"] = machine_info()
    write_json_atomic(out_dir / "aggregate.json", result)
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--profile", default="quick")
    args = parser.parse_args(argv)
    result = aggregate(args.profile)
    for action_type, table in result["action_types"].items():
        print(f"== {action_type}")
        for c, entry in table["contestants"].items():
            nr = entry["normalized_return"] or {}
            confirmed = entry["confirmed"]["iqm"] if entry["confirmed"] else math.nan
            print(f"  {c:16s} norm. return IQM {nr.get('iqm', math.nan):6.3f} [{nr.get('ci_low', math.nan):6.3f}, "
                  f"{nr.get('ci_high', math.nan):6.3f}]  confirmed {confirmed:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
