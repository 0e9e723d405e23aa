"""The README's generated performance table: every row of the throughput report, rewritten between its markers."""

from __future__ import annotations

import json

from benchmarks import throughput_report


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
    block = throughput_report.readme_performance_block(_report(), {"timesteps": 1000, "rss_mb": {"start": 1, "end": 2,
                                                                   "max": 3}, "growth_second_half_mb": 0.5,
                                                                   "bounded": True, "machine": {"git_commit": "abc"}})
    assert block.startswith("<!-- performance:start") and block.endswith(throughput_report.PERF_END)
    assert "| batched VecEnv (agent-steps/s) | 1,234,567 (side by side" in block and "| 1,000,000 | yes |" in block
    assert "| render + image detection (frames/s) | 512 | 1,000 | **no** |" in block
    assert "| DSA survey (records/s) | n/a | – |  |" in block
    assert "commit `0123456789ab`" in block and "| bounded | yes |" in block


def test_write_readme_performance_replaces_only_the_block(tmp_path, monkeypatch):
    results = tmp_path / "results"
    results.mkdir()
    (results / "throughput_report.json").write_text(json.dumps(_report()))
    monkeypatch.setattr(throughput_report, "RESULTS_DIR", results)
    readme = tmp_path / "README.md"
    readme.write_text("# Title\n\nbefore\n\n<!-- performance:start -->\nold table\n<!-- performance:end -->\n\nafter\n")
    assert throughput_report.write_readme_performance(readme)
    text = readme.read_text()
    assert text.startswith("# Title\n\nbefore\n\n") and text.endswith("\n\nafter\n")
    assert "old table" not in text and "1,234,567" in text
    assert throughput_report.write_readme_performance(readme)  # idempotent: the markers survive
    assert text == readme.read_text()
    readme.write_text("no markers here\n")
    assert not throughput_report.write_readme_performance(readme)



def test_in_progress_page_lists_exactly_the_runs_without_a_finished_result(tmp_path, monkeypatch):
    from pathlib import Path

    from benchmarks import learning, make_report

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
