"""All throughput benchmarks side by side in one session, gathered into one report.

Runs, one after the other on the same machine and commit, ``env_throughput.py`` (simulator: ParallelEnv, SuperSuit,
batched; analytic and image detector; render + image detection), ``er_overhead.py`` (ERPPO against PPO) and
``dsa_throughput.py`` (survey, fit, predict_map); each writes its own JSON in ``benchmarks/results/`` as usual.
Then it writes ``throughput_report.json`` and ``throughput_report.md`` with the headline numbers against the
issues' targets, the load average around each run, and the machine.

It also rewrites the performance table of ``docs/benchmarks.md``, the one page of generated results (between
``<!-- performance:start ... -->`` and ``<!-- performance:end -->``), from ``throughput_report.json`` and
``soak.json``, so no number there is typed by hand; ``benchmarks/make_report.py`` writes the same table when it
rewrites that page.

Run: ``python benchmarks/throughput_report.py`` (about 10 minutes on 2 cores; ``--quick`` for a short smoke run;
``--table-only`` rewrites the table from the committed JSON without running anything).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks._machine import RESULTS_DIR, machine_info, short_commit, write_json  # noqa: E402


def run(command: list[str]) -> dict[str, Any]:
    load_before = list(os.getloadavg())
    start = time.time()
    result = subprocess.run([sys.executable, *command], cwd=ROOT, capture_output=True, text=True)
    if result.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} failed:\n{result.stderr[-3000:]}")
    return {"command": "python " + " ".join(command), "seconds": time.time() - start, "load_before": load_before,
            "load_after": list(os.getloadavg())}


def load(name: str) -> dict[str, Any]:
    return json.loads((RESULTS_DIR / name).read_text())


def headline(env: dict[str, Any], train: dict[str, Any], dsa: dict[str, Any]) -> list[dict[str, Any]]:
    rows = []
    targets = env.get("targets", {})
    standalone = env.get("batched_n_envs_1024_standalone_process", {})
    for mode, target_key, label in (
        ("full", "batched_analytic_1024_agent_steps_per_s", "full infos"),
        ("minimal", "batched_analytic_1024_infos_minimal_agent_steps_per_s", 'infos="minimal"'),
    ):
        side_by_side = targets.get(target_key, {}).get("measured_wall")
        alone = standalone.get(mode, {}).get("agent_steps_per_s_median")
        rounds = [r["agent_steps_per_s"] for r in standalone.get(mode, {}).get("per_round", [])]
        where = "own process, median of rounds" if alone is not None else "side by side with the other cases"
        rows.append({
            "what": f"batched VecEnv, n_envs=1024, analytic detector, {label} (agent-steps/s, {where})",
            "measured": alone if alone is not None else side_by_side,
            "side_by_side": side_by_side if alone is not None else None,
            "round_range": [min(rounds), max(rounds)] if rounds else None,
            "target": 1_000_000,
        })
    rows.append({
        "what": "batched / SuperSuit at n_envs=1024",
        "measured": targets.get("batched_over_supersuit_at_1024", {}).get("measured_wall"),
        "target": 20.0,
    })
    render = env.get("render_and_image_detection", {}).get("results", {}).get("256x144", {}).get("render_detect", {})
    rows.append({"what": "render + image detection at 256x144 (frames/s, CPU time)", "measured": render.get("fps_cpu"),
                 "target": 1_000.0})
    two_core = targets.get("image_detector_both_cores_frames_per_s", {})
    if two_core:
        rows.append({"what": "render + image detection on both cores, end to end in the env "
                             f"(frames/s, wall; {two_core.get('case')})",
                     "measured": two_core.get("measured_wall"), "target": 1_000.0})
    costs = train.get("update_costs", {})
    results = train.get("results", {})
    for name in ("erppo_policy", "erppo_detection"):
        rows.append({
            "what": f"{name} frames/s relative to PPO (end to end, median of rounds)",
            "measured": results.get(name, {}).get("median_ratio_to_ppo"),
            "update_on_fixed_rollout": costs.get(name, {}).get("update_ratio_to_ppo"),
            "target": 0.95 if name == "erppo_policy" else None,
        })
    latest = dsa.get("latest", dsa)
    rows.append({"what": "DSA predict_map of the 200^3 grid (s)",
                 "measured": latest.get("predict_map", {}).get("seconds"), "target": 10.0, "lower_is_better": True})
    rows.append({"what": "DSA survey, analytic detector (records/s)",
                 "measured": latest.get("survey_analytic", {}).get("records_per_s"), "target": None})
    rows.append({"what": "DSA fit, 1M records, batch 1024 (s/epoch)",
                 "measured": latest.get("fit", {}).get("batch_1024", {}).get("best_epoch_seconds"), "target": None,
                 "lower_is_better": True})
    for row in rows:
        value, target = row.get("measured"), row.get("target")
        if value is None or target is None:
            row["met"] = None
        else:
            row["met"] = bool(value <= target) if row.get("lower_is_better") else bool(value >= target)
    return rows


def markdown(rows: list[dict[str, Any]], runs: list[dict[str, Any]], machine: dict[str, Any]) -> str:
    lines = [
        "# Throughput report (all benchmarks side by side in one session)",
        "",
        f"Machine: {machine['cpu_model']}, {machine['cpu_count']} cores; commit `{machine['git_commit']}`.",
        "",
        "| what | measured | target | met |",
        "| --- | --- | --- | --- |",
    ]
    for row in rows:
        value = row.get("measured")
        shown = "n/a" if value is None else (f"{value:,.0f}" if abs(value) >= 100 else f"{value:.3f}")
        if row.get("round_range"):
            shown += f" (rounds {row['round_range'][0]:,.0f}–{row['round_range'][1]:,.0f})"
        extra = row.get("update_on_fixed_rollout")
        if extra is not None:
            shown += f" (update on a fixed rollout: {extra:.3f})"
        target = row.get("target")
        met = {True: "yes", False: "**no**", None: ""}[row["met"]]
        lines.append(f"| {row['what']} | {shown} | {'' if target is None else target} | {met} |")
    lines += ["", "Runs (load average 1/5/15 min before → after):", ""]
    for entry in runs:
        before = "/".join(f"{x:.1f}" for x in entry["load_before"])
        after = "/".join(f"{x:.1f}" for x in entry["load_after"])
        lines.append(f"- `{entry['command']}`: {entry['seconds']:.0f} s, load {before} → {after}")
    return "\n".join(lines) + "\n"


PERF_START = re.compile(r"<!-- performance:start[^>]*-->")
PERF_END = "<!-- performance:end -->"
PERF_START_TEXT = ("<!-- performance:start (generated by benchmarks/throughput_report.py from "
                   "benchmarks/results/throughput_report.json and soak.json; do not edit by hand) -->")


def _shown(value: Any) -> str:
    if value is None:
        return "n/a"
    return f"{value:,.0f}" if abs(value) >= 100 else f"{value:.3g}" if abs(value) < 10 else f"{value:.1f}"


def performance_block(report: dict[str, Any], soak: dict[str, Any] | None, link_prefix: str = "") -> str:
    """The performance table: every row of ``throughput_report.json`` (and the soak run), between its markers.

    :param link_prefix: the way from the page that shows the table to the repository root (``"../"`` in ``docs/``).
    """
    machine = report["machine"]
    lines = [
        PERF_START_TEXT,
        "",
        f"Measured by `python benchmarks/throughput_report.py` on {machine['cpu_model']} ({machine['cpu_count']} cores), "
        f"commit `{short_commit(machine['git_commit'])}`; the load around each run is in "
        f"[`benchmarks/results/throughput_report.md`]({link_prefix}benchmarks/results/throughput_report.md).",
        "",
        "| what | measured | target | met |",
        "| --- | --- | --- | --- |",
    ]
    for row in report["rows"]:
        shown = _shown(row.get("measured"))
        if row.get("round_range"):
            shown += f" (rounds {_shown(row['round_range'][0])}–{_shown(row['round_range'][1])})"
        if row.get("side_by_side") is not None:
            shown += f" (side by side with the other cases in one process: {_shown(row['side_by_side'])})"
        if row.get("update_on_fixed_rollout") is not None:
            shown += f" (a whole update on a fixed rollout: {_shown(row['update_on_fixed_rollout'])})"
        target = row.get("target")
        met = {True: "yes", False: "**no**", None: ""}[row.get("met")]
        lines.append(f"| {row['what']} | {shown} | {'–' if target is None else _shown(target)} | {met} |")
    if soak:
        rss = soak.get("rss_mb", {})
        lines.append(
            f"| soak: {soak.get('timesteps', 0):,} steps of ERPPO + DSA with checkpoints and videos "
            f"(`benchmarks/soak.py`, commit `{short_commit(soak.get('machine', {}).get('git_commit', '?'))}`) | RSS "
            f"{rss.get('start', 0):.0f} → {rss.get('end', 0):.0f} MB (max {rss.get('max', 0):.0f}), "
            f"{soak.get('growth_second_half_mb', 0):+.1f} MB over the second half | bounded | "
            f"{'yes' if soak.get('bounded') else '**no**'} |")
    lines += ["", PERF_END]
    return "\n".join(lines)


def performance_block_from_results(link_prefix: str = "") -> str:
    """:func:`performance_block` of the committed ``throughput_report.json`` and ``soak.json``."""
    report = load("throughput_report.json")
    soak_path = RESULTS_DIR / "soak.json"
    soak = json.loads(soak_path.read_text()) if soak_path.exists() else None
    return performance_block(report, soak, link_prefix=link_prefix)


#: The page that shows the performance table (``benchmarks/make_report.py`` writes the rest of it).
PERFORMANCE_PAGE = ROOT / "docs" / "benchmarks.md"


def write_performance_table(page: Path = PERFORMANCE_PAGE, link_prefix: str = "../") -> bool:
    """Rewrite the table between the performance markers of ``page``; False (nothing written) without markers."""
    text = page.read_text()
    start = PERF_START.search(text)
    end = text.find(PERF_END)
    if start is None or end < start.start():
        return False
    block = performance_block_from_results(link_prefix=link_prefix)
    page.write_text(text[:start.start()] + block + text[end + len(PERF_END):])
    return True


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="short runs (smoke test), written under *_quick names")
    parser.add_argument("--table-only", "--readme-only", dest="table_only", action="store_true",
                        help="only rewrite the performance table of docs/benchmarks.md from the committed JSON")
    parser.add_argument("--rebuild", action="store_true",
                        help="recompute the report's rows from the committed benchmark JSONs (no new measurement: "
                             "the runs, machine and commit of the last session are kept), then the table")
    args = parser.parse_args()
    if args.table_only:
        print(f"performance table of {PERFORMANCE_PAGE}", "rewritten" if write_performance_table() else "markers not found")
        return
    if args.rebuild:
        previous = load("throughput_report.json")
        rows = headline(load("env_throughput.json"), load("er_overhead.json"), load("dsa_throughput.json"))
        write_json("throughput_report.json", {**previous, "rows": rows})
        (RESULTS_DIR / "throughput_report.md").write_text(markdown(rows, previous["runs"], previous["machine"]))
        print("rebuilt the report;", "table rewritten" if write_performance_table() else "no table markers")
        return
    suffix = "_quick" if args.quick else ""
    commands = [
        ["-m", "benchmarks.env_throughput", "--duration", "0.3" if args.quick else "1.5",
         "--rounds", "1" if args.quick else "3", "--output", f"env_throughput{suffix}.json"],
        ["-m", "benchmarks.er_overhead", "--repeats", "1" if args.quick else "5",
         "--updates", "1" if args.quick else "10", "--train-repeats", "2" if args.quick else "12",
         "--output", f"er_overhead{suffix}.json"],
    ]
    if not args.quick:
        commands.append(["-m", "benchmarks.dsa_throughput"])
    runs = [run(command) for command in commands]
    env = load(f"env_throughput{suffix}.json")
    train = load(f"er_overhead{suffix}.json")
    dsa = load("dsa_throughput.json")
    rows = headline(env, train, dsa)
    machine = machine_info()
    write_json(f"throughput_report{suffix}.json", {"benchmark": "throughput_report", "rows": rows, "runs": runs,
                                                   "machine": machine})
    (RESULTS_DIR / f"throughput_report{suffix}.md").write_text(markdown(rows, runs, machine))
    print(markdown(rows, runs, machine))
    if not args.quick and write_performance_table():
        print(f"rewrote the performance table of {PERFORMANCE_PAGE}")


if __name__ == "__main__":
    main()
