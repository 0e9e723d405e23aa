"""``python -m sb3_erppo.train``: rl_zoo3's ``train`` with ERPPO, MAPPO, Double DQN and the maritime simulator.

All of rl_zoo3's flags keep their meaning (``--algo``, ``--env``, ``-n``, ``--seed``, ``-f``, ``-tb``, ``--eval-freq``,
``--save-freq``, ``-optimize``, ``--env-kwargs``, ``-params``, ``-conf``, ...). Without ``-conf``, the hyperparameters
come from the YAML packaged with sb3-erppo for that algorithm (``sb3_erppo/hyperparams/<algo>.yml``), else rl_zoo3's.

Example::

    python -m sb3_erppo.train --algo erppo --env MaritimeSearch-v0 -n 200000 --seed 0 -f logs --save-freq 20000

``--resume RUN_DIR [-n TOTAL]`` continues a run from its last complete checkpoint (written with ``--save-freq``)
up to its budget or ``TOTAL`` steps, with the same step count, hyperparameters, schedules and DSA learner
(see :mod:`sb3_erppo.resume`).
"""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> None:
    args = list(sys.argv[1:] if argv is None else argv)
    if "--resume" in args:
        import argparse

        from sb3_erppo.zoo.resume import resume_training

        parser = argparse.ArgumentParser(prog="python -m sb3_erppo.train --resume")
        parser.add_argument("--resume", required=True, help="run folder with a checkpoint manifest")
        parser.add_argument("-n", "--n-timesteps", type=int, default=None, help="total budget (default: the run's)")
        parser.add_argument("--verbose", type=int, default=1)
        options = parser.parse_args(args)
        resume_training(options.resume, options.n_timesteps, verbose=options.verbose)
        return
    from sb3_erppo.zoo.exp_manager import install

    install()
    import rl_zoo3.train as zoo_train

    if argv is not None:
        sys.argv = [sys.argv[0], *argv]
    zoo_train.train()


if __name__ == "__main__":
    import sys

    from sb3_erppo.zoo.cli import run_command

    run_command("train", sys.argv[1:])
