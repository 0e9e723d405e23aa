"""``python -m sb3_erppo.enjoy``: run a trained agent on the maritime simulator, print the task metrics, record a video.

It finds the run as rl_zoo3's ``enjoy`` does (``-f LOG_FOLDER --algo ALGO --env ENV_ID --exp-id N``: 0 = the latest
run, -1 = ``LOG_FOLDER/ALGO`` itself) or takes ``--model PATH.zip``; rebuilds the run's env stack with the run builder
(:mod:`sb3_erppo.zoo.run`: the saved hyperparameters and simulator overrides, the DSA learner ``dsa_learner.pt``,
VecNormalize statistics) and plays ``--n-episodes`` episodes, or ``-n/--n-timesteps`` steps of one ocean rounded
up to whole episodes. rl_zoo3's flags keep their meaning: ``--load-best`` (``best_model.zip``),
``--load-checkpoint N`` (``rl_model_N_steps.zip``, with the DSA learner and the VecNormalize statistics saved
beside it), ``--load-last-checkpoint``,
``--deterministic`` (the default, as in the zoo) or ``--stochastic``, and ``--no-render`` (no video). With
``--video PATH`` (``.mp4`` or ``.gif``) it writes the first episode: the mission map beside every UAV's annotated
camera frame.

Example::

    python -m sb3_erppo.enjoy --algo erppo --env MaritimeSearch-v0 -f logs -n 1000 --video erppo.gif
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
    if exp_id == -1:
        if not base.is_dir():
            raise FileNotFoundError(f"run folder {base} does not exist")
        return base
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


def run_spec(algo: str, env_id: str, config: dict[str, Any], args: dict[str, Any], seed: int) -> Any:
    """The run spec of a saved zoo run: its hyperparameters (``config.yml``) and simulator overrides (``args.yml``)."""
    from sb3_erppo.zoo.run import RunSpec

    hyperparams = {k: v for k, v in config.items() if k != "n_timesteps"}
    return RunSpec.from_hyperparams(algo, env_id, hyperparams, env_kwargs=args.get("env_kwargs") or {}, seed=seed,
                                    source=f"saved run ({algo} on {env_id})")


def build_env(env_id: str, run_dir: Path | None, config: dict[str, Any], args: dict[str, Any], seed: int, n_envs: int = 1,
              algo: str | None = None, learner_path: Path | None = None, model_path: Path | None = None,
              stats_path: Path | None = None):
    """The evaluation env of a saved run: the run builder's stack with the run's DSA learner and VecNormalize
    statistics (frozen), seeded ``seed``.

    :param learner_path: the DSA learner (default: ``run_dir/dsa_learner.pt``)
    :param model_path: the model that will play: the env gets the observation space it was saved with (a 0.1 run's
        M̂ default, :meth:`~sb3_erppo.zoo.run.RunSpec.for_saved_model`); default ``run_dir/<env_id>.zip``
    :param stats_path: the VecNormalize statistics (default: ``run_dir/<env_id>/vecnormalize.pkl``, the final ones)
    """
    from sb3_erppo.dsa import DSALearner

    algo = algo or str(args.get("algo") or "erppo")
    spec = run_spec(algo, env_id, config, args, seed)
    if model_path is None and run_dir is not None:
        model_path = run_dir / f"{env_id}.zip"
    if model_path is not None:
        spec = spec.for_saved_model(model_path)
    if learner_path is None and run_dir is not None:
        learner_path = run_dir / "dsa_learner.pt"
    learner = None
    if spec.dsa is not None and learner_path is not None and learner_path.is_file():
        learner = DSALearner.load(learner_path)
    if stats_path is None and run_dir is not None:
        stats_path = run_dir / env_id / "vecnormalize.pkl"
    return spec.make_vec_env(n_envs, seed=seed, learner=learner, eval_env=True,
                             normalize_stats=stats_path if stats_path is not None and stats_path.is_file() else None)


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


def _checkpoint(run_dir: Path, steps: int | None) -> tuple[Path, Path | None, Path | None]:
    """The model file of checkpoint ``steps`` (None: the last one), its DSA learner and its VecNormalize statistics
    (named as :class:`~sb3_erppo.common.checkpoints.AtomicCheckpointCallback` writes them), each if it has one."""
    import re

    found = {int(m.group(1)): p for p in run_dir.glob("rl_model_*_steps.zip") if (m := re.search(r"_(\d+)_steps", p.name))}
    if not found:
        raise FileNotFoundError(f"no checkpoint (rl_model_<steps>_steps.zip) in {run_dir}")
    if steps is None:
        steps = max(found)
    if steps not in found:
        raise FileNotFoundError(f"no checkpoint at {steps} steps in {run_dir}; there are {sorted(found)}")
    learner = run_dir / f"dsa_{steps}_steps" / "dsa_learner.pt"
    stats = run_dir / f"rl_model_vecnormalize_{steps}_steps.pkl"
    return found[steps], learner if learner.is_file() else None, stats if stats.is_file() else None


def main(argv: list[str] | None = None) -> dict[str, dict[str, float]]:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algo", default="erppo")
    parser.add_argument("--env", default="MaritimeSearch-v0")
    parser.add_argument("-f", "--folder", default="logs", help="log folder of the zoo runs")
    parser.add_argument("--exp-id", type=int, default=0, help="run number (0: latest, -1: FOLDER/ALGO itself)")
    parser.add_argument("--model", default=None, help="path of a model .zip (instead of -f/--exp-id)")
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--load-best", action="store_true", help="use best_model.zip of the run")
    which.add_argument("--load-checkpoint", type=int, default=None, metavar="STEPS",
                       help="use the checkpoint rl_model_STEPS_steps.zip (and its DSA learner)")
    which.add_argument("--load-last-checkpoint", action="store_true", help="use the run's last checkpoint")
    length = parser.add_mutually_exclusive_group()
    length.add_argument("--n-episodes", type=int, default=None, help="episodes to play (default 5)")
    length.add_argument("-n", "--n-timesteps", type=int, default=None,
                        help="steps of one ocean to play, rounded up to whole episodes (rl_zoo3's flag)")
    parser.add_argument("--seed", type=int, default=0)
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--deterministic", action="store_true", help="the policy's mode (the default, as in rl_zoo3)")
    mode.add_argument("--stochastic", action="store_true", help="sample actions instead of the mode")
    parser.add_argument("--no-render", action="store_true", help="render nothing (no video even with --video)")
    parser.add_argument("--video", default=None, help="write the first episode to this .mp4 or .gif")
    parser.add_argument("--fps", type=int, default=10)
    parser.add_argument("--baselines", action="store_true", help="also evaluate a random policy for reference")
    args = parser.parse_args(argv)
    if args.n_episodes is not None and args.n_episodes < 1:
        parser.error(f"--n-episodes={args.n_episodes} must be >= 1")
    if args.n_timesteps is not None and args.n_timesteps < 1:
        parser.error(f"-n/--n-timesteps={args.n_timesteps} must be >= 1")
    video = None if args.no_render else args.video

    run_dir: Path | None
    learner_path = stats_path = None
    if args.model is not None:
        model_path = Path(args.model)
        run_dir = model_path.parent if (model_path.parent / args.env).is_dir() else None
    else:
        run_dir = find_run(args.folder, args.algo, args.env, args.exp_id)
        if args.load_checkpoint is not None or args.load_last_checkpoint:
            model_path, learner_path, stats_path = _checkpoint(run_dir, args.load_checkpoint)
        else:
            model_path = run_dir / ("best_model.zip" if args.load_best else f"{args.env}.zip")
    config, run_args = load_run_config(run_dir, args.env) if run_dir is not None else ({}, {})
    venv = build_env(args.env, run_dir, config, run_args, seed=args.seed, algo=args.algo, learner_path=learner_path,
                     model_path=model_path, stats_path=stats_path)
    model = load_model(args.algo, model_path, venv)
    if args.n_episodes is not None:
        n_episodes = args.n_episodes
    elif args.n_timesteps is not None:
        n_episodes = -(-args.n_timesteps // int(venv.unwrapped.config.max_steps))
    else:
        n_episodes = 5

    frames: list[np.ndarray] = []

    def record(env: Any, _obs: Any, _actions: Any, _infos: Any) -> None:
        frames.append(env.get_images()[0])

    episodes = evaluate(model_policy(model, deterministic=not args.stochastic), venv, n_episodes,
                        on_step=record if video else None)
    rows = {args.algo: summarize(episodes)}
    if args.baselines:
        from sb3_erppo.search.evaluation import random_policy

        rows["random"] = summarize(evaluate(random_policy(venv, seed=args.seed), venv, n_episodes))
    print(format_table(rows))
    if video is not None:
        length = int(episodes[0]["length"])
        write_video(frames[: length + 1], video, fps=args.fps)
        print(f"wrote {video} ({min(len(frames), length + 1)} frames)")
    venv.close()
    return rows


if __name__ == "__main__":
    import sys

    from sb3_erppo.zoo.cli import run_command

    run_command("enjoy", sys.argv[1:])
