"""The generated reports: the README's one results table, the full report in docs/benchmarks.md (the only page of
generated results), and the throughput table, each rewritten between its markers from the committed results."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest

from benchmarks import make_report, throughput_report

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results" / "learning"
FULL_AGGREGATE = RESULTS / "full" / "aggregate" / "aggregate.json"


def _report():
    return {
        "machine": {"cpu_model": "Test CPU", "cpu_count": 2, "git_commit": "0123456789abcdef"},
        "rows": [
            {"what": "batched VecEnv (agent-steps/s)", "measured": 1_234_567.0, "side_by_side": 900_000.0,
             "target": 1_000_000, "met": True},
            {"what": "render + image detection (frames/s)", "measured": 512.0, "target": 1000.0, "met": False},
            {"what": "DSA survey (records/s)", "measured": None, "target": None, "met": None},
        ],
    }


def test_performance_block_lists_every_row_with_its_verdict():
    block = throughput_report.performance_block(_report(), {"timesteps": 1000, "rss_mb": {"start": 1, "end": 2,
                                                                   "max": 3}, "growth_second_half_mb": 0.5,
                                                                   "bounded": True, "machine": {"git_commit": "abc"}})
    assert block.startswith("<!-- performance:start") and block.endswith(throughput_report.PERF_END)
    assert "| batched VecEnv (agent-steps/s) | 1,234,567 (side by side" in block and "| 1,000,000 | yes |" in block
    assert "| render + image detection (frames/s) | 512 | 1,000 | **no** |" in block
    assert "| DSA survey (records/s) | n/a | – |  |" in block
    assert "commit `0123456789ab`" in block and "| bounded | yes |" in block


def test_write_performance_table_replaces_only_the_block(tmp_path, monkeypatch):
    results = tmp_path / "results"
    results.mkdir()
    (results / "throughput_report.json").write_text(json.dumps(_report()))
    monkeypatch.setattr(throughput_report, "RESULTS_DIR", results)
    page = tmp_path / "benchmarks.md"
    page.write_text("# Title\n\nbefore\n\n<!-- performance:start -->\nold table\n<!-- performance:end -->\n\nafter\n")
    assert throughput_report.write_performance_table(page)
    text = page.read_text()
    assert text.startswith("# Title\n\nbefore\n\n") and text.endswith("\n\nafter\n")
    assert "old table" not in text and "1,234,567" in text
    # the page lives in docs/: its link to the load report climbs to the repository root
    assert "](../benchmarks/results/throughput_report.md)" in text
    assert throughput_report.write_performance_table(page)  # idempotent: the markers survive
    assert text == page.read_text()
    page.write_text("no markers here\n")
    assert not throughput_report.write_performance_table(page)
    assert page.read_text() == "no markers here\n"


def test_in_progress_page_lists_exactly_the_runs_without_a_finished_result(tmp_path, monkeypatch):
    from benchmarks import learning

    monkeypatch.setattr(learning, "RESULTS_ROOT", tmp_path)
    tasks, chains = learning.plan(learning.PROFILES["smoke"], None, reward_check=True)
    every = [t for t in tasks + [t for chain in chains for t in chain] if t["scenario"] in ("main", "retrain")]
    done, failed = every[0], every[1]  # smoke has one seed: each is its contestant's only run
    for task, name, text in ((done, "result.json", json.dumps({"fingerprint": learning.fingerprint(done)})),
                             (failed, "error.txt", "RuntimeError: boom")):
        Path(task["dir"]).mkdir(parents=True)
        (Path(task["dir"]) / name).write_text(text)
    line = make_report.pending_lines("smoke")[1]
    assert line.startswith(f"Not finished yet ({len(every) - 2} runs)")
    for task in (done, failed):
        assert f"`{task['contestant']}` ({task['action_type']}; seeds" not in line
    assert f"`{every[2]['contestant']}` ({every[2]['action_type']}; seeds 0)" in line
    assert make_report.pending_lines("no-such-profile") == []
    assert sum(map(len, make_report.pending_runs("smoke").values())) == len(every) - 2
    assert make_report.pending_runs("no-such-profile") == {}


def _block(text: str) -> str:
    start = make_report.START.search(text)
    assert start is not None and text.count(make_report.END) == 1
    return text[start.start():text.index(make_report.END) + len(make_report.END)]


def _tables(text: str) -> list[list[str]]:
    """The markdown tables of a text, each as its rows (header and separator included)."""
    tables, current = [], []
    for line in text.splitlines():
        if line.startswith("|"):
            current.append(line)
        elif current:
            tables.append(current)
            current = []
    return [*tables, current] if current else tables


def _regenerate(tmp_path: Path, readme_text: str | None = None) -> tuple[Path, Path]:
    """The README's block from the headline profile (``--readme-only``) and docs/benchmarks.md from ``full``."""
    readme, docs = tmp_path / "README.md", tmp_path / "docs"
    if readme_text is None:
        shutil.copy(ROOT / "README.md", readme)
    else:
        readme.write_text(readme_text)
    assert make_report.main(["--profile", make_report.README_PROFILE, "--readme-only", "--readme", str(readme)]) == 0
    assert make_report.main(["--profile", "full", "--readme", str(tmp_path / "untouched.md"), "--docs-dir",
                             str(docs)]) == 0
    assert not (tmp_path / "untouched.md").exists()  # the full profile leaves the README alone
    return readme, docs / "benchmarks.md"


def test_the_readme_gets_one_table_of_the_headline_task_and_docs_benchmarks_the_full_report(tmp_path):
    readme, page = _regenerate(tmp_path)
    text = readme.read_text()
    headline = RESULTS / make_report.README_PROFILE / "aggregate" / "aggregate.json"
    agg = json.loads(headline.read_text())
    assert text == (ROOT / "README.md").read_text(), \
        "README.md is stale: run python benchmarks/make_report.py --profile sar --readme-only"
    assert len(text.splitlines()) <= 150
    assert max(len(line) for line in text.splitlines() if not line.startswith("|")) <= 127
    block = _block(text)
    (table,) = _tables(block)  # exactly one table in the README's block
    header, separator, *rows = table
    assert header.count("objects confirmed") == len(agg["action_types"])
    assert set(separator) <= {"|", "-", " "}
    names = {name for t in agg["action_types"].values() for name in t["contestants"]}
    assert sorted(row.split(" | ")[0].strip("| `") for row in rows) == sorted(names)
    erppo = next(row for row in rows if row.startswith("| `erppo` |"))
    cells = [c for t in agg["action_types"].values()
             for c in (make_report._ci(t["contestants"]["erppo"]["confirmed"]),
                       make_report._ci(t["contestants"]["erppo"].get("pos_at_horizon")))]
    assert erppo == f"| `erppo` | {' | '.join(cells)} |"
    assert f"[docs/benchmarks_{make_report.README_PROFILE}.md]" in block
    # the full report is on docs/benchmarks.md: every table of the full block, the claims and the throughput table
    full_agg = json.loads(FULL_AGGREGATE.read_text())
    report = page.read_text()
    full = make_report.results_block(full_agg, sessions_link="[Sessions](#sessions)").replace("docs/benchmarks.md",
                                                                                            "benchmarks.md")
    full, _ = make_report.with_pending(full, "full")  # this page lists the unfinished runs
    assert _block(report) == full
    assert "**The paper's claims, checked**" in report and "objects confirmed / episode, IQM" in report
    assert report.count("<!-- performance:start") == 1 and throughput_report.PERF_END in report
    assert "sb3_erppo.search_policies" not in report


def test_generated_results_live_in_docs_benchmarks_alone():
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    with_results = {p.name for p in pages if make_report.START.search(p.read_text())}
    # the README's block and one page per profile (docs/benchmarks.md for full, docs/benchmarks_<profile>.md), nowhere else
    assert with_results == {"README.md", *(p.name for p in (ROOT / "docs").glob("benchmarks*.md"))}
    assert {"benchmarks.md", "benchmarks_sar.md", "benchmarks_paper.md"} <= with_results
    with_performance = {p.name for p in pages if throughput_report.PERF_START.search(p.read_text())}
    assert with_performance == {"benchmarks.md"}
    erppo = (ROOT / "docs" / "erppo.md").read_text()
    assert "](benchmarks.md)" in erppo and "| `erppo` |" not in erppo  # a link, not a copy
    readme = (ROOT / "README.md").read_text()
    assert "(docs/benchmarks.md#throughput-benchmarks)" in readme or "(docs/benchmarks.md)" in readme


def test_a_stale_readme_block_is_replaced_and_the_rest_is_kept(tmp_path):
    before, after = "# title\n\nbefore\n", "\nafter\n"
    readme, _ = _regenerate(tmp_path, before + "<!-- results:start (x) -->\nSTALE-BLOCK\n<!-- results:end -->" + after)
    text = readme.read_text()
    assert text.startswith(before + "<!-- results:start (generated") and text.endswith(make_report.END + after)
    assert "STALE-BLOCK" not in text and "| `erppo` |" in text
    once = text
    _regenerate(tmp_path, once)  # idempotent
    assert readme.read_text() == once
    with pytest.raises(SystemExit, match="no results:start"):
        _regenerate(tmp_path, "no markers here\n")


def _entry(iqm: float, n_runs: int = 5) -> dict:
    return {"normalized_return": {"iqm": iqm, "ci_low": iqm - 0.1, "ci_high": iqm + 0.1, "n_runs": n_runs},
            "n_runs": n_runs}


def test_readme_block_merges_the_action_types_and_says_what_is_missing():
    poi = {"probability_of_improvement": {"normalized_return": {"mappo": {"probability": 0.5, "ci_low": 0.1,
                                                                          "ci_high": 0.9}}}}
    agg = {"profile": "unit", "profile_settings": {"preset": "easy", "seeds": [0, 1, 2], "ppo_timesteps": 1000,
                                                   "off_policy_timesteps": 500, "env_config": {"reward": "information"}},
           "sessions": [{"wall_s": 60.0, "machine": {"cpu_count": 2, "cpu_model": "CPU A"}}],
           "action_types": {
               "continuous": {"contestants": {"erppo": _entry(0.3), "mappo": _entry(0.2), "sac": _entry(0.1)},
                              "failed": [], **poi},
               "discrete": {"contestants": {"erppo": _entry(0.4), "ddqn": _entry(0.25, 3), "mappo": _entry(0.2)},
                            "failed": [{"contestant": "qmix", "seed": 0, "error": "no torchrl"}], **poi}}}
    block = make_report.readme_block(agg, n_pending=4)
    (table,) = _tables(block)
    assert [row.split(" | ")[0] for row in table[2:]] == ["| `erppo`", "| `ddqn`", "| `mappo`", "| `sac`"]
    assert "| `ddqn` | – | 0.25 [0.15, 0.35] | – / 3 |" in table
    assert "| `sac` | 0.10 [0.00, 0.20] | – | 5 / – |" in table
    assert "Not run / failed: `qmix` (discrete)." in block
    assert re.search(r"Not finished yet: 4 run\(s\)", block)
    assert "- Continuous: ERPPO vs MAPPO: IQM 0.30 vs 0.20" in block and "- Discrete: ERPPO vs MAPPO" in block
    prose = " ".join(block.split())  # the prose is wrapped: compare it word by word
    assert "on 2 × CPU A (1 session)." in prose and "1,000 agent-steps for the PPO family and 500 for" in prose
    assert all(len(line) <= make_report.README_WIDTH for line in block.splitlines()[1:] if not line.startswith("|"))
    assert "Not finished" not in make_report.readme_block(agg)
    # an aggregate without its profile's settings (a unit test's) still gets a block
    bare = make_report.readme_block({**agg, "profile_settings": {}, "sessions": []})
    assert "? agent-steps for the PPO family" in " ".join(bare.split()) and "| `erppo` |" in bare


def test_the_task_readme_block_is_one_table_in_the_tasks_units():
    def entry(confirmed):
        return {"confirmed": {"iqm": confirmed, "ci_low": confirmed - 0.1, "ci_high": confirmed + 0.1},
                "pos_at_horizon": {"iqm": 0.5, "ci_low": 0.4, "ci_high": 0.6}}

    poi = {"confirmed": {"greedy": {"probability": 0.6, "ci_low": 0.2, "ci_high": 1.0}}, "pos_at_horizon": {}}
    sampled = {**entry(2.0), "confirmed_stochastic": {"mean": 2.2, "n_runs": 5}}
    agg = {"profile": "sar", "profile_settings": {"preset": "sar", "seeds": [0, 1], "ppo_timesteps": 1000,
                                                  "eval_episodes": 100, "env_config": {"reward": "pos"}},
           "sessions": [],
           "action_types": {
               "continuous": {"contestants": {"greedy": entry(2.1)},
                              "probability_of_improvement": {"confirmed": {}, "pos_at_horizon": {}}},
               "discrete": {"contestants": {"erppo": sampled, "greedy": entry(2.0)},
                            "probability_of_improvement": poi}}}
    block = make_report.task_readme_block(agg, n_pending=2)
    (table,) = _tables(block)
    assert table[0] == ("| contestant | continuous: objects confirmed | continuous: POS at the horizon | "
                        "discrete: objects confirmed | discrete: POS at the horizon |")
    assert "| `erppo` | – | – | 2.00 [1.90, 2.10] | 0.50 [0.40, 0.60] |" in table
    assert "| `greedy` | 2.10 [2.00, 2.20] | 0.50 [0.40, 0.60] | 2.00 [1.90, 2.10] | 0.50 [0.40, 0.60] |" in table
    prose = " ".join(block.split())
    assert "Discrete: P(erppo > X) on objects confirmed: greedy 0.60 [0.20, 1.00]; with sampled actions the" in prose
    assert "[docs/benchmarks_sar.md](docs/benchmarks_sar.md)" in block and "Not finished yet: 2 run(s)" in prose
    assert all(len(line) <= make_report.README_WIDTH for line in block.splitlines()[1:] if not line.startswith("|"))
    assert "(docs/benchmarks.md)" in make_report.task_readme_block({**agg, "profile": "full"})
