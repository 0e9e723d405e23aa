"""``python -m sb3_erppo.demo``: the main job — a short ERPPO + DSA training on the paper preset, and its results.

A thin entry point: the command lives in :mod:`sb3_erppo.zoo.demo`.
"""

from sb3_erppo.zoo.demo import main

__all__ = ['main']

if __name__ == "__main__":
    import sys

    from sb3_erppo.zoo.cli import run_command

    run_command("demo", sys.argv[1:])
