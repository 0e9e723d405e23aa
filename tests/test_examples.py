"""Every example runs (tiny budgets through environment variables) and prints what it promises."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
TINY = {
    "EXAMPLE_TIMESTEPS": "2000",
    "EXAMPLE_RETRAIN_TIMESTEPS": "2000",
    "EXAMPLE_SURVEY_SAMPLES": "600",
    "EXAMPLE_EPOCHS": "1",
    "EXAMPLE_EPISODES": "1",
}
EXPECTED = {
    "quickstart.py": "actions of the 20 UAVs",
    "centralized_critic.py": "decentralized predict works",
    "dsa_survey_and_fit.py": "actor keys: ('obs', 'ambiguity', 'map', 'map_coarse')",
    "compare_with_ppo.py": "erppo",
    "retraining.py": "reward gap (ERPPO - MAPPO)",
}


def test_every_example_is_tested() -> None:
    assert sorted(p.name for p in (ROOT / "examples").glob("*.py")) == sorted(EXPECTED)


@pytest.mark.parametrize("script", sorted(EXPECTED))
def test_example_runs(script: str, tmp_path: Path) -> None:
    env = {**os.environ, **TINY, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    result = subprocess.run([sys.executable, str(ROOT / "examples" / script)], cwd=tmp_path, env=env,
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    assert EXPECTED[script] in result.stdout
