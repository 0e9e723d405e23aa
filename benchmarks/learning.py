"""Learning benchmark: does ERPPO help search? Every contestant × seed × action type is one Ray task.

Contestants (names used in the result files)
--------------------------------------------
=================  ====================================================================================
``erppo``          ERPPO (hyperparams/erppo.yml): policy entropy, per-sample gating at σ = 0.9 (since 0.2; 0.1's YAML
                   gated the batch at 0.5), ambiguity observation (DSA)
``erppo_detection`` the same with ``er_entropy="detection"`` (paper Eq. (exp_entropy): the change of the expected
                   detection entropy, H_det = H_b(M̂) by default; docs/erppo.md "The detection variant")
``erppo_sample``   the same with ``er_gating="sample"``: since 0.2 the same settings as ``erppo`` (the YAML gates per
                   sample); kept so that the 0.1 result folders keep their names until the contestants are re-planned
``erppo_noamb``    the same without the DSA learner / ambiguity observation (every sample on the L2 branch)
``erppo_sigma``    sample gating with σ = 0.1: chosen for 0.1's DSA learner, whose M̂ rarely reached 0.5 (mean 0.04 on
                   ``paper``); with 0.2's learner (mean M̂ 0.9 on ``paper``) it puts nearly every sample on L1
``erppo_off``      the ER ablation on identical settings: ``erppo``'s YAML, DSA learner and policy at ``er_coef=0``
``erppo_scratch``  the kickstart's ablation (discrete only): ``erppo`` without its ``kickstart:`` block, at the step
                   size the discrete entry had before it (5e-4)
``mappo``          hyperparams/mappo.yml: ERPPO with the term off and the official MAPPO recipe's options
``ippo``           hyperparams/ppo.yml: SB3 PPO, actor and critic on the local observation, parameter sharing
``sac``            hyperparams/sac.yml (continuous only), parameter sharing on the local observation
``ddqn``           hyperparams/ddqn.yml (discrete only), :class:`sb3_erppo.ddqn.DoubleDQN`
``qmix``           discrete only, optional extra: TorchRL's QMixer/QMixerLoss/SoftUpdate/replay buffer on the same
                   batched VecEnv (ddqn.yml's replay and exploration settings); without TorchRL the run records why.
                   BenchMARL is not used: ``pip install --dry-run benchmarl`` (1.5.2) pins torchrl<0.12, which pulls
                   torch 2.14.1 + CUDA wheels over the pinned CPU torch 2.13.0; torchrl 0.14.1 alone keeps it
``random``         uniform random actions
``lawnmower``      :func:`sb3_erppo.search.policies.lawnmower_policy` (parallel sweep, search-theory altitude)
``datum``          :func:`sb3_erppo.search.policies.datum_policy` (every UAV to the datum at the confirm altitude)
``greedy``         :func:`sb3_erppo.search.policies.greedy_pos_policy` (the greedy POS planner)
``oracle``         :func:`sb3_erppo.search.policies.oracle_policy` (knows the true positions; privileged)
=================  ====================================================================================

The hyperparameters are read from the packaged YAMLs (``sb3_erppo/hyperparams``); a profile only overrides the
budget-related keys (``n_timesteps``, ``n_envs``, replay warm-up and buffer sizes, the DSA survey size and retrain
frequency), listed in the profile and recorded in every ``result.json``.

Profiles
--------
``smoke``   the pipeline end to end in a minute or two (1 seed, tiny budgets); results are not meaningful.
``quick``   every contestant, 3 seeds, both action types, the ``easy`` preset, small budgets, plus the retraining
            scenario (ERPPO vs MAPPO) and the references on the ``paper`` preset; sized to finish in under 30 minutes
            on a 2-core machine (measured: 9 min at half these budgets; the wall time is in ``runs.json``).
``full``    ≥ 5 seeds, the ``paper`` preset, the YAMLs' own budgets (2e6 PPO-family, 1e6 off-policy steps). It does
            not finish on a laptop: it is resumable (finished runs are skipped) and runs on a cluster with
            ``--ray-address``.
``sar``     the headline task: 5 seeds, the ``sar`` preset on the v1 env (belief map, POS reward), both action types,
            5M agent-steps per learner; erppo, erppo_off, mappo and the references, in that order of value.
``storm``   the ER ablation in harsh, changing weather: the ``storm`` preset, 5 seeds, continuous actions, sar's
            budget. Like every profile it plans every contestant; the ablation is ``--only erppo,erppo_off`` and the
            references (``random,lawnmower,datum,greedy,oracle``).
``paper``   the paper's table (``paper`` preset) on the v1 env and the POS reward, 5 seeds, both action types, 2M
            agent-steps per learner; its retraining scenario (discrete) retrains erppo and mappo for 1M agent-steps
            in a sea state beyond the pretraining maximum (:data:`UNSEEN_SEA`), where the references are scored too.

``smoke``, ``quick`` and ``full`` train and evaluate with ``reward="information"`` (paper Eq. (value), the team's
gain in best locational probability). The paper's detection-count reward is kept for the references only
(``--profile ... --reward-check``): with termination once every object is confirmed, a per-step detection count
pays for *not* finishing, so an oracle scores below random on it (measured, see ``references_detection_reward``
in the aggregate), which would make the normalized return meaningless.

A run is skipped on restart when its ``result.json`` carries the fingerprint of the same task and profile settings;
a result from other settings is stale and is redone.

Layout: ``benchmarks/results/learning/<profile>/<action_type>/<contestant>/seed_<n>/`` with ``result.json``
(hyperparameters, budgets, wall time, evaluation episodes and their mean), ``curve.csv`` (evaluation during
training) and ``error.txt`` when the run failed. The retraining scenario writes under
``<profile>/retrain/<action_type>/<contestant>/seed_<n>/`` (``curve.csv`` over the retraining steps, its first
point the pretrained policy's zero-shot score); its pretraining run is the contestant's main run, which keeps
``model.zip``.

Run: ``python benchmarks/learning.py --profile quick`` (local Ray, 2 tasks at once);
``--ray-address auto`` for a cluster; ``--only erppo,mappo`` to restrict; ``--seeds 3,4`` to split a profile
between processes or machines that share the results folder (a run another process finished meanwhile is skipped
when its turn comes); ``--list`` to print the runs, their state and the estimated cost of those still to do.

Before it starts, a session prints what its runs will cost (:func:`estimate_cost`: each contestant's measured seconds
per agent-step, or a reference's wall time, over the finished runs on the same preset, in sessions of 180 min) and
records the estimate in ``runs.json``; the profile's page shows it beside each session's real wall time.

While a learner trains, its folder holds ``progress.json`` (timesteps done of the budget, elapsed time, a linear
ETA of the training, host, pid, UTC time of the update), rewritten atomically every 30 s by a heartbeat thread and
removed when the run ends; ``--list`` shows a run with one as ``running`` (its heartbeat is under 5 minutes old and,
on this host, its process is alive) or ``stopped`` (the writer is gone: a killed run, whose progress is lost).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import gc
import json
import math
import os
import socket
import sys
import threading
import time
import traceback
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

RESULTS_ROOT = ROOT / "benchmarks" / "results" / "learning"
HYPERPARAMS_DIR = ROOT / "sb3_erppo" / "hyperparams"
ENV_IDS = {"continuous": "MaritimeSearch-v1", "discrete": "MaritimeSearchDiscrete-v1"}

CONTESTANTS: dict[str, dict[str, Any]] = {
    "erppo": {"yaml": "erppo", "algo": "erppo", "dsa": True, "overrides": {}},
    "erppo_detection": {"yaml": "erppo", "algo": "erppo", "dsa": True, "overrides": {"er_entropy": "detection"}},
    "erppo_sample": {"yaml": "erppo", "algo": "erppo", "dsa": True, "overrides": {"er_gating": "sample"}},
    "erppo_noamb": {"yaml": "erppo", "algo": "erppo", "dsa": False, "overrides": {}},
    # the ER ablation on identical settings: erppo's YAML, DSA learner and policy, the term switched off
    "erppo_off": {"yaml": "erppo", "algo": "erppo", "dsa": True, "overrides": {"er_coef": 0.0}},
    "erppo_sigma": {"yaml": "erppo", "algo": "erppo", "dsa": True,
                    "overrides": {"er_gating": "sample", "ambiguity_threshold": 0.1}},
    # the kickstart's ablation: erppo's discrete entry without it, at the step size the entry had before it
    "erppo_scratch": {"yaml": "erppo", "algo": "erppo", "dsa": True,
                      "overrides": {"kickstart": None, "learning_rate": 5e-4}, "action_types": ("discrete",)},
    "mappo": {"yaml": "mappo", "algo": "mappo", "dsa": False, "overrides": {}},
    "ippo": {"yaml": "ppo", "algo": "ppo", "dsa": False, "overrides": {}},
    "sac": {"yaml": "sac", "algo": "sac", "dsa": False, "overrides": {}, "action_types": ("continuous",)},
    "ddqn": {"yaml": "ddqn", "algo": "ddqn", "dsa": False, "overrides": {}, "action_types": ("discrete",)},
    "qmix": {"algo": "qmix", "action_types": ("discrete",)},
    "random": {"algo": "reference"},
    "lawnmower": {"algo": "reference"},
    "datum": {"algo": "reference"},
    "greedy": {"algo": "reference"},
    "oracle": {"algo": "reference"},
}
#: the evaluation protocol of the results (2: named episode lists, disjoint seed streams); part of every run's
#: fingerprint, so results of another protocol, or of a preset that has changed since, are redone
PROTOCOL = 2
#: the references that know no more than the agents (the oracle reads the true positions)
NON_PRIVILEGED_REFERENCES = ("lawnmower", "datum", "greedy")
PPO_FAMILY = ("erppo", "ppo")
#: simulator config fields added after results existed, with the value that reproduces the earlier flights: a
#: fingerprint leaves a field out at that value
NEUTRAL_FIELDS: dict[str, Any] = {"horizontal_control": "velocity", "waypoint_range": None, "observe_weather": False,
                                  "map_objects": "persons"}
#: what the profiles whose runs predate the vessel's map pin (their env_config): the persons' map only, as they ran
PERSONS_MAP = {"map_objects": "persons"}
#: their notes say so, and what else changed since (not in a fingerprint: the code is the commit's)
PREDATES = ("; its committed runs predate the vessel's map (map_objects='persons' pinned) and the greedy planner's "
            "spread aim (its reference and kickstart runs aimed at cell centres)")
#: profile fields that say what the profile plans, not how a run runs: a fingerprint leaves them out
PLAN_ONLY_FIELDS = ("seeds", "action_types", "reference_presets", "notes")
OFF_POLICY = ("sac", "ddqn")
#: the profiles whose learner results are also stale when their packaged YAML's hyperparameters have changed since the
#: run (the result's recorded ``hyperparameters`` against :func:`effective_hyperparameters` now); the fingerprint
#: does not hold the YAMLs, and the older profiles' runs each ran with the YAML of their commit (their notes say
#: what they predate)
HYPERPARAMETERS_CHECKED = ("smoke", "sar", "storm")


@dataclass
class Profile:
    """Budgets of one benchmark profile (everything else comes from the YAMLs)."""

    name: str
    seeds: tuple[int, ...]
    preset: str
    env_config: dict[str, Any]
    ppo_timesteps: int
    off_policy_timesteps: int
    n_envs: int | None  # None: the YAML's n_envs
    off_policy_overrides: dict[str, Any]
    dsa_overrides: dict[str, Any]
    eval_episodes: int
    eval_envs: int
    curve_points: int
    curve_episodes: int
    retrain: dict[str, Any] | None = None
    action_types: tuple[str, ...] = ("continuous", "discrete")
    #: presets on which only the references (random, lawnmower, datum, greedy, oracle) are also evaluated
    reference_presets: tuple[str, ...] = ()
    notes: str = ""
    extra: dict[str, Any] = field(default_factory=dict)


#: the unseen ocean of the retraining scenario: rougher and foggier than the pretraining ocean
ROUGH_OCEAN = {"fog_range": (0.1, 0.3), "rain_range": (0.3, 1.0), "wave_amplitude_range": (30.0, 80.0)}

#: the unseen ocean of the paper profile's retraining scenario: a sea state beyond the pretraining maximum (wave
#: amplitude 0.9-1.5 m, H_s 1.8-3 m, against at most 0.8 m), and with it, by the ocean model, a stronger wind, faster
#: drift, more whitecaps and more trough hiding; fog and rain stay in their pretraining ranges
UNSEEN_SEA = {"wave_amplitude_range": (90.0, 150.0)}
#: the references scored in the retraining scenario's ocean, on the retraining runs' evaluation episodes
RETRAIN_REFERENCES = ("random", "lawnmower", "datum", "greedy", "oracle")

#: the headline task: the realistic sortie, the v1 env (belief map, POS reward), continuous actions first (the issue
#: "benchmark v2" orders the budget: sar continuous, then sar discrete, paper, the other baselines, storm)
_SAR_PROFILE = Profile(
    name="sar", seeds=(0, 1, 2, 3, 4), preset="sar", env_config={"reward": "pos"},
    ppo_timesteps=5_000_000, off_policy_timesteps=1_000_000, n_envs=None,
    off_policy_overrides={}, dsa_overrides={"retrain_freq": 1_000_000},
    eval_episodes=100, eval_envs=20, curve_points=10, curve_episodes=32, action_types=("continuous", "discrete"),
    notes="sar preset, v1 env and POS reward, 5M agent-steps per learner (discrete learners: 1M of them kickstart "
          "from the greedy planner, then a behaviour-cloning anchor on its labels holds, the packaged YAML's)",
)

PROFILES: dict[str, Profile] = {
    "smoke": Profile(
        name="smoke", seeds=(0,), preset="easy", env_config={"reward": "information"},
        ppo_timesteps=2_400, off_policy_timesteps=600, n_envs=2,
        off_policy_overrides={"learning_starts": 200, "buffer_size": 10_000, "gradient_steps": 1},
        dsa_overrides={"survey_samples": 1_000, "fit_epochs": 2, "retrain_freq": 1_200, "min_records": 100},
        eval_episodes=2, eval_envs=2, curve_points=2, curve_episodes=2,
        retrain={"pretrain_timesteps": 2_400, "retrain_timesteps": 2_400, "contestants": ("erppo", "mappo"),
                 "action_type": "continuous", "ocean": ROUGH_OCEAN},
        notes="pipeline check only", reference_presets=("paper",),
    ),
    "quick": Profile(
        name="quick", seeds=(0, 1, 2), preset="easy", env_config={"reward": "information", **PERSONS_MAP},
        ppo_timesteps=72_000, off_policy_timesteps=36_000, n_envs=4,
        off_policy_overrides={"learning_starts": 1_000, "buffer_size": 50_000, "gradient_steps": 1},
        dsa_overrides={"survey_samples": 5_000, "fit_epochs": 10, "retrain_freq": 24_000, "min_records": 500},
        eval_episodes=100, eval_envs=8, curve_points=8, curve_episodes=32,
        retrain={"pretrain_timesteps": 72_000, "retrain_timesteps": 72_000, "contestants": ("erppo", "mappo"),
                 "action_type": "continuous", "ocean": ROUGH_OCEAN},
        notes="easy preset, small budgets: a pipeline-scale comparison, far from convergence" + PREDATES,
        reference_presets=("paper",),
    ),
    "full": Profile(
        name="full", seeds=(0, 1, 2, 3, 4), preset="paper", env_config={"reward": "information", **PERSONS_MAP},
        ppo_timesteps=2_000_000, off_policy_timesteps=1_000_000, n_envs=None,
        off_policy_overrides={}, dsa_overrides={},
        eval_episodes=100, eval_envs=8, curve_points=20, curve_episodes=32,
        retrain={"pretrain_timesteps": 2_000_000, "retrain_timesteps": 1_000_000, "contestants": ("erppo", "mappo"),
                 "action_type": "continuous", "ocean": {"fog_range": (0.1, 0.3), "rain_range": (0.3, 1.0),
                                                        "wave_amplitude_range": (40.0, 80.0)}},
        notes="paper preset, the YAMLs' budgets; resumable, needs a cluster or days" + PREDATES,
    ),
    "sar": _SAR_PROFILE,
    # sar in harsh, changing weather (the storm preset): the ER ablation's third ocean (the issue "benchmark v2" asks
    # P(erppo > erppo_off) on sar, paper and storm); sar's settings and budget, continuous actions
    # (its runs predate the vessel's map: the persons' map only, PERSONS_MAP)
    "storm": replace(_SAR_PROFILE, name="storm", preset="storm", action_types=("continuous",),
                     env_config={**_SAR_PROFILE.env_config, **PERSONS_MAP},
                     dsa_overrides=dict(_SAR_PROFILE.dsa_overrides),
                     off_policy_overrides=dict(_SAR_PROFILE.off_policy_overrides),
                     notes="storm preset (sar in harsh, changing weather), v1 env and POS reward, 5M agent-steps per "
                           "learner: the ER ablation in harsh, changing weather" + PREDATES),
    # the paper's table (area, altitude band, horizon, 1 m/step, weather ranges, team) on the v1 env and the POS
    # reward: the block after sar in the issue "benchmark v2"'s order; its question is whether ERPPO beats the datum
    # rule, which a team that can fly only 200 m per episode makes strong (its runs predate the vessel's map: the
    # persons' map only, PERSONS_MAP)
    "paper": Profile(
        name="paper", seeds=(0, 1, 2, 3, 4), preset="paper", env_config={"reward": "pos", **PERSONS_MAP},
        ppo_timesteps=2_000_000, off_policy_timesteps=1_000_000, n_envs=None,
        off_policy_overrides={}, dsa_overrides={"retrain_freq": 1_000_000},
        eval_episodes=100, eval_envs=20, curve_points=10, curve_episodes=32, action_types=("continuous", "discrete"),
        retrain={"pretrain_timesteps": 2_000_000, "retrain_timesteps": 1_000_000, "contestants": ("erppo", "mappo"),
                 "action_type": "discrete", "ocean": UNSEEN_SEA, "references": RETRAIN_REFERENCES},
        notes="paper preset (the paper's table), v1 env and POS reward, 2M agent-steps per learner (discrete learners: "
              "1M of them kickstart from the greedy planner, as the packaged YAML did before its constant anchor)"
              + PREDATES,
    ),
}


# ====================================================================== files
def write_json_atomic(path: Path, payload: dict[str, Any]) -> None:
    """``sb3_erppo.dsa.atomic_write`` of the JSON: a reader sees the old file or the new one, never half of one, and
    a failed write leaves the old file and no temporary."""
    from sb3_erppo.common.files import atomic_write

    text = json.dumps(payload, indent=2, default=_json_default).encode()  # fails before anything is touched
    atomic_write(path, lambda handle: handle.write(text))


@contextlib.contextmanager
def _locked(path: Path, wait: bool = True) -> Iterator[bool]:
    """An exclusive advisory lock on ``<path>.lock``, for processes sharing a results folder (``--seeds`` splits):
    ``runs.json`` is updated by one at a time, the DSA learner is fitted once, a run folder has one writer. Yields
    whether the lock is held (``wait=False`` gives up at once when another process holds it). ``flock`` locks work
    on local disks and on NFS with a lock daemon; on CIFS, sshfs or FUSE mounts they may lock only within one
    machine: give each machine its own ``--seeds`` there. Where ``fcntl`` is missing (Windows) nothing is locked."""
    try:
        import fcntl
    except ImportError:  # Windows
        yield True
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.with_name(path.name + ".lock"), "a") as handle:
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            yield False
            return
        try:
            yield True
        finally:
            fcntl.flock(handle.fileno(), fcntl.LOCK_UN)


def append_session(log: Path, session: dict[str, Any]) -> None:
    """Add or replace (by ``id``) one session entry of ``runs.json``, under its lock: another process sharing the
    folder may be saving its own session at the same moment."""
    with _locked(log):
        previous = json.loads(log.read_text()) if log.exists() else {"sessions": []}
        others = [s for s in previous["sessions"] if s.get("id") != session["id"]]
        write_json_atomic(log, {**previous, "sessions": [*others, session]})


def _json_default(value: Any) -> Any:
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple):
        return list(value)
    return repr(value)


def _relative(path: str | os.PathLike | None) -> str | None:
    """A path as the result files record it: relative to the repository when it lies inside it."""
    if path is None:
        return None
    try:
        return str(Path(path).resolve().relative_to(ROOT))
    except ValueError:
        return str(path)


def run_dir(profile: str, action_type: str, contestant: str, seed: int, scenario: str = "main") -> Path:
    base = RESULTS_ROOT / profile
    if scenario == "retrain":
        base = base / "retrain"
    return base / action_type / contestant / f"seed_{seed}"


PROGRESS_FILE = "progress.json"
PROGRESS_INTERVAL_S = 30.0
HEARTBEAT_STALE_S = 300.0  # a heartbeat from another host older than this reads as a stopped run


class Progress:
    """The heartbeat of one training run, as a context manager: ``progress.json`` in its folder, written on entry and
    then every ``interval_s`` by a daemon thread (so it keeps beating through evaluations and long updates, when the
    training loop calls nothing), atomically (a reader never sees half a file), and removed on exit. ``update`` only
    records the timesteps done. A failed write is skipped: a heartbeat must never stop the run it reports on."""

    def __init__(self, out: Path, total_timesteps: int, interval_s: float = PROGRESS_INTERVAL_S) -> None:
        if total_timesteps <= 0:
            raise ValueError(f"total_timesteps must be positive, got {total_timesteps}")
        if not interval_s > 0:
            raise ValueError(f"interval_s must be positive, got {interval_s}")
        self.path = Path(out) / PROGRESS_FILE
        self.total = int(total_timesteps)
        self.interval_s = float(interval_s)
        self.timesteps = 0
        self.start = time.monotonic()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def update(self, timesteps: int) -> None:
        self.timesteps = int(timesteps)

    def __enter__(self) -> Progress:
        self.start = time.monotonic()
        self.write()
        self._thread = threading.Thread(target=self._beat, name="progress-heartbeat", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        with contextlib.suppress(OSError):
            self.path.unlink(missing_ok=True)

    def _beat(self) -> None:
        while not self._stop.wait(self.interval_s):
            self.write()

    def write(self) -> None:
        from benchmarks._machine import utc_now

        elapsed = time.monotonic() - self.start
        timesteps = self.timesteps
        done = min(timesteps, self.total)
        payload = {"timesteps": timesteps, "total_timesteps": self.total, "fraction": done / self.total,
                   "elapsed_s": elapsed, "eta_s": elapsed / done * (self.total - done) if done > 0 else None,
                   "updated_at": utc_now(), "updated_unix": time.time(),
                   "host": socket.gethostname(), "pid": os.getpid()}
        with contextlib.suppress(OSError):
            write_json_atomic(self.path, payload)


def _process_alive(pid: int) -> bool:
    if pid <= 0:  # os.kill(0 or -1, 0) would signal a whole group and succeed
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, owned by someone else
        return True
    return True


def run_state(task: dict[str, Any]) -> tuple[str, str]:
    """``(state, detail)`` of a planned run for ``--list``: ``done``; ``running`` (a fresh heartbeat, see the module
    notes; a retry of a failed run included) or ``stopped`` (a heartbeat whose writer is gone); ``failed``; ``stale``
    (a result of other settings); ``todo`` (``redo`` for a finished pretraining run its retraining run needs again,
    :func:`mark_pretraining_redo`)."""
    out = Path(task["dir"])
    if is_done(task):
        if task.get("redo_for_retrain"):
            return "redo", "(its model.zip or DSA learner is gone; the retraining run needs them: it reruns, same seed)"
        return "done", ""
    try:
        progress = json.loads((out / PROGRESS_FILE).read_text())
    except (OSError, json.JSONDecodeError):
        progress = None
    if progress is not None:
        try:
            age = time.time() - float(progress["updated_unix"])
            alive = age < HEARTBEAT_STALE_S and (progress["host"] != socket.gethostname()
                                                 or _process_alive(int(progress["pid"])))
            eta = progress["eta_s"]
            detail = (f"{math.floor(100 * float(progress['fraction']))}% ({progress['timesteps']}/"
                      f"{progress['total_timesteps']} steps, {float(progress['elapsed_s']) / 60:.0f} min in"
                      + (f", training ETA {max(float(eta) - age, 0.0) / 60:.0f} min" if alive and eta is not None
                         else "")
                      + f", updated {progress['updated_at']} on {progress['host']})")
        except (KeyError, TypeError, ValueError):
            return "stopped", f"(unreadable {PROGRESS_FILE})"
        return ("running" if alive else "stopped"), detail
    if (out / "error.txt").exists():
        return "failed", ""
    if (out / "result.json").exists():
        return "stale", ""
    return "todo", ""


# ====================================================================== runs: the users' run builder
def load_hyperparameters(yaml_name: str, action_type: str) -> dict[str, Any]:
    """The packaged YAML's entry for the action type's env id (merge keys resolved)."""
    import yaml

    with open(HYPERPARAMS_DIR / f"{yaml_name}.yml") as handle:
        table = yaml.safe_load(handle)
    env_id = ENV_IDS[action_type]
    if env_id not in table:
        raise ValueError(f"{yaml_name}.yml has no entry for {env_id} ({action_type} actions)")
    return dict(table[env_id])


def contestant_spec(contestant: str, action_type: str, profile: Profile, seed: int = 0,
                    config: dict[str, Any] | None = None, timesteps: int | None = None) -> Any:
    """The :class:`~sb3_erppo.zoo.run.RunSpec` of a learner: its packaged YAML, with the contestant's variant and the
    profile's budget overrides applied as ``-params`` would apply them, on the simulator config ``config``."""
    from sb3_erppo.zoo.run import RunSpec

    spec = CONTESTANTS[contestant]
    overrides: dict[str, Any] = dict(spec["overrides"])
    if spec["algo"] in OFF_POLICY:
        overrides.update(profile.off_policy_overrides)
        budget = profile.off_policy_timesteps
    else:
        budget = profile.ppo_timesteps
    if profile.n_envs is not None:
        overrides["n_envs"] = profile.n_envs
    if spec.get("dsa"):
        overrides["dsa"] = {**(load_hyperparameters(spec["yaml"], action_type).get("dsa") or {}), **profile.dsa_overrides}
    else:
        overrides["dsa"] = None
    return RunSpec.from_config(spec["algo"], ENV_IDS[action_type], config=HYPERPARAMS_DIR / f"{spec['yaml']}.yml",
                               overrides=overrides, env_kwargs=config or env_config(profile, action_type), seed=seed,
                               n_timesteps=timesteps or budget)


def effective_hyperparameters(contestant: str, action_type: str, profile: Profile, timesteps: int | None = None
                              ) -> dict[str, Any]:
    """The hyperparameters a learner trains with, as a YAML entry writes them (recorded in ``result.json``)."""
    spec = contestant_spec(contestant, action_type, profile, timesteps=timesteps)
    hp = {**spec.hyperparams, "n_envs": spec.n_envs, "n_timesteps": spec.n_timesteps}
    if spec.dsa is not None:
        hp["dsa"] = spec.dsa.to_dict()
    return hp


# ====================================================================== environments
def env_config(profile: Profile, action_type: str, ocean: dict[str, Any] | None = None) -> dict[str, Any]:
    return {"preset": profile.preset, "action_type": action_type, **profile.env_config, **(ocean or {})}


def make_env(config: dict[str, Any], n_envs: int, seed: int) -> Any:
    """The bare simulator of a reference or of QMIX (the learners' stacks come from their run spec)."""
    from sb3_erppo.zoo.run import maritime_vec_env

    return maritime_vec_env(ENV_IDS[config["action_type"]], n_envs, seed, config)


def fit_dsa_learner(profile: Profile, path: Path) -> Any:
    """Survey + fit once per profile with the ERPPO run spec's DSA settings (shared by all ERPPO runs, which then keep
    retraining their own copy)."""
    from sb3_erppo.dsa import DSALearner

    if path.exists():
        return DSALearner.load(path)
    spec = contestant_spec("erppo", "continuous", profile)
    learner = spec.dsa.make_learner(spec.survey_config())
    learner.save(path)  # atomic
    return learner


# ====================================================================== one run
#: ERPPO's own metrics, recorded per update in ``result.json`` (what explains whether the term acted)
ER_METRICS = ("train/er_l1_fraction", "train/ambiguity_threshold", "train/ambiguity_unknown_fraction",
              "train/ambiguity_mean", "train/er_loss", "train/entropy_change", "train/er_coef")


class CurveCallback:
    """Evaluates the model every ``every`` timesteps on a fixed episode list (``episodes``, an
    :class:`~sb3_erppo.evaluation.EpisodeList`: the same episodes at every point); rows go to ``curve.csv``. Before each
    evaluation the eval env's VecNormalize (if any) gets the training env's statistics (SB3's
    ``sync_envs_normalization``, as ``EvalCallback`` does)."""

    @staticmethod
    def make(every: int, eval_env: Any, episodes: Any, rows: list[dict[str, Any]], start: float,
             progress: Progress | None = None, updates: list[dict[str, float]] | None = None) -> Any:
        from stable_baselines3.common.callbacks import BaseCallback
        from stable_baselines3.common.vec_env import sync_envs_normalization

        from sb3_erppo.evaluation import evaluate_episodes, model_policy, summarize

        class _Curve(BaseCallback):
            def __init__(self) -> None:
                super().__init__()
                self.next_eval = every

            def _on_rollout_start(self) -> None:
                # the previous update's train/* values are still in the logger (SB3 dumps before train())
                values = self.model.logger.name_to_value
                if updates is not None and any(k in values for k in ER_METRICS):
                    updates.append({"timesteps": self.num_timesteps,
                                    **{k.split("/", 1)[1]: float(values[k]) for k in ER_METRICS if k in values}})

            def _on_step(self) -> bool:
                if self.num_timesteps >= self.next_eval:
                    while self.next_eval <= self.num_timesteps:  # one point, also after a jump (a kickstart's steps)
                        self.next_eval += every
                    sync_envs_normalization(self.training_env, eval_env)  # the statistics so far, as EvalCallback
                    summary = summarize(evaluate_episodes(model_policy(self.model), eval_env, episodes))
                    rows.append({"timesteps": self.num_timesteps, "wall_s": time.perf_counter() - start, **summary})
                if progress is not None:
                    progress.update(self.num_timesteps)
                return True

        return _Curve()


def build_learner_run(task: dict[str, Any], out: Path) -> Any:
    """A learner's run, built by the run builder of ``python -m sb3_erppo.train`` (:func:`sb3_erppo.zoo.run.build_run`)
    from its contestant spec; the DSA learner is the profile's shared one (or, for a retraining run, the one its
    pretraining run kept retraining)."""
    from sb3_erppo.zoo.run import build_run

    profile = PROFILES[task["profile"]]
    config = env_config(profile, task["action_type"], task.get("ocean"))
    spec = contestant_spec(task["contestant"], task["action_type"], profile, int(task["seed"]), config, task.get("timesteps"))
    learner = None
    if spec.dsa is not None:
        from sb3_erppo.dsa import DSALearner

        pretrained = Path(task["load_from"]).parent / "dsa_learner.pt" if task.get("load_from") else None
        if pretrained is not None and not pretrained.exists():  # never the shared learner in its place, silently
            raise FileNotFoundError(f"{pretrained}: the pretraining run's DSA learner is missing (it is not committed; "
                                    "the retraining chain reruns its pretraining run when it is gone)")
        learner = DSALearner.load(pretrained if pretrained is not None else task["dsa_learner"])
    return build_run(spec, save_path=out, learner=learner, device="cpu", monitor=False, load_model=task.get("load_from"))


def run_one(task: dict[str, Any]) -> dict[str, Any]:
    """Train (or play) one contestant for one seed and write its folder. Never raises: failures go to error.txt."""
    import torch

    # one thread per task by default (Ray gives each task one CPU); --torch-threads 2 with --max-concurrent 1 lets a
    # lone task use both cores of a 2-core machine (the map CNN trains faster on two)
    torch.set_num_threads(int(task.get("torch_threads", 1)))
    # Ray starts its workers at niceness 15; on a shared machine that starves the runs and the measured wall times
    # say more about the neighbours than about the benchmark. Run at normal priority where allowed.
    try:
        if os.getpriority(os.PRIO_PROCESS, 0) > 0:
            os.setpriority(os.PRIO_PROCESS, 0, 0)
    except (OSError, AttributeError):
        pass
    out = Path(task["dir"])
    # one writer per run folder: a process sharing the results folder may be running or have finished this task
    with _locked(out / "run", wait=False) as held:
        if not held:
            return {"dir": _relative(out), "status": "busy", "wall_s": 0.0,
                    "error": "another process is running this task in the same folder"}
        if is_done(task) and not task.get("redo_for_retrain"):
            return {"dir": _relative(out), "status": "skipped", "wall_s": 0.0}
        try:
            return _run_claimed(task, out)
        finally:  # a run's model, callbacks and buffers hold reference cycles: free them before the next run
            gc.collect()


def _run_claimed(task: dict[str, Any], out: Path) -> dict[str, Any]:
    from benchmarks._machine import git_commit

    commit = git_commit()  # the code this run imports (a killed session's runs.json entry is lost)
    start = time.perf_counter()
    with contextlib.suppress(OSError):  # a killed run's heartbeat: this run writes its own once it trains
        (out / PROGRESS_FILE).unlink(missing_ok=True)
    try:
        result = _run(task, out, start)
        result["wall_s"] = time.perf_counter() - start
        result["fingerprint"] = fingerprint(task)
        result["niceness"] = os.getpriority(os.PRIO_PROCESS, 0) if hasattr(os, "getpriority") else None
        result["git_commit"] = commit
        result["host"] = socket.gethostname()
        result["ray_node_id"] = _ray_node_id()
        write_json_atomic(out / "result.json", result)
        (out / "error.txt").unlink(missing_ok=True)
        return {"dir": _relative(out), "status": "ok", "wall_s": result["wall_s"]}
    except Exception as exc:  # a failed run is reported, the others go on
        (out / "result.json").unlink(missing_ok=True)  # never leave a stale result next to the error
        (out / "error.txt").write_text(f"{type(exc).__name__}: {exc}\n\n{traceback.format_exc()}")
        return {"dir": _relative(out), "status": "failed", "error": f"{type(exc).__name__}: {exc}",
                "wall_s": time.perf_counter() - start}
    finally:  # the run is over: its result or its error says how it ended
        with contextlib.suppress(OSError):
            (out / PROGRESS_FILE).unlink(missing_ok=True)


def _ray_node_id() -> str | None:
    """The Ray node this process runs on (a worker of the benchmark's cluster), else None."""
    try:
        import ray

        return ray.get_runtime_context().get_node_id() if ray.is_initialized() else None
    except Exception:  # Ray missing or not a worker: the run still counts
        return None


def _run(task: dict[str, Any], out: Path, start: float) -> dict[str, Any]:
    from sb3_erppo.evaluation import EpisodeList, evaluate_episodes, reference_policy, stream_seed, summarize

    profile = PROFILES[task["profile"]]
    contestant, action_type, seed = task["contestant"], task["action_type"], int(task["seed"])
    spec = CONTESTANTS[contestant]
    config = env_config(profile, action_type, task.get("ocean"))
    if task.get("preset"):  # the references-only check on another preset
        config["preset"] = task["preset"]
    episode_list = EpisodeList.for_seed(seed, profile.eval_episodes)
    base = {"profile": profile.name, "contestant": contestant, "action_type": action_type, "seed": seed,
            "scenario": task.get("scenario", "main"), "env_config": config,
            "episode_list": episode_list.to_dict(), "curve_episode_list": episode_list.head(
                min(profile.curve_episodes, profile.eval_episodes)).to_dict(),
            "train_seed": stream_seed(seed, "train", 0), "eval_episodes": profile.eval_episodes}
    if spec["algo"] == "qmix":
        return {**base, **_run_qmix(task, profile, config, seed, start, out)}
    if spec["algo"] == "reference":
        venv = make_env(config, profile.eval_envs, episode_list.base_seed)
        policy = reference_policy(contestant, venv, seed=seed)
        episodes = evaluate_episodes(policy, venv, episode_list)
        extra: dict[str, Any] = {}
        if contestant == "lawnmower":
            from sb3_erppo.search.policies import lawnmower_altitude, vec_env_config

            extra["altitude_m"] = policy.altitude
            derivation = lawnmower_altitude(vec_env_config(venv))
            extra["altitude_derivation"] = {k: np.asarray(v).tolist() for k, v in derivation.items() if k != "altitude"}
        if contestant == "datum":
            extra["altitude_m"] = policy.altitude
        if contestant == "oracle":
            extra["altitudes_m"] = policy.altitudes
        if task.get("reward_check"):
            detection_config = {**config, "reward": "detections"}
            venv2 = make_env(detection_config, profile.eval_envs, episode_list.base_seed)
            extra["detection_reward"] = summarize(evaluate_episodes(reference_policy(contestant, venv2, seed=seed),
                                                                    venv2, episode_list))
        return {**base, "kind": "reference", "timesteps": 0, "episodes": episodes,
                "summary": summarize(episodes), **extra}

    # --- a learner
    hp = effective_hyperparameters(contestant, action_type, profile, task.get("timesteps"))
    run = build_learner_run(task, out)
    # training copies on the seed's own stream (disjoint from every other seed's and from the evaluation episodes);
    # the model was seeded with ``seed`` (SB3 seeds the env too), this applies at learn()'s first reset
    run.env.seed(stream_seed(seed, "train", 0))
    model, eval_env = run.model, run.make_eval_env(profile.eval_envs)
    curve_list = EpisodeList.from_dict(base["curve_episode_list"])
    rows: list[dict[str, Any]] = []
    from sb3_erppo.evaluation import model_policy

    if task.get("load_from"):  # zero-shot score of the pretrained policy in the new ocean: the curve's first point
        rows.append({"timesteps": 0, "wall_s": time.perf_counter() - start,
                     **summarize(evaluate_episodes(model_policy(model), eval_env, curve_list))})
    every = max(int(hp["n_timesteps"]) // profile.curve_points, 1)
    progress = Progress(out, int(hp["n_timesteps"]))
    updates: list[dict[str, float]] = []
    callbacks = [CurveCallback.make(every, eval_env, curve_list, rows, start, progress, updates),
                 *run.callbacks]
    from stable_baselines3.common.callbacks import CallbackList

    train_start = time.perf_counter()
    with progress:
        model.learn(total_timesteps=int(hp["n_timesteps"]), callback=CallbackList(callbacks), reset_num_timesteps=True)
    train_s = time.perf_counter() - train_start
    ambiguity: list[np.ndarray] = []

    def record_ambiguity(_venv: Any, obs: Any, _actions: Any, _infos: Any, episode: np.ndarray) -> None:
        if isinstance(obs, dict) and "ambiguity" in obs:  # the rows of the scored episodes only
            ambiguity.append(np.asarray(obs["ambiguity"])[episode >= 0, 0])

    from stable_baselines3.common.vec_env import sync_envs_normalization

    sync_envs_normalization(model.get_env(), eval_env)  # the final training statistics (frozen in eval_env)
    episodes = evaluate_episodes(model_policy(model), eval_env, episode_list, on_step=record_ambiguity)
    ambiguity_stats = None
    if ambiguity:  # how often the ER term's gate could open (M̂ >= σ) on the evaluation episodes
        values = np.concatenate(ambiguity)
        known = values[values >= 0]  # UNKNOWN_AMBIGUITY (-1) is masked out of the term
        # σ in force: the last update's (a quantile spec is computed per rollout), else the model's number
        threshold = updates[-1].get("ambiguity_threshold") if updates else getattr(model, "ambiguity_threshold", None)
        threshold = float(threshold) if isinstance(threshold, (int, float)) else float("nan")
        ambiguity_stats = {
            "mean": float(known.mean()) if len(known) else float("nan"),
            "max": float(known.max()) if len(known) else float("nan"),
            "quantiles": {f"q{q:g}": float(np.quantile(known, q)) for q in (0.1, 0.5, 0.9)} if len(known) else None,
            "unknown_fraction": float(np.mean(values < 0)), "threshold": threshold,
            "fraction_at_or_above_threshold": float(np.mean(known >= threshold)) if len(known) else float("nan"),
        }
    er_metrics = None
    if updates:
        er_metrics = {"per_update": updates,
                      "mean": {k: float(np.nanmean([u[k] for u in updates if k in u]))
                               for k in {key for u in updates for key in u} if k != "timesteps"}}
    # the policy as it acts in training (sampled actions, the model's seeded generator) on the same episodes: how
    # much of the score the deterministic mean loses or gains (recorded beside it; the deterministic one is scored)
    stochastic = summarize(evaluate_episodes(model_policy(model, deterministic=False), eval_env, episode_list))
    if task.get("save_model"):
        model.save(out / "model.zip")
    with open(out / "curve.csv", "w", newline="") as handle:
        if rows:
            writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
    return {**base, "kind": "learner", "timesteps": int(model.num_timesteps), "train_s": train_s,
            "hyperparameters": hp, "episodes": episodes, "summary": summarize(episodes), "summary_stochastic": stochastic,
            "load_from": _relative(task.get("load_from")), "ambiguity_on_evaluation": ambiguity_stats,
            "er_metrics": er_metrics, "kickstart": _kickstart_record(run.callbacks)}


def _kickstart_record(callbacks: list[Any]) -> dict[str, Any] | None:
    """What a run's kickstart did (sb3_erppo.kickstart): its settings, its rounds and its anchor; None without one."""
    from sb3_erppo.kickstart import KickstartCallback

    kick = next((c for c in callbacks if isinstance(c, KickstartCallback)), None)
    if kick is None:
        return None
    teacher = kick.teacher if isinstance(kick.teacher, str) else getattr(kick.teacher, "__name__", repr(kick.teacher))
    return {"teacher": teacher, "steps": kick.steps, "rounds": kick.history, "anchor": kick.anchor_history}


def _run_qmix(task: dict[str, Any], profile: Profile, config: dict[str, Any], seed: int, start: float, out: Path
              ) -> dict[str, Any]:
    """QMIX (Rashid et al. 2018) with TorchRL's modules (MultiAgentMLP, QValueModule, QMixer, QMixerLoss, SoftUpdate,
    replay buffer) on the same batched maritime VecEnv as every other contestant (one env copy = one team).

    There is no qmix.yml: the replay, exploration, optimizer and network settings are ddqn.yml's (the other
    value-based contestant) with the profile's off-policy overrides; QMIX-specific: mixer embedding 32, soft target
    update tau 0.005, the team reward (UAV 0's, identical for all with the team reward) as the global reward, the
    global state as the mixer's input.
    """
    try:
        import torchrl  # noqa: F401
    except ImportError:
        raise RuntimeError(qmix_unavailable_reason()) from None
    import torch
    from tensordict import TensorDict
    from tensordict.nn import TensorDictModule, TensorDictSequential
    from torch import nn
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
    from torchrl.modules import QValueModule
    from torchrl.modules.models.multiagent import MultiAgentMLP, QMixer
    from torchrl.objectives import SoftUpdate, ValueEstimators
    from torchrl.objectives.multiagent.qmixer import QMixerLoss

    from sb3_erppo.evaluation import EpisodeList, evaluate_episodes, stream_seed, summarize

    episode_list = EpisodeList.for_seed(seed, profile.eval_episodes)
    curve_list = episode_list.head(min(profile.curve_episodes, profile.eval_episodes))
    hp = load_hyperparameters("ddqn", "discrete")
    hp.update(profile.off_policy_overrides)
    hp["n_timesteps"] = int(task.get("timesteps") or profile.off_policy_timesteps)
    hp.update({"mixing_embed_dim": 32, "tau": 0.005})
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    n_envs = int(hp["n_envs"] if profile.n_envs is None else profile.n_envs)
    venv = make_env(config, n_envs, stream_seed(seed, "train", 0))
    eval_env = make_env(config, profile.eval_envs, episode_list.base_seed)
    n_u = venv.get_attr("config", [0])[0].n_uavs
    obs_dim = venv.observation_space["obs"].shape[0]
    state_dim = venv.observation_space["state"].shape[0]
    n_actions = int(venv.action_space.n)
    hidden = contestant_spec("ddqn", "discrete", profile).model_kwargs().get("policy_kwargs", {}).get("net_arch", [128, 128])

    net = MultiAgentMLP(n_agent_inputs=obs_dim, n_agent_outputs=n_actions, n_agents=n_u, centralised=False,
                        share_params=True, device="cpu", depth=len(hidden), num_cells=hidden[0], activation_class=nn.ReLU)
    qnet = TensorDictSequential(
        TensorDictModule(net, in_keys=[("agents", "observation")], out_keys=[("agents", "action_value")]),
        QValueModule(action_space="categorical", action_value_key=("agents", "action_value"),
                     out_keys=[("agents", "action"), ("agents", "action_value"), ("agents", "chosen_action_value")]),
    )
    mixer = TensorDictModule(QMixer(state_shape=(state_dim,), mixing_embed_dim=hp["mixing_embed_dim"], n_agents=n_u,
                                    device="cpu"),
                             in_keys=[("agents", "chosen_action_value"), "state"], out_keys=["chosen_action_value"])
    loss_module = QMixerLoss(qnet, mixer, action_space="categorical", delay_value=True)
    loss_module.set_keys(action_value=("agents", "action_value"), local_value=("agents", "chosen_action_value"),
                         global_value="chosen_action_value", action=("agents", "action"))
    loss_module.make_value_estimator(ValueEstimators.TD0, gamma=float(hp["gamma"]))
    target_updater = SoftUpdate(loss_module, tau=hp["tau"])
    optimizer = torch.optim.Adam(loss_module.parameters(), lr=float(hp["learning_rate"]))
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(int(hp["buffer_size"])), batch_size=int(hp["batch_size"]))

    def team_td(obs: dict[str, np.ndarray]) -> TensorDict:
        b = obs["obs"].shape[0] // n_u
        return TensorDict({("agents", "observation"): torch.as_tensor(obs["obs"]).reshape(b, n_u, obs_dim),
                           "state": torch.as_tensor(obs["state"][::n_u]).reshape(b, state_dim)}, batch_size=[b])

    def greedy(obs: dict[str, np.ndarray]) -> np.ndarray:
        with torch.no_grad():
            return qnet(team_td(obs))["agents", "action"].reshape(-1).numpy()

    rows: list[dict[str, Any]] = []
    every = max(hp["n_timesteps"] // profile.curve_points, 1)
    next_eval, timesteps, losses = every, 0, []
    exploration_steps = max(float(hp["exploration_fraction"]) * hp["n_timesteps"], 1.0)
    final_eps = float(hp["exploration_final_eps"])
    with Progress(out, int(hp["n_timesteps"])) as progress:
        obs = venv.reset()
        while timesteps < hp["n_timesteps"]:
            eps = max(final_eps, 1.0 - (1.0 - final_eps) * timesteps / exploration_steps)
            actions = greedy(obs)
            explore = rng.random(actions.shape) < eps
            actions = np.where(explore, rng.integers(0, n_actions, actions.shape), actions)
            next_obs, rewards, dones, infos = venv.step(actions)
            timesteps += venv.num_envs
            progress.update(timesteps)
            true_next = {k: np.array(v, copy=True) for k, v in next_obs.items()}
            truncated = np.zeros(venv.num_envs, dtype=bool)
            for i in np.flatnonzero(dones):
                for k in true_next:
                    true_next[k][i] = infos[i]["terminal_observation"][k]
                truncated[i] = bool(infos[i].get("TimeLimit.truncated", False))
            b = venv.num_envs // n_u
            done_team = torch.as_tensor(dones.reshape(b, n_u)[:, :1])
            terminated_team = torch.as_tensor((dones & ~truncated).reshape(b, n_u)[:, :1])
            td = team_td(obs)
            td["agents", "action"] = torch.as_tensor(actions.reshape(b, n_u))
            nxt = team_td(true_next)
            nxt["reward"] = torch.as_tensor(rewards.reshape(b, n_u)[:, :1], dtype=torch.float32)
            nxt["done"], nxt["terminated"] = done_team, terminated_team
            td["next"] = nxt
            buffer.extend(td)
            obs = next_obs
            if timesteps >= int(hp["learning_starts"]) and (timesteps // venv.num_envs) % int(hp["train_freq"]) == 0:
                for _ in range(int(hp["gradient_steps"])):
                    loss = loss_module(buffer.sample())["loss"]
                    optimizer.zero_grad()
                    loss.backward()
                    torch.nn.utils.clip_grad_norm_(loss_module.parameters(), 10.0)
                    optimizer.step()
                    target_updater.step()
                    losses.append(float(loss.detach()))
            if timesteps >= next_eval:
                next_eval += every
                rows.append({"timesteps": timesteps, "wall_s": time.perf_counter() - start,
                             **summarize(evaluate_episodes(greedy, eval_env, curve_list))})
    episodes = evaluate_episodes(greedy, eval_env, episode_list)
    with open(out / "curve.csv", "w", newline="") as handle:
        if rows:
            writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
    import torchrl as _torchrl

    return {"kind": "learner", "timesteps": timesteps, "train_s": time.perf_counter() - start,
            "hyperparameters": {**hp, "implementation": f"TorchRL {_torchrl.__version__} modules, own collection loop"},
            "episodes": episodes, "summary": summarize(episodes),
            "final_loss": float(np.mean(losses[-100:])) if losses else None}


def qmix_unavailable_reason() -> str:
    """Why QMIX cannot run here (checked at run time, so a machine that has it gets a real attempt)."""
    try:
        import benchmarl  # noqa: F401
    except ImportError:
        benchmarl_reason = ("BenchMARL is not installed: `pip install --dry-run benchmarl` (1.5.2) resolves "
                            "torchrl<0.12 -> torch 2.14.1 plus the CUDA 13 wheels, i.e. it would replace the "
                            "pinned CPU torch 2.13.0")
    else:
        benchmarl_reason = "BenchMARL is installed but the QMIX adapter for maritime_env is not written yet"
    return ("QMIX not run: " + benchmarl_reason + "; and TorchRL is not installed either (`pip install torchrl==0.14.1` "
            "keeps torch 2.13.0: tensordict 0.14.3 and small pure-Python deps only)")


# ====================================================================== the plan
def plan(profile: Profile, only: set[str] | None, reward_check: bool
         ) -> tuple[list[dict[str, Any]], list[list[dict[str, Any]]]]:
    """(independent tasks, chains of dependent tasks (pretrain -> retrain))."""
    tasks: list[dict[str, Any]] = []
    for action_type in profile.action_types:
        for contestant, spec in CONTESTANTS.items():
            if only and contestant not in only:
                continue
            if action_type not in spec.get("action_types", ("continuous", "discrete")):
                continue
            for seed in profile.seeds:
                tasks.append({"profile": profile.name, "contestant": contestant, "action_type": action_type,
                              "seed": seed, "scenario": "main", "reward_check": reward_check,
                              "dir": str(run_dir(profile.name, action_type, contestant, seed))})
    for preset in profile.reference_presets:
        for action_type in profile.action_types:
            for contestant in ("random", "lawnmower", "datum", "greedy", "oracle"):
                if only and contestant not in only:
                    continue
                for seed in profile.seeds:
                    tasks.append({"profile": profile.name, "contestant": contestant, "action_type": action_type,
                                  "seed": seed, "scenario": f"references_{preset}", "preset": preset,
                                  "dir": str(RESULTS_ROOT / profile.name / f"references_{preset}" / action_type
                                             / contestant / f"seed_{seed}")})
    # the main runs that pretrain the retraining scenario keep their model (save_model, part of their fingerprint)
    # whether or not this command runs the scenario: ``--no-retrain`` must not make finished runs look stale
    defined = PROFILES[profile.name].retrain if profile.name in PROFILES else profile.retrain
    if defined:
        for t in tasks:
            if t["contestant"] in defined["contestants"] and t["action_type"] == defined["action_type"] \
                    and t["scenario"] == "main":
                t["save_model"] = True
    chains: list[list[dict[str, Any]]] = []
    if profile.retrain:
        # the pretraining run of the retraining scenario is the contestant's main run (same ocean, same budget,
        # same seed: bit-identical), which keeps its model; the retraining run then starts from that checkpoint
        r = profile.retrain
        if r["pretrain_timesteps"] not in (None, profile.ppo_timesteps):
            raise ValueError("the retraining scenario pretrains with the main budget (pretrain_timesteps must equal "
                             f"ppo_timesteps={profile.ppo_timesteps}), got {r['pretrain_timesteps']}")
        for contestant in r["contestants"]:
            if only and contestant not in only:
                continue
            for seed in profile.seeds:
                main_dir = str(run_dir(profile.name, r["action_type"], contestant, seed))
                pre = next((t for t in tasks if t["dir"] == main_dir), None)
                if pre is None:
                    continue
                tasks.remove(pre)
                re = {"profile": profile.name, "contestant": contestant, "action_type": r["action_type"], "seed": seed,
                      "scenario": "retrain", "timesteps": r["retrain_timesteps"], "ocean": r["ocean"],
                      "load_from": str(Path(main_dir) / "model.zip"),
                      "dir": str(run_dir(profile.name, r["action_type"], contestant, seed, "retrain"))}
                chains.append([pre, re])
        # the references in the same unseen ocean, on the same episodes: what the retrained learners are measured by
        for contestant in r.get("references", ()):
            if only and contestant not in only:
                continue
            for seed in profile.seeds:
                tasks.append({"profile": profile.name, "contestant": contestant, "action_type": r["action_type"],
                              "seed": seed, "scenario": "retrain", "ocean": r["ocean"],
                              "dir": str(run_dir(profile.name, r["action_type"], contestant, seed, "retrain"))})
    return tasks, chains


def run_order(tasks: list[dict[str, Any]], chains: list[list[dict[str, Any]]]
              ) -> tuple[list[list[dict[str, Any]]], list[dict[str, Any]]]:
    """Submission order: longest first (the chains, then the learners, then the references), seed-major within each
    group, so that a profile stopped part-way has every contestant on its first seeds rather than all seeds of a few
    contestants (sorting is stable: contestants keep their table order within a seed)."""
    ordered_chains = sorted(chains, key=lambda c: c[0]["seed"])
    ordered = sorted(tasks, key=lambda t: (CONTESTANTS[t["contestant"]]["algo"] == "reference", t["seed"]))
    return ordered_chains, ordered


#: the length of one working session the cost estimate counts in [s]
SESSION_S = 180 * 60


def _measured_speeds(preset: str) -> dict[str, list[tuple[int, float]]]:
    """Per contestant, the (agent-steps, wall seconds) of every finished run in the results tree on ``preset``, in any
    profile and at any commit (a stale result still measures how fast its kind of run goes)."""
    speeds: dict[str, list[tuple[int, float]]] = {}
    for path in RESULTS_ROOT.rglob("seed_*/result.json"):  # main runs, references_<preset>/ and retrain/ alike
        try:
            result = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if (result.get("env_config") or {}).get("preset") != preset or not result.get("wall_s"):
            continue
        speeds.setdefault(result.get("contestant", path.parent.parent.name), []).append(
            (int(result.get("timesteps") or 0), float(result["wall_s"])))
    return speeds


def estimate_cost(tasks: list[dict[str, Any]], profile: Profile, concurrent: int) -> dict[str, Any]:
    """What the runs still to do will cost, from measured speeds (issue "benchmark v2", item 9): a learner's seconds
    per agent-step (its wall time, evaluations included, over its agent-steps) and a reference's wall time, each the
    median over the finished runs of the same contestant on the same preset (:func:`_measured_speeds`); a contestant
    never run there borrows the median of its algorithm family (PPO family, off-policy), else it is counted as
    unknown. Sessions are :data:`SESSION_S` long with ``concurrent`` runs at once. A rough estimate: the medians mix
    profiles and action types on the preset, a run's fixed costs (DSA survey, evaluations) are scaled with its
    agent-steps, and retraining chains are counted as independent runs."""
    by_preset: dict[str, dict[str, list[tuple[int, float]]]] = {}
    off_policy = (*OFF_POLICY, "qmix")
    family = {name: "ppo" if CONTESTANTS[name]["algo"] in ("erppo", "mappo", "ppo") else
              "off" if CONTESTANTS[name]["algo"] in off_policy else CONTESTANTS[name]["algo"] for name in CONTESTANTS}

    def per_step(rows: list[tuple[int, float]]) -> float | None:
        rates = [w / t for t, w in rows if t > 0]
        return float(np.median(rates)) if rates else None

    total, unknown, basis = 0.0, [], {}
    for task in tasks:
        name = task["contestant"]
        preset = task.get("preset") or profile.preset  # the references of another preset run on theirs
        if preset not in by_preset:
            by_preset[preset] = _measured_speeds(preset)
        speeds = by_preset[preset]
        rows = speeds.get(name, [])
        if CONTESTANTS[name]["algo"] == "reference":
            cost = float(np.median([w for _, w in rows])) if rows else None
            basis[name] = f"{len(rows)} run(s)"
        else:
            rate, source = per_step(rows), f"{len(rows)} run(s)"
            if rate is None:
                kin = [r for other, f in family.items() if f == family[name] and other != name for r in speeds.get(other, [])]
                rate, source = per_step(kin), f"{len(kin)} run(s) of its family"
            # the budget the run will train for (as run_one and _run_qmix set it)
            timesteps = int(task.get("timesteps") or (profile.off_policy_timesteps if CONTESTANTS[name]["algo"] in off_policy
                                                      else profile.ppo_timesteps))
            cost = None if rate is None else rate * timesteps
            basis[name] = source
        if cost is None:
            unknown.append(task["dir"])
        else:
            total += cost
    wall = total / max(concurrent, 1)
    return {"runs": len(tasks), "run_seconds": total, "concurrent": concurrent, "wall_s": wall,
            "sessions": wall / SESSION_S, "session_s": SESSION_S, "unknown_runs": len(unknown), "basis": basis}


def describe_cost(cost: dict[str, Any]) -> str:
    unknown = f", {cost['unknown_runs']} of unknown cost (never run on this preset)" if cost["unknown_runs"] else ""
    return (f"estimated cost of the {cost['runs']} run(s) to do: {cost['wall_s'] / 60:.0f} min with {cost['concurrent']} "
            f"at once, {cost['sessions']:.2f} session(s) of {cost['session_s'] // 60} min{unknown} (from measured speeds)")


def fingerprint(task: dict[str, Any]) -> str:
    """What a run's result depends on: the task and its profile's settings (not where the files go)."""
    import hashlib

    import maritime_env

    # where the files go and how many threads a run uses are not what it measures
    spec = {k: v for k, v in task.items()
            if k not in ("dir", "dsa_learner", "load_from", "torch_threads", "redo_for_retrain")}
    profile = PROFILES[task["profile"]]
    config = env_config(profile, task["action_type"], task.get("ocean"))
    if task.get("preset"):
        config["preset"] = task["preset"]
    kwargs = {k: v for k, v in config.items() if k not in ("preset", "backend", "infos")}
    simulator = maritime_env.make_config(config.get("preset", "paper"), **kwargs).to_dict()  # the preset as it is now
    # a config field added later is left out at the value that flies as before it existed, so adding one with such a
    # default redoes nothing
    simulator = {k: v for k, v in simulator.items() if not (k in NEUTRAL_FIELDS and v == NEUTRAL_FIELDS[k])}
    if not simulator.get("belief_map", True):  # no map (v0): what a map would model does not matter
        simulator.pop("map_objects", None)
    # the profile's settings a run depends on (not which other seeds, action types or presets the profile has); a
    # neutral field pinned in its env_config is the simulator's business, above
    settings = {k: v for k, v in vars(profile).items() if k not in PLAN_ONLY_FIELDS}
    settings["env_config"] = {k: v for k, v in settings["env_config"].items()
                              if not (k in NEUTRAL_FIELDS and v == NEUTRAL_FIELDS[k])}
    if task.get("scenario", "main") != "retrain" or CONTESTANTS[task["contestant"]]["algo"] == "reference":
        # what the retraining scenario does is not what a main or reference run measures (a main run that pretrains
        # it says so by its task's save_model; a reference in the retraining ocean has the ocean in its task), so
        # adding the scenario to a profile, or changing it, redoes none of those runs
        settings["retrain"] = None
    elif settings.get("retrain"):  # a retraining run: which references are scored beside it is not what it measures
        settings["retrain"] = {k: v for k, v in settings["retrain"].items() if k != "references"}
    payload = json.dumps({"task": spec, "profile": settings, "protocol": PROTOCOL, "simulator": simulator},
                         sort_keys=True, default=_json_default)
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


def pretraining_files_missing(task: dict[str, Any]) -> bool:
    """Whether a finished pretraining run lacks what its retraining run loads: ``model.zip`` and, for a contestant
    with a DSA learner, ``dsa_learner.pt`` (neither is committed, so a fresh clone or another machine lacks them)."""
    out = Path(task["dir"])
    return not (out / "model.zip").exists() or (bool(CONTESTANTS[task["contestant"]].get("dsa"))
                                                 and not (out / "dsa_learner.pt").exists())


def mark_pretraining_redo(chains: list[list[dict[str, Any]]], pending: Callable[[dict[str, Any]], bool]) -> int:
    """Flag (``redo_for_retrain``) each finished pretraining run whose retraining run is still ``pending`` but whose
    files it loads are gone (:func:`pretraining_files_missing`), so the chain reruns it first; returns how many.
    The rerun has the same task, seed and fingerprint, and replaces the run's result with its own (the same numbers
    where the run is deterministic on that machine and thread count)."""
    flagged = 0
    for pre, re in chains:
        if pending(re) and is_done(pre) and pretraining_files_missing(pre):
            pre["redo_for_retrain"] = True
            flagged += 1
    return flagged


def is_done(task: dict[str, Any]) -> bool:
    """A finished run of the same task and settings (a result from other settings is stale and is redone)."""
    path = Path(task["dir"]) / "result.json"
    if not path.exists():
        return False
    try:
        result = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return False
    return result.get("fingerprint") == fingerprint(task) and not hyperparameters_changed(task, result)


def hyperparameters_changed(task: dict[str, Any], result: dict[str, Any]) -> bool:
    """Whether a learner's result was trained with other hyperparameters than its packaged YAML gives now (checked for
    the profiles of :data:`HYPERPARAMETERS_CHECKED`; QMIX's are not a YAML's)."""
    if task["profile"] not in HYPERPARAMETERS_CHECKED or result.get("kind") != "learner":
        return False
    if CONTESTANTS[task["contestant"]]["algo"] == "qmix" or "hyperparameters" not in result:
        return False
    current = effective_hyperparameters(task["contestant"], task["action_type"], PROFILES[task["profile"]],
                                        task.get("timesteps"))
    return (json.dumps(current, sort_keys=True, default=_json_default)
            != json.dumps(result["hyperparameters"], sort_keys=True, default=_json_default))


def _select(parser: argparse.ArgumentParser, args: argparse.Namespace, profile: Profile, tasks: list[dict[str, Any]],
            chains: list[list[dict[str, Any]]]) -> tuple[list[dict[str, Any]], list[list[dict[str, Any]]]]:
    """The tasks and chains of ``--seeds`` and ``--action-types`` (a subset of the profile's; others are named)."""
    if args.seeds is not None:
        try:
            seeds = {int(x) for x in args.seeds.split(",")}
        except ValueError:
            parser.error(f"--seeds {args.seeds!r}: expected comma-separated integers from {list(profile.seeds)}")
        if not seeds <= set(profile.seeds):
            parser.error(f"--seeds {sorted(seeds - set(profile.seeds))} not in profile {profile.name!r}: "
                         f"allowed {list(profile.seeds)}")
        tasks = [t for t in tasks if t["seed"] in seeds]
        chains = [c for c in chains if c[0]["seed"] in seeds]
    if args.action_types is not None:
        action_types = set(args.action_types.split(","))
        if not action_types <= set(profile.action_types):
            parser.error(f"--action-types {sorted(action_types - set(profile.action_types))} not in profile "
                         f"{profile.name!r}: allowed {list(profile.action_types)}")
        tasks = [t for t in tasks if t["action_type"] in action_types]
        chains = [c for c in chains if c[0]["action_type"] in action_types]
    return tasks, chains


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--profile", default="quick", choices=sorted(PROFILES))
    parser.add_argument("--ray-address", default=None, help="Ray cluster address (default: a local Ray)")
    parser.add_argument("--max-concurrent", type=int, default=2, help="local Ray CPUs (one per task)")
    parser.add_argument("--torch-threads", type=int, default=1,
                        help="torch threads per task (default 1; 2 with --max-concurrent 1 on a 2-core machine)")
    parser.add_argument("--only", default=None, help="comma-separated contestants")
    parser.add_argument("--seeds", default=None,
                        help="comma-separated subset of the profile's seeds (to split a profile across processes or "
                             "machines; the runs' fingerprints do not change)")
    parser.add_argument("--action-types", default=None,
                        help="comma-separated subset of the profile's action types (continuous, discrete)")
    parser.add_argument("--no-retrain", action="store_true", help="skip the retraining scenario")
    parser.add_argument("--no-reward-check", action="store_true",
                        help="skip the references' second evaluation with the paper's detection reward")
    parser.add_argument("--list", action="store_true", help="print the runs and their state, run nothing")
    parser.add_argument("--retry-failed", action="store_true", help="redo runs that have an error.txt")
    parser.add_argument("--allow-dirty", action="store_true",
                        help="run from a tree with uncommitted changes outside benchmarks/results/ (recorded in "
                             "runs.json and in every result's git_commit as -dirty)")
    args = parser.parse_args(argv)

    profile = PROFILES[args.profile]
    if args.no_retrain:
        # a copy: the fingerprint of every run hashes the profile as defined, not as this command trimmed it
        profile = replace(profile, retrain=None)
    only = set(args.only.split(",")) if args.only else None
    unknown = (only or set()) - set(CONTESTANTS)
    if unknown:
        parser.error(f"unknown contestant(s) {sorted(unknown)}: allowed {sorted(CONTESTANTS)}")
    tasks, chains = _select(parser, args, profile, *plan(profile, only, not args.no_reward_check))

    def pending(t: dict[str, Any]) -> bool:
        if is_done(t) and not t.get("redo_for_retrain"):
            return False
        return args.retry_failed or not (Path(t["dir"]) / "error.txt").exists()

    mark_pretraining_redo(chains, pending)

    if args.list:
        for t in tasks + [t for c in chains for t in c]:
            state, detail = run_state(t)
            print(f"{state:7s} {detail + ' ' if detail else ''}{t['dir']}")
        # the estimate goes to stderr: stdout stays one run per line, for scripts
        print(describe_cost(estimate_cost([t for t in tasks + [t for c in chains for t in c] if pending(t)], profile,
                                          args.max_concurrent)), file=sys.stderr)
        return 0

    from benchmarks._machine import machine_info, utc_now

    from benchmarks._machine import git_commit

    commit = git_commit()
    if (commit.endswith("-dirty") or commit == "unknown") and not args.allow_dirty:
        parser.error(f"the tree has uncommitted changes outside benchmarks/results/ ({commit}): commit them, so every "
                     "result names the code that made it, or pass --allow-dirty (recorded)")
    profile_dir = RESULTS_ROOT / profile.name
    # the DSA learner, fitted once per profile and action-type-independent (the survey places cameras itself)
    dsa_path = profile_dir / "dsa_learner.pt"
    needs_dsa = any(CONTESTANTS[t["contestant"]].get("dsa") for t in tasks + [t for c in chains for t in c] if pending(t))
    wall = time.perf_counter()
    machine_at_start = machine_info()  # the code the tasks import is the tree at this moment
    if needs_dsa:
        with _locked(dsa_path):  # a process sharing the folder may be fitting it right now: fit it once
            if not dsa_path.exists():
                t0 = time.perf_counter()
                fit_dsa_learner(profile, dsa_path)
                print(f"DSA learner fitted in {time.perf_counter() - t0:.0f} s -> {dsa_path}", flush=True)
    if args.torch_threads < 1:
        raise SystemExit(f"--torch-threads={args.torch_threads}: allowed an integer >= 1")
    for t in tasks + [t for c in chains for t in c]:
        t["dsa_learner"] = str(dsa_path)
        t["torch_threads"] = args.torch_threads

    import ray

    if args.ray_address:
        host = args.ray_address.split("://")[-1].rsplit(":", 1)[0]
        if host in ("127.0.0.1", "localhost", "::1"):
            # a cluster bound to the loopback (nodes started with --node-ip-address=127.0.0.1): Ray would otherwise
            # replace the loopback address with the machine's outward IP, where no node listens
            from ray._private import ray_constants

            ray_constants.ENABLE_RAY_CLUSTER = False
        ray.init(address=args.ray_address)
    else:
        # address="local": always a fresh local instance, never a cluster some earlier process left registered
        ray.init(address="local", num_cpus=args.max_concurrent, include_dashboard=False, log_to_driver=False)
    # one worker process per run (max_calls=1): a run's memory (a kickstart anchor's labels hold ~3 GB at the sar
    # YAML) goes back to the machine when it ends, instead of piling up in a reused worker until Ray's OOM killer
    # stops a neighbour
    remote_run = ray.remote(num_cpus=1, max_calls=1)(run_one)

    @ray.remote(num_cpus=1, max_calls=1)
    def run_chain(chain: list[dict[str, Any]]) -> list[dict[str, Any]]:
        outcomes = []
        for t in chain:
            if is_done(t) and not t.get("redo_for_retrain"):
                outcomes.append({"dir": _relative(t["dir"]), "status": "skipped"})
                continue
            outcome = run_one(t)
            outcomes.append(outcome)
            if outcome["status"] not in ("ok", "skipped"):
                break  # the retraining run needs its pretraining run's model
        return outcomes

    todo_chains, todo = run_order([t for t in tasks if pending(t)], [c for c in chains if any(pending(t) for t in c)])
    print(f"profile {profile.name}: {len(todo)} runs + {len(todo_chains)} retraining chains to do "
          f"({sum(not pending(t) for t in tasks)} done or failed before)", flush=True)
    cost = estimate_cost(todo + [t for c in todo_chains for t in c if pending(t)], profile, args.max_concurrent)
    print(describe_cost(cost), flush=True)
    refs = [run_chain.remote(c) for c in todo_chains] + [remote_run.remote(t) for t in todo]
    outcomes: list[dict[str, Any]] = []
    # this session's entry in runs.json is written now and after every finished run, so a session that is killed
    # keeps its record (state "running", wall time up to its last finished run)
    # unique across machines sharing the folder (same second, same small pid in two containers)
    session = {"id": f"{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())}-{socket.gethostname()}-{os.getpid()}-"
                     f"{uuid.uuid4().hex[:8]}", "state": "running",
               "machine": machine_at_start, "wall_s": 0.0, "max_concurrent": args.max_concurrent,
               "ray_address": args.ray_address, "outcomes": outcomes, "finished_at": None,
               "git_commit": commit, "allow_dirty": bool(args.allow_dirty), "cost_estimate": cost}
    log = profile_dir / "runs.json"

    def save_session() -> None:
        append_session(log, {**session, "wall_s": time.perf_counter() - wall})

    save_session()
    while refs:
        ready, refs = ray.wait(refs, num_returns=1)
        got = ray.get(ready[0])
        for outcome in got if isinstance(got, list) else [got]:
            outcomes.append(outcome)
            print(f"[{time.perf_counter() - wall:7.0f} s] {outcome['status']:7s} {outcome['dir']} "
                  f"{outcome.get('error', '')}", flush=True)
        save_session()
    total = time.perf_counter() - wall
    session.update(state="finished", machine_at_end=machine_info(),
                   finished_at=utc_now())
    save_session()
    print(f"profile {profile.name}: {len(outcomes)} outcomes in {total:.0f} s", flush=True)
    ray.shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
