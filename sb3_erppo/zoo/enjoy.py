"""``python -m sb3_erppo.enjoy``: run a trained agent on the maritime simulator, print the task metrics, record a video.

It finds the run as rl_zoo3 does (``-f LOG_FOLDER --algo ALGO --env ENV_ID --exp-id N``, 0 = latest) or takes
``--model PATH.zip``; rebuilds the training env from the run's saved config (simulator overrides, wrappers, the
DSA learner ``dsa_learner.pt``, VecNormalize statistics) and runs ``--n-episodes`` episodes. With ``--video PATH``
(``.mp4`` or ``.gif``) it writes the first episode: the mission map beside every UAV's annotated camera frame.

Example::

    python -m sb3_erppo.enjoy --algo erppo --env MaritimeSearch-v0 -f logs --n-episodes 5 --video erppo.gif
"""

from __future__ import annotations

import argparse
import glob
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from sb3_erppo.search.evaluation import METRIC_NAMES, evaluate, model_policy, summarize


def find_run(log_folder: str, algo: str, env_id: str, exp_id: int) -> Path:
    base = Path(log_folder) / algo
    if exp_id == 0:
        runs = sorted(
            (p for p in glob.glob(str(base / f"{env_id}_*")) if p.rsplit("_", 1)[-1].isdigit()),
            key=lambda p: int(p.rsplit("_", 1)[-1]),
        )
        if not runs:
            raise FileNotFoundError(f"no run of {algo} on {env_id} in {base}")
        return Path(runs[-1])
    path = base / f"{env_id}_{exp_id}"
    if not path.is_dir():
        raise FileNotFoundError(f"run folder {path} does not exist")
    return path


def load_run_config(run_dir: Path, env_id: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """(hyperparameters, command-line args) saved by the zoo in ``run_dir/env_id/``."""
    params_dir = run_dir / env_id
    config: dict[str, Any] = {}
    args: dict[str, Any] = {}
    for name, target in (("config.yml", config), ("args.yml", args)):
        path = params_dir / name
        if path.is_file():
            try:
                with open(path) as handle:
                    loaded = yaml.load(handle, Loader=yaml.UnsafeLoader)  # the zoo writes OrderedDicts
            except yaml.YAMLError as error:
                raise ValueError(f"{path}: corrupt run configuration ({error})") from error
            target.update(dict(loaded or {}))
    return config, args


def build_env(env_id: str, run_dir: Path | None, config: dict[str, Any], args: dict[str, Any], seed: int, n_envs: int = 1):
    from rl_zoo3.utils import get_wrapper_class
    from stable_baselines3.common.vec_env import VecNormalize

    from sb3_erppo.zoo.exp_manager import make_maritime_vec_env

    env_kwargs = dict(config.get("env_kwargs") or {})
    env_kwargs.update(args.get("env_kwargs") or {})
    venv = make_maritime_vec_env(env_id, n_envs, seed, env_kwargs)
    wrapper = get_wrapper_class(dict(config), "vec_env_wrapper")
    if wrapper is not None:
        venv = wrapper(venv)
    learner_path = None if run_dir is None else run_dir / "dsa_learner.pt"
    if learner_path is not None and learner_path.is_file():
        from sb3_erppo.dsa import DSALearner
        from sb3_erppo.dsa.wrappers import AmbiguityObservation

        dsa = {**(config.get("dsa") or {})}
        venv = AmbiguityObservation(
            venv,
            DSALearner.load(learner_path),
            neighbourhood=float(dsa.get("neighbourhood", 10.0)),
            default_value=float(dsa.get("default_value", 0.5)),
        )
    stats = None if run_dir is None else run_dir / env_id / "vecnormalize.pkl"
    if stats is not None and stats.is_file():
        venv = VecNormalize.load(str(stats), venv)
        venv.training = False
        venv.norm_reward = False
    return venv


def write_video(
    frames: list[np.ndarray], path: str, fps: int = 10, max_width: int = 960, max_gif_frames: int = 100
) -> None:
    """MP4 (OpenCV) or GIF (Pillow), written to a temporary file and renamed: never half a file.

    Frames wider than ``max_width`` are downscaled; a GIF keeps at most ``max_gif_frames`` evenly spaced frames
    (and plays them proportionally slower), so that it stays a few megabytes.
    """
    import cv2

    if not frames:
        raise ValueError("no frames to write")
    suffix = os.path.splitext(path)[1].lower()
    if suffix not in (".mp4", ".gif"):
        raise ValueError(f"video path {path!r}: the extension must be .mp4 or .gif")
    if frames[0].shape[1] > max_width:
        scale = max_width / frames[0].shape[1]
        size = (max_width, round(frames[0].shape[0] * scale) // 2 * 2)
        frames = [cv2.resize(f, size, interpolation=cv2.INTER_AREA) for f in frames]
    if suffix == ".gif" and len(frames) > max_gif_frames:
        stride = int(np.ceil(len(frames) / max_gif_frames))
        frames, fps = frames[::stride], max(1, fps // stride)
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    handle, tmp = tempfile.mkstemp(dir=directory, suffix=suffix)
    os.close(handle)
    try:
        if suffix == ".gif":
            from PIL import Image

            images = [Image.fromarray(f) for f in frames]
            images[0].save(tmp, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
        else:
            height, width = frames[0].shape[:2]
            writer = cv2.VideoWriter(tmp, cv2.VideoWriter_fourcc(*"mp4v"), fps, (width, height))
            if not writer.isOpened():
                raise RuntimeError(f"OpenCV cannot write MP4 to {tmp}")
            for frame in frames:
                writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
            writer.release()
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def format_table(rows: dict[str, dict[str, float]]) -> str:
    names = ["episodes", *METRIC_NAMES]
    header = f"{'policy':<14}" + "".join(f"{n:>21}" for n in names)
    lines = [header, "-" * len(header)]
    for policy, summary in rows.items():
        lines.append(f"{policy:<14}" + "".join(f"{summary[n]:>21.3f}" for n in names))
    return "\n".join(lines)


def load_model(algo: str, model_path: Path, venv: Any) -> Any:
    from rl_zoo3.utils import ALGOS

    from sb3_erppo.zoo.exp_manager import install

    install()
    if not model_path.is_file():
        raise FileNotFoundError(f"model file {model_path} does not exist")
    # Schedules are not needed to act; loading without them avoids unpickling trouble across versions.
    custom_objects = {"learning_rate": 0.0, "lr_schedule": lambda _: 0.0, "clip_range": lambda _: 0.0}
    try:
        return ALGOS[algo].load(model_path, env=venv, custom_objects=custom_objects, device="cpu")
    except (ValueError, KeyError, OSError, EOFError) as error:
        raise ValueError(f"cannot load model {model_path}: {type(error).__name__}: {error}") from error
    except Exception as error:  # zipfile.BadZipFile, pickle errors ...
        raise ValueError(f"cannot load model {model_path}: the file is corrupt or not an SB3 model ({error})") from error


def main(argv: list[str] | None = None) -> dict[str, dict[str, float]]:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algo", default="erppo")
    parser.add_argument("--env", default="MaritimeSearch-v0")
    parser.add_argument("-f", "--folder", default="logs", help="log folder of the zoo runs")
    parser.add_argument("--exp-id", type=int, default=0, help="run number (0: latest)")
    parser.add_argument("--model", default=None, help="path of a model .zip (instead of -f/--exp-id)")
    parser.add_argument("--load-best", action="store_true", help="use best_model.zip of the run")
    parser.add_argument("--n-episodes", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--stochastic", action="store_true", help="sample actions instead of the mode")
    parser.add_argument("--video", default=None, help="write the first episode to this .mp4 or .gif")
    parser.add_argument("--fps", type=int, default=10)
    parser.add_argument("--baselines", action="store_true", help="also evaluate a random policy for reference")
    args = parser.parse_args(argv)
    if args.n_episodes < 1:
        parser.error(f"--n-episodes={args.n_episodes} must be >= 1")

    run_dir: Path | None
    if args.model is not None:
        model_path = Path(args.model)
        run_dir = model_path.parent if (model_path.parent / args.env).is_dir() else None
    else:
        run_dir = find_run(args.folder, args.algo, args.env, args.exp_id)
        model_path = run_dir / ("best_model.zip" if args.load_best else f"{args.env}.zip")
    config, run_args = load_run_config(run_dir, args.env) if run_dir is not None else ({}, {})
    venv = build_env(args.env, run_dir, config, run_args, seed=args.seed)
    model = load_model(args.algo, model_path, venv)

    frames: list[np.ndarray] = []
    recording = {"on": args.video is not None}

    def record(env: Any, _obs: Any, _actions: Any, _infos: Any) -> None:
        if recording["on"]:
            frames.append(env.get_images()[0])

    episodes = evaluate(model_policy(model, deterministic=not args.stochastic), venv, args.n_episodes,
                        on_step=record if args.video else None)
    rows = {args.algo: summarize(episodes)}
    if args.baselines:
        from sb3_erppo.search.evaluation import random_policy

        rows["random"] = summarize(evaluate(random_policy(venv, seed=args.seed), venv, args.n_episodes))
    print(format_table(rows))
    if args.video is not None:
        length = int(episodes[0]["length"])
        write_video(frames[: length + 1], args.video, fps=args.fps)
        print(f"wrote {args.video} ({min(len(frames), length + 1)} frames)")
    venv.close()
    return rows


if __name__ == "__main__":
    import sys

    from sb3_erppo.zoo.cli import run_command

    run_command("enjoy", sys.argv[1:])
