"""``python -m sb3_erppo.plot LOG_DIR ... -o curves.png``: learning curves, mean over seeds with a 95 % band.

Each ``LOG_DIR`` is one curve: a folder holding one or more runs (any sub-folder with SB3 monitor files,
``*.monitor.csv``, e.g. rl_zoo3's ``logs/erppo`` with ``MaritimeSearch-v0_1``, ``_2``, ... one per seed) or a
single run folder. Every run's episode returns are averaged in bins of environment steps on a common grid (up to
the shortest run); the curve is the mean over runs and the band a 95 % confidence interval of that mean
(Student-t over runs; no band with a single run).

Environment steps are SB3's ``num_timesteps`` (agent-steps with parameter sharing: a monitor row is one UAV's
episode, and its length counts once per UAV).
"""

from __future__ import annotations

import argparse
import glob
import os
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np


def find_runs(log_dir: str | os.PathLike) -> list[Path]:
    """Folders below ``log_dir`` (itself included) that contain monitor files."""
    root = Path(log_dir)
    if not root.exists():
        raise FileNotFoundError(f"log folder {root} does not exist")
    folders = sorted({Path(p).parent for p in glob.glob(str(root / "**" / "*monitor.csv"), recursive=True)})
    if not folders:
        raise ValueError(f"log folder {root} holds no SB3 monitor files (*.monitor.csv)")
    return folders


def load_curve(run_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """(cumulative env steps at each episode end, episode return), in time order."""
    from stable_baselines3.common.monitor import load_results

    data = load_results(str(run_dir))
    if len(data) == 0:
        return np.zeros(0), np.zeros(0)
    data = data.sort_values("t")
    return np.cumsum(data["l"].to_numpy(dtype=np.float64)), data["r"].to_numpy(dtype=np.float64)


def binned(steps: np.ndarray, returns: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Mean return of the episodes that ended in each bin ``(grid[i-1], grid[i]]``; empty bins carry the last value."""
    out = np.full(len(grid), np.nan)
    index = np.searchsorted(grid, steps, side="left")
    for i in range(len(grid)):
        in_bin = returns[index == i]
        if in_bin.size:
            out[i] = in_bin.mean()
        elif i > 0:
            out[i] = out[i - 1]
    return out


def curves(log_dirs: Sequence[str], n_points: int = 50) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, int]]:
    """label -> (grid, mean, half-width of the 95 % band, number of runs)."""
    from scipy import stats

    result = {}
    for log_dir in log_dirs:
        runs = [load_curve(run) for run in find_runs(log_dir)]
        runs = [r for r in runs if r[0].size]
        if not runs:
            raise ValueError(f"{log_dir}: the monitor files hold no finished episode yet")
        horizon = min(r[0][-1] for r in runs)
        grid = np.linspace(horizon / n_points, horizon, n_points)
        values = np.stack([binned(s, r, grid) for s, r in runs])
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # bins before a run's first episode are NaN
            mean = np.nanmean(values, axis=0)
            sem = np.nanstd(values, axis=0, ddof=1) / np.sqrt(len(runs)) if len(runs) > 1 else None
        if sem is not None:
            half = sem * stats.t.ppf(0.975, len(runs) - 1)
        else:
            half = np.zeros_like(mean)
        result[Path(log_dir).name or str(log_dir)] = (grid, mean, half, len(runs))
    return result


def plot(log_dirs: Sequence[str], output: str, labels: Sequence[str] | None = None, title: str | None = None) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = curves(log_dirs)
    if labels is not None and len(labels) != len(data):
        raise ValueError(f"{len(labels)} labels for {len(data)} log folders")
    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=120)
    for i, (name, (grid, mean, half, n_runs)) in enumerate(data.items()):
        label = (labels[i] if labels else name) + f" ({n_runs} run{'s' if n_runs > 1 else ''})"
        (line,) = ax.plot(grid, mean, label=label)
        if n_runs > 1:
            ax.fill_between(grid, mean - half, mean + half, color=line.get_color(), alpha=0.2)
    ax.set_xlabel("environment steps (agent-steps)")
    ax.set_ylabel("episode return")
    ax.set_title(title or "learning curves (mean, 95 % CI over runs)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    from sb3_erppo.common.files import atomic_write

    atomic_write(output, lambda handle: fig.savefig(handle, format="png"))
    plt.close(fig)
    return output


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("log_dirs", nargs="+", help="one folder per curve (runs = sub-folders with monitor files)")
    parser.add_argument("-o", "--output", default="learning_curves.png")
    parser.add_argument("--labels", nargs="+", default=None)
    parser.add_argument("--title", default=None)
    args = parser.parse_args(argv)
    print(f"wrote {plot(args.log_dirs, args.output, args.labels, args.title)}")


if __name__ == "__main__":
    import sys

    from sb3_erppo.zoo.cli import run_command

    run_command("plot", sys.argv[1:])
