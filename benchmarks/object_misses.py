"""Which objects a team misses, and why: per object class (person, vessel), the share of episodes in which it was
confirmed, seen but never confirmed (some UAV's locational probability for it rose above 0 but stayed below
``confirm_threshold``), or never seen at all (no detection of it ever: outside every footprint, or inside one and not
detected), for every reference that knows no more than the agents (and the
oracle), on the same named episodes of the v1 env.

    python benchmarks/object_misses.py                                  # sar, both action types, 3 seeds x 100
    python benchmarks/object_misses.py --map-objects persons            # the vessel in no map
    python benchmarks/object_misses.py --seeds 0 --episodes 20          # quicker

What it explains: whether a team's missing confirmations come from finding (objects never detected) or from
confirming (objects seen and not confirmed), and which class is missed. Misses are also split by the episode's sea
state at reset (wave amplitude below or above the preset range's middle; on a preset whose weather changes within an
episode, such as ``storm``, that is the start's), since sea state sets the drift the belief map assumes and what a
camera resolves.

It also checks the belief map's calibration per sea-state band (``calibration``): at each episode's last step before
its end, the persons' map's POS (what the map says the looks achieved) and the team's coverage of each person's true
cell (what the looks achieved where the persons really were, by the same per-look POD), against the share of persons
confirmed in the episode (what happened). A map whose POS runs ahead of the confirmations while the coverage at the truth
keeps up with it counts looks it did not make: the greedy planner with ``aim="centre"`` (``greedy_centre``), whose
footprint, narrower than a cell at the low altitudes of rough seas, keeps returning to the same patch of a cell
while the map spreads each look over the whole cell.

The vessel has a map of its own (``map_objects="all"``, the default): it starts at the datum and drifts with its own
leeway (3 % of the wind against a person's 0.96 %); with ``map_objects="persons"`` a planner finds it only where its
search of the persons' map happens to pass.

Writes ``benchmarks/results/object_misses.json`` (``object_misses_persons.json`` with ``--map-objects persons``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Any

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from benchmarks._machine import git_commit, machine_info
from sb3_erppo.common.files import atomic_write_json

RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")
ENV_IDS = {"continuous": "MaritimeSearch-v1", "discrete": "MaritimeSearchDiscrete-v1"}
REFERENCES = ("lawnmower", "datum", "greedy", "greedy_centre", "oracle")


def play(policy_for: Any, action_type: str, preset: str, seed: int, n_episodes: int, n_envs: int,
         map_objects: str = "all") -> dict[str, Any]:
    """Per-object outcomes of ``policy_for(venv)`` on the seed's named episodes."""
    from maritime_env.vec_env import frames_source
    from sb3_erppo.evaluation import EpisodeList, evaluate_episodes
    from sb3_erppo.zoo.run import maritime_vec_env

    episodes = EpisodeList.for_seed(seed, n_episodes)
    venv = maritime_vec_env(ENV_IDS[action_type], n_envs, episodes.base_seed, {"preset": preset, "reward": "pos",
                                                                                   "map_objects": map_objects})
    source = frames_source(venv)
    core = source.core
    cfg = core.config
    n_u, n_o = core.n_uavs, core.n_objects
    best = np.zeros((n_episodes, n_o))
    seen = np.zeros((n_episodes, n_o), dtype=bool)
    waves = np.full(n_episodes, np.nan)
    last: dict[str, np.ndarray] = {}
    n_p = cfg.n_persons
    # the map's calibration: at each episode's last step before its end (the env's map after it is the next one's),
    # the persons' map's POS and the team's coverage of each person's true cell; against whether each person was
    # confirmed by the episode's end
    map_pos = np.full(n_episodes, np.nan)
    coverage = np.full((n_episodes, n_p), np.nan)

    def on_step(env: Any, obs: Any, actions: Any, infos: Any, episode: np.ndarray) -> None:
        playing = episode.reshape(-1, n_u)[:, 0]
        belief = core.belief
        rows_now = np.flatnonzero(playing >= 0)
        if belief is not None and rows_now.size and n_p:
            g = belief.cells
            xy = belief.to_map(core.object_positions[rows_now, :n_p], rows_now[:, None])
            ij = np.floor(xy / belief.cell_size).astype(np.int64)
            on_map = np.all((ij >= 0) & (ij < g), axis=-1)
            ij = np.clip(ij, 0, g - 1)
            team = belief.team_coverage[rows_now[:, None], ij[..., 0], ij[..., 1]]
            coverage[playing[rows_now]] = np.where(on_map, team, 0.0)
            map_pos[playing[rows_now]] = belief.found[rows_now]
        if actions is None:  # a reset: the episodes' sea state, drawn at reset, and what the first frames saw
            lp = np.asarray(source.current_frames.locational_probabilities).reshape(-1, n_u, n_o).max(axis=1)
            for c in np.flatnonzero(playing >= 0):
                waves[playing[c]] = core.weather[c, 3]
                seen[playing[c]] |= lp[c] > 0
        elif "episode" in last:  # this step's frames belong to the episodes that played before it
            before = last["episode"]
            lp = np.asarray(source.step_frames.locational_probabilities).reshape(-1, n_u, n_o).max(axis=1)
            rows = np.flatnonzero(before >= 0)
            best[before[rows]] = np.maximum(best[before[rows]], lp[rows])
            seen[before[rows]] |= lp[rows] > 0
        last["episode"] = playing.copy()

    rows = evaluate_episodes(policy_for(venv), venv, episodes, on_step=on_step)
    if np.isnan(waves).any():
        raise RuntimeError("an episode's sea state was not read at its reset")
    confirmed = best >= cfg.confirm_threshold
    assert np.array_equal(confirmed.sum(axis=1), [r["confirmed"] for r in rows]), "per-object tally disagrees"
    classes = {"person": slice(0, cfg.n_persons), "vessel": slice(cfg.n_persons, n_o)}
    rough = waves > 0.5 * sum(cfg.wave_amplitude_range)
    out: dict[str, Any] = {"confirmed": float(np.mean(confirmed.sum(axis=1))), "rough_share": float(np.mean(rough))}
    if n_p and not np.isnan(map_pos).any():
        out["calibration"] = {band: {"map_pos": float(np.mean(map_pos[sel])),
                                     "coverage_at_truth": float(np.mean(coverage[sel])),
                                     "persons_confirmed": float(np.mean(confirmed[sel, :n_p]))} if sel.any() else None
                              for band, sel in (("calm", ~rough), ("rough", rough))}
    for name, cols in classes.items():
        c, s = confirmed[:, cols], seen[:, cols]
        out[name] = {"confirmed": float(np.mean(c)), "seen_not_confirmed": float(np.mean(s & ~c)),
                     "never_seen": float(np.mean(~s)),
                     "never_seen_calm": float(np.mean(~s[~rough])) if (~rough).any() else None,
                     "never_seen_rough": float(np.mean(~s[rough])) if rough.any() else None}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--preset", default="sar")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--action-types", default="continuous,discrete")
    parser.add_argument("--map-objects", default="all", help="what the belief maps model (MaritimeSearchConfig)")
    args = parser.parse_args()
    from maritime_env.config import MAP_OBJECTS

    if args.map_objects not in MAP_OBJECTS:
        parser.error(f"--map-objects {args.map_objects!r}: allowed {list(MAP_OBJECTS)}")
    action_types = args.action_types.split(",")
    unknown = sorted(set(action_types) - set(ENV_IDS))
    if unknown:
        parser.error(f"--action-types {unknown}: allowed {sorted(ENV_IDS)}")
    from sb3_erppo.evaluation import reference_policy

    t0 = time.perf_counter()
    from sb3_erppo.search.policies import greedy_pos_policy

    policies: dict[str, Any] = {name: (lambda n: lambda venv: reference_policy(n, venv, seed=0))(name)
                                for name in REFERENCES if name != "greedy_centre"}
    policies["greedy_centre"] = lambda venv: greedy_pos_policy(venv, aim="centre")
    policies = {name: policies[name] for name in REFERENCES}
    runs = []
    for action_type in action_types:
        for seed in args.seeds:
            for name, policy_for in policies.items():
                row = play(policy_for, action_type, args.preset, seed, args.episodes, 20, args.map_objects)
                runs.append({"action_type": action_type, "seed": seed, "policy": name, **row})
                print(json.dumps(runs[-1]), flush=True)
    summary: dict[str, Any] = {}
    for r in runs:
        summary.setdefault(r["action_type"], {}).setdefault(r["policy"], []).append(r)
    for by_policy in summary.values():
        for name, rows in by_policy.items():
            by_policy[name] = {"confirmed": float(np.mean([r["confirmed"] for r in rows])),
                               **{cls: {k: _mean([r[cls][k] for r in rows]) for k in rows[0][cls]}
                                  for cls in ("person", "vessel")}}
            if all("calibration" in r for r in rows):
                by_policy[name]["calibration"] = {
                    band: {k: _mean([r["calibration"][band][k] if r["calibration"][band] else None for r in rows])
                           for k in ("map_pos", "coverage_at_truth", "persons_confirmed")}
                    for band in ("calm", "rough")}
    result = {"command": " ".join(["python benchmarks/object_misses.py", *sys.argv[1:]]), "machine": machine_info(),
              "commit": git_commit(), "wall_s": time.perf_counter() - t0, "preset": args.preset, "reward": "pos",
              "map_objects": args.map_objects,
              "seeds": args.seeds, "episodes_per_seed": args.episodes, "summary": summary,
              "runs": runs}
    name = "object_misses.json" if args.map_objects == "all" else f"object_misses_{args.map_objects}.json"
    atomic_write_json(os.path.join(RESULTS, name), result)
    print(json.dumps(summary, indent=1))


def _mean(values: list[Any]) -> float | None:
    kept = [v for v in values if v is not None]
    return float(np.mean(kept)) if kept else None


if __name__ == "__main__":
    main()
