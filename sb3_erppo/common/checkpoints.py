"""Crash-safe persistence: atomic file writes, checkpoints with a manifest, clear errors for bad files.

Every file is written with :func:`sb3_erppo.common.files.atomic_write`: to a temporary file in the destination folder,
flushed to disk (``fsync``) and renamed over the destination (``os.replace``, atomic on POSIX), so a process
killed at any moment leaves either the old file or the new one, never half a file. A checkpoint is a set of files
(model, VecNormalize statistics, DSA learner and its record buffer, the run's configuration); its manifest
``checkpoint_latest.json`` is written *last*, so the files it names are always complete. :func:`read_manifest`
reads it; :func:`sb3_erppo.resume.resume_training` continues a run from it.
"""

from __future__ import annotations

import json
import os
import pathlib
import pickle
import shutil
import zipfile
from typing import Any

from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from sb3_erppo.common.files import atomic_write, atomic_write_json

MANIFEST = "checkpoint_latest.json"
MANIFEST_VERSION = 1


def model_path_with_suffix(path: str | os.PathLike) -> pathlib.Path:
    """SB3's rule: a path without a suffix gets ``.zip``."""
    path = pathlib.Path(path)
    return path if path.suffix else pathlib.Path(f"{path}.zip")


def atomic_save_model(model: BaseAlgorithm, path: str | os.PathLike, **kwargs: Any) -> pathlib.Path:
    """``model.save`` through a temporary file (for any SB3 algorithm, ERPPO's own ``save`` does this already)."""
    final = model_path_with_suffix(path)

    # a file object: SB3 adds no suffix
    atomic_write(final, lambda handle: BaseAlgorithm.save(model, handle, **kwargs))
    return final


def check_model_file(path: str | os.PathLike) -> pathlib.Path:
    """A clear ``ValueError`` / ``FileNotFoundError`` naming the file when it is missing, truncated or not a model."""
    final = pathlib.Path(path)
    if not final.exists() and not final.suffix:
        final = pathlib.Path(f"{final}.zip")
    if not final.is_file():
        raise FileNotFoundError(f"model file {final} does not exist")
    if not zipfile.is_zipfile(final):
        size = final.stat().st_size
        raise ValueError(f"model file {final} is corrupt or truncated: it is not a zip archive (size {size} B)")
    try:
        with zipfile.ZipFile(final) as archive:
            names = set(archive.namelist())
            bad = archive.testzip()
    except (zipfile.BadZipFile, OSError, EOFError) as error:
        raise ValueError(f"model file {final} is corrupt or truncated: {error}") from error
    if bad is not None:
        raise ValueError(f"model file {final} is corrupt: member {bad!r} fails its CRC check")
    missing = {"data", "policy.pth"} - names
    if missing:
        raise ValueError(f"model file {final} is truncated or not a Stable-Baselines3 model: it lacks {sorted(missing)}")
    return final


def atomic_save_vecnormalize(venv: VecNormalize, path: str | os.PathLike) -> None:
    atomic_write(path, lambda handle: pickle.dump(venv, handle))


def load_vecnormalize(path: str | os.PathLike, venv: VecEnv) -> VecNormalize:
    """``VecNormalize.load`` with an error naming the file when it is truncated or not VecNormalize statistics."""
    try:
        return VecNormalize.load(os.fspath(path), venv)
    except FileNotFoundError:
        raise
    except (pickle.UnpicklingError, EOFError, AttributeError, ValueError, TypeError) as error:
        problem = f"{type(error).__name__}: {error}"
        raise ValueError(f"VecNormalize statistics {path} are corrupt or incompatible: {problem}") from error


class AtomicCheckpointCallback(BaseCallback):
    """Checkpoints that survive ``SIGKILL``: every ``save_freq`` calls (like SB3's ``CheckpointCallback``), write

    ``{name_prefix}_{T}_steps.zip`` (model), ``{name_prefix}_vecnormalize_{T}_steps.pkl`` (if the env is normalized),
    ``dsa_{T}_steps/`` (the DSA learner and its record buffer, if a :class:`~sb3_erppo.dsa.DSACallback` is
    given), ``run_config.json`` (``config``), each atomically, then the manifest ``checkpoint_latest.json``.

    :param save_freq: save every this many calls (one call = one VecEnv step)
    :param save_path: folder of the checkpoints
    :param name_prefix: file name prefix of the model checkpoints
    :param dsa_callback: the run's DSACallback, whose learner and buffer are saved with the model
    :param config: JSON-serializable configuration of the run (hyperparameters, env settings)
    :param keep_last: keep only this many model checkpoints (None: all)
    """

    def __init__(
        self,
        save_freq: int,
        save_path: str | os.PathLike,
        name_prefix: str = "rl_model",
        dsa_callback: Any = None,
        config: dict[str, Any] | None = None,
        keep_last: int | None = None,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        if not isinstance(save_freq, int) or save_freq < 1:
            raise ValueError(f"save_freq={save_freq!r} must be an integer >= 1")
        if keep_last is not None and keep_last < 1:
            raise ValueError(f"keep_last={keep_last!r} must be >= 1 or None")
        self.save_freq = save_freq
        self.save_path = os.fspath(save_path)
        self.name_prefix = name_prefix
        self.dsa_callback = dsa_callback
        self.config = dict(config or {})
        self.keep_last = keep_last
        self.saved: list[dict[str, Any]] = []

    def _init_callback(self) -> None:
        os.makedirs(self.save_path, exist_ok=True)

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq == 0:
            self.save_checkpoint()
        return True

    def save_checkpoint(self) -> dict[str, Any]:
        steps = self.num_timesteps
        files: dict[str, str] = {}
        model_file = os.path.join(self.save_path, f"{self.name_prefix}_{steps}_steps.zip")
        atomic_save_model(self.model, model_file)
        files["model"] = os.path.basename(model_file)
        vec_normalize = self.model.get_vec_normalize_env()
        if vec_normalize is not None:
            stats = os.path.join(self.save_path, f"{self.name_prefix}_vecnormalize_{steps}_steps.pkl")
            atomic_save_vecnormalize(vec_normalize, stats)
            files["vecnormalize"] = os.path.basename(stats)
        if self.dsa_callback is not None:
            folder = f"dsa_{steps}_steps"  # dsa_learner.pt + dsa_buffer.npz, each written atomically
            self.dsa_callback.save(os.path.join(self.save_path, folder))
            files["dsa"] = folder
        if self.config:
            atomic_write_json(os.path.join(self.save_path, "run_config.json"), self.config)
            files["config"] = "run_config.json"
        manifest = {"version": MANIFEST_VERSION, "num_timesteps": steps, "algo": type(self.model).__name__, "files": files}
        atomic_write_json(os.path.join(self.save_path, MANIFEST), manifest)
        self.saved.append(manifest)
        if self.verbose >= 1:
            print(f"Checkpoint at {steps} steps in {self.save_path}")
        self._prune()
        return manifest

    def _prune(self) -> None:
        if self.keep_last is None or len(self.saved) <= self.keep_last:
            return
        for old in self.saved[: -self.keep_last]:
            for name in old["files"].values():
                path = os.path.join(self.save_path, name)
                if name == "run_config.json" or not os.path.exists(path):
                    continue
                if os.path.isdir(path):
                    shutil.rmtree(path)
                else:
                    os.remove(path)
        self.saved = self.saved[-self.keep_last :]


def read_manifest(save_path: str | os.PathLike) -> dict[str, Any]:
    """The latest complete checkpoint of a folder; errors name the file and the problem."""
    path = os.path.join(os.fspath(save_path), MANIFEST)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"no checkpoint manifest {path}: the run saved no complete checkpoint there")
    try:
        with open(path) as handle:
            manifest = json.load(handle)
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ValueError(f"checkpoint manifest {path} is corrupt: {error}") from error
    if not isinstance(manifest, dict) or manifest.get("version") != MANIFEST_VERSION or "files" not in manifest:
        version = manifest.get("version") if isinstance(manifest, dict) else None
        raise ValueError(
            f"checkpoint manifest {path} has an incompatible format (version {version!r}, "
            f"this sb3-erppo reads version {MANIFEST_VERSION})"
        )
    return manifest


__all__ = [
    "MANIFEST",
    "AtomicCheckpointCallback",
    "atomic_save_model",
    "atomic_save_vecnormalize",
    "check_model_file",
    "load_vecnormalize",
    "read_manifest",
]
