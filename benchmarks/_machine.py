"""Machine and code facts recorded next to every benchmark result."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import tempfile
import time
from importlib import metadata
from pathlib import Path
from typing import Any

RESULTS_DIR = Path(__file__).resolve().parent / "results"


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def git_commit() -> str:
    """HEAD of this checkout, with ``-dirty`` when tracked files other than results differ from it (a benchmark
    session rewrites ``benchmarks/results/`` as it goes: that is output, not a change of the measured code)."""
    try:
        root = Path(__file__).resolve().parent.parent
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True,
                                check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", ".",
                                ":(exclude)benchmarks/results"], cwd=root, capture_output=True,
                               text=True, check=True).stdout.strip()
        return commit + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def machine_info() -> dict[str, Any]:
    versions = {}
    for package in ("torch", "numpy", "stable_baselines3", "gymnasium", "pettingzoo", "SuperSuit", "opencv-python-headless"):
        try:
            versions[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            versions[package] = None
    return {
        "cpu_model": _cpu_model(),
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "git_commit": git_commit(),
        "versions": versions,
    }


def write_json(name: str, payload: dict[str, Any]) -> Path:
    """Write ``results/name`` atomically (a crash never leaves half a file)."""
    RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    path = RESULTS_DIR / name
    with tempfile.NamedTemporaryFile("w", dir=RESULTS_DIR, delete=False, suffix=".tmp") as handle:
        json.dump(payload, handle, indent=2, default=float)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(handle.name, path)
    return path


def utc_now() -> str:
    """The current UTC time as ``YYYY-MM-DDTHH:MM:SSZ``, the timestamp form of every benchmark file."""
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def short_commit(commit: object) -> str:
    """12 hex digits of a commit, keeping its "-dirty" mark (a report must not drop that the tree had changes)."""
    text = str(commit)
    return text[:12] + ("-dirty" if text.endswith("-dirty") else "")
