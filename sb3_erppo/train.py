"""``python -m sb3_erppo.train``: rl_zoo3's ``train`` with ERPPO, MAPPO, Double DQN and the maritime simulator.

All of rl_zoo3's flags keep their meaning (``--algo``, ``--env``, ``-n``, ``--seed``, ``-f``, ``-tb``, ``--eval-freq``,
``--save-freq``, ``-optimize``, ``--env-kwargs``, ``-params``, ``-conf``, ...). Without ``-conf``, the hyperparameters
come from the YAML packaged with sb3-erppo for that algorithm (``sb3_erppo/hyperparams/<algo>.yml``), else rl_zoo3's.

Example::

    python -m sb3_erppo.train --algo erppo --env MaritimeSearch-v0 -n 200000 --seed 0 -f logs
"""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> None:
    from sb3_erppo.zoo import install

    install()
    import rl_zoo3.train as zoo_train

    if argv is not None:
        sys.argv = [sys.argv[0], *argv]
    zoo_train.train()


if __name__ == "__main__":
    main()
