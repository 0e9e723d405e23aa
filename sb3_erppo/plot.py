"""``python -m sb3_erppo.plot LOG_DIR ... -o curves.png``: learning curves, mean over seeds with a 95 % band.

A thin entry point: the command lives in :mod:`sb3_erppo.zoo.plot`.
"""

from sb3_erppo.zoo.plot import find_runs, load_curve, binned, curves, plot, main

__all__ = ['binned', 'curves', 'find_runs', 'load_curve', 'main', 'plot']

if __name__ == "__main__":
    import sys

    from sb3_erppo.zoo.cli import run_command

    run_command("plot", sys.argv[1:])
