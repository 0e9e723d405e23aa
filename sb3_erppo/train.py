"""``python -m sb3_erppo.train``: rl_zoo3's ``train`` with ERPPO, MAPPO, Double DQN and the maritime simulator.

A thin entry point: the command lives in :mod:`sb3_erppo.zoo.train`.
"""

from sb3_erppo.zoo.train import main

__all__ = ['main']

if __name__ == "__main__":
    import sys

    from sb3_erppo.zoo.cli import run_command

    run_command("train", sys.argv[1:])
