"""``python -m sb3_erppo.demo``: the main job — a short ERPPO + DSA training on the ``sar`` preset, and its results.

It runs the same commands a user would (``sb3_erppo.train`` on rl_zoo3 with the packaged ``erppo.yml``), then writes
into the output folder:

- ``learning_curve.png``: episode return against environment steps (``sb3_erppo.plot``);
- ``ambiguity_map.png``: the DSA learner's M̂ by altitude and weather, as trained during the run;
- ``camera_frame.png``: a camera frame of the trained team, annotated with boxes and ``p(o)`` labels;
- ``episode.gif`` (or ``.mp4`` with ``--video-format mp4``): an evaluation episode, mission map beside the cameras;
- ``objects_found.md`` / ``objects_found.json``: objects confirmed per episode, time to confirm and false
  confirmations and the probability of success at the horizon of the trained ERPPO team against every reference
  (random, the parallel sweep, the datum rule, the greedy POS planner and the privileged oracle), all on the same
  named evaluation episodes (:mod:`sb3_erppo.evaluation`);
- ``logs/``: the rl_zoo3 run folder (model, DSA learner, monitor files, config).

It trains on ``--preset sar`` (the realistic search and rescue sortie) with the v1 env (the belief map in the
observation, the actor's map CNN) and its POS reward by default; ``--preset paper`` reproduces the paper's table.
The default budget (``--timesteps 10000000`` at the YAML's 256 oceans) takes about 10 minutes of training on a
2-core machine (19-22k agent-steps/s, ``benchmarks/belief_throughput.py``).
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

ENV_ID = "MaritimeSearch-v1"


def _annotated_best_frame(venv: Any, policy: Any, steps: int) -> np.ndarray | None:
    """The camera frame with the most confident true detection during one episode, annotated."""
    from maritime_env import rendering

    core = venv.unwrapped.core
    best_score, best_frame = -1.0, None
    obs = venv.reset()
    for _ in range(steps):
        obs, _, dones, _ = venv.step(policy(obs))
        if dones[0]:
            break
        confidences = core.detections[0, :, :, 1] * (core.detections[0, :, :, 6] >= 0)
        uav = int(np.argmax(confidences.max(axis=1)))
        score = float(confidences[uav].max()) + 0.01 * float((core.detections[0, uav, :, 1] > 0).sum())
        if score > best_score:
            import cv2

            frame = rendering.render_camera_frame(core.camera_scene(0, uav), core.display_rng(0, uav))
            # enlarged to at least 768 px wide, so that the labels are readable; the boxes (in the detector's pixels)
            # are scaled onto it
            zoom = max(1, int(np.ceil(768 / frame.shape[1])))
            frame = cv2.resize(frame, (frame.shape[1] * zoom, frame.shape[0] * zoom), interpolation=cv2.INTER_CUBIC)
            from maritime_env.parallel_env import detections_on_frame

            detections = detections_on_frame(core.config, core.detections[0, uav], (frame.shape[1], frame.shape[0]))
            best_frame = rendering.annotate_frame(frame, detections, core.config.confirm_threshold)
            best_score = score
    return best_frame


def _markdown_table(rows: dict[str, dict[str, float]], n_episodes: int, preset: str = "sar") -> str:
    lines = [
        f"Objects found on the `{preset}` preset ({n_episodes} evaluation episodes, the same named episodes for every "
        "policy; the oracle reads the true positions)",
        "",
        "| policy | objects confirmed / episode | fraction | time to confirm [steps] | POS at the horizon "
        "| false confirmations | return |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, row in rows.items():
        lines.append(
            f"| {name} | {row['confirmed']:.2f} | {row['confirmed_fraction']:.2f} | {row['time_to_confirm']:.1f} | "
            f"{row.get('pos_at_horizon', float('nan')):.2f} | {row['false_confirmations']:.2f} | {row['return']:.1f} |"
        )
    return "\n".join(lines) + "\n"


def build_parser() -> argparse.ArgumentParser:
    """The command's parser; the DSA defaults are those of a run's ``dsa:`` block (:class:`~sb3_erppo.zoo.run.DSASettings`)."""
    from sb3_erppo.zoo.run import DSASettings

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("-o", "--output", default="results/demo")
    parser.add_argument("--preset", default="sar", help="maritime_env preset to train and evaluate on (default sar)")
    parser.add_argument("--reward", default="pos", help="the env's reward (default pos, the v1 default)")
    parser.add_argument("--timesteps", type=int, default=10_000_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--n-envs", type=int, default=None,
                        help="oceans trained in parallel, x n_uavs sub-envs (default: the YAML's)")
    parser.add_argument("--survey-samples", type=int, default=DSASettings.survey_samples,
                        help="records of the DSA learner's initial survey (default %(default)s)")
    parser.add_argument("--fit-epochs", type=int, default=DSASettings.fit_epochs,
                        help="epochs of the DSA learner's initial fit (default %(default)s)")
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--video-format", choices=["gif", "mp4"], default="gif")
    return parser


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    args = build_parser().parse_args(argv)
    import torch as th

    th.set_num_threads(2)  # the map CNN: two threads train it faster than one (benchmarks/belief_throughput.py)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    logs = out / "logs"
    start = time.time()

    # 1. Train ERPPO + DSA with the packaged YAML, through rl_zoo3 (as `python -m sb3_erppo.train` would).
    from sb3_erppo.zoo.train import main as train

    dsa = (f"dsa:dict(survey_samples={args.survey_samples},fit_epochs={args.fit_epochs},"
           f"retrain_freq={max(args.timesteps // 3, 1000)})")
    params = ([f"n_envs:{args.n_envs}"] if args.n_envs is not None else []) + [dsa]
    train(["--algo", "erppo", "--env", ENV_ID, "-n", str(args.timesteps), "--seed", str(args.seed), "-f", str(logs),
           "--num-threads", "2", "--progress", "--env-kwargs", f"preset:'{args.preset}'", f"reward:'{args.reward}'",
           "--eval-freq", "-1", "--verbose", "0", "-params", *params])
    run_dir = sorted((logs / "erppo").glob(f"{ENV_ID}_*"), key=lambda p: int(p.name.rsplit("_", 1)[1]))[-1]
    print(f"[{time.time() - start:6.0f} s] trained: {run_dir}")

    # 2. Pictures: learning curve and the DSA learner's map.
    from sb3_erppo.zoo.plot import plot

    plot([str(logs / "erppo")], str(out / "learning_curve.png"), labels=["ERPPO + DSA"],
         title=f"ERPPO on {ENV_ID} ({args.preset} preset, seed {args.seed})")
    from sb3_erppo.dsa import DSALearner
    from sb3_erppo.dsa.plotting import plot_ambiguity_map

    plot_ambiguity_map(DSALearner.load(run_dir / "dsa_learner.pt"), out / "ambiguity_map.png",
                       title="DSA learner: M̂ by altitude (columns) and weather (rows)")

    # 3. Evaluate the trained team and every reference on the same named episodes.
    from sb3_erppo.evaluation import EpisodeList, evaluate_episodes, model_policy, reference_policy, summarize
    from sb3_erppo.zoo.enjoy import build_env, load_model, load_run_config, write_video

    config, run_args = load_run_config(run_dir, ENV_ID)
    episodes_list = EpisodeList.for_seed(args.seed, args.eval_episodes)  # never the training copies' seeds

    def fresh_env() -> Any:
        return build_env(ENV_ID, run_dir, config, run_args, seed=episodes_list.base_seed)

    venv = fresh_env()
    model = load_model("erppo", run_dir / f"{ENV_ID}.zip", venv)
    frames: list[np.ndarray] = []
    config_max_steps = int(venv.unwrapped.config.max_steps)

    def record(env: Any, *_: Any) -> None:
        if len(frames) <= config_max_steps:
            frames.append(env.get_images()[0])

    rows: dict[str, dict[str, float]] = {}
    episodes = evaluate_episodes(model_policy(model), venv, episodes_list, on_step=record)
    rows["ERPPO + DSA"] = summarize(episodes)
    write_video(frames[: int(episodes[0]["length"]) + 1], str(out / f"episode.{args.video_format}"))
    labels = {"random": "random", "lawnmower": "parallel sweep", "datum": "datum rule", "greedy": "greedy POS planner",
              "oracle": "oracle (privileged)"}
    for name, label in labels.items():
        reference_env = fresh_env()
        rows[label] = summarize(evaluate_episodes(reference_policy(name, reference_env, seed=args.seed), reference_env,
                                                  episodes_list))

    frame = _annotated_best_frame(fresh_env(), model_policy(model), config_max_steps)
    if frame is not None:
        import cv2

        cv2.imwrite(str(out / "camera_frame.png"), cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))

    table = _markdown_table(rows, args.eval_episodes, args.preset)
    (out / "objects_found.md").write_text(table)
    summary = {"timesteps": args.timesteps, "seed": args.seed, "preset": args.preset, "reward": args.reward,
               "episode_list": episodes_list.to_dict(), "run_dir": str(run_dir), "policies": rows,
               "wall_clock_s": time.time() - start}
    (out / "objects_found.json").write_text(json.dumps(summary, indent=2, default=float))
    print(table)
    print(f"[{time.time() - start:6.0f} s] results in {out}/: " + ", ".join(sorted(p.name for p in out.iterdir())))
    return summary


if __name__ == "__main__":
    import sys

    from sb3_erppo.zoo.cli import run_command

    run_command("demo", sys.argv[1:])
