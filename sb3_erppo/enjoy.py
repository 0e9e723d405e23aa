"""``python -m sb3_erppo.enjoy``: run a trained agent on the maritime simulator, print the task metrics, record a video.

A thin entry point: the command lives in :mod:`sb3_erppo.zoo.enjoy`.
"""

from sb3_erppo.zoo.enjoy import find_run, load_run_config, build_env, write_video, format_table, load_model, main

__all__ = ['build_env', 'find_run', 'format_table', 'load_model', 'load_run_config', 'main', 'write_video']

if __name__ == "__main__":
    import sys

    from sb3_erppo.zoo.cli import run_command

    run_command("enjoy", sys.argv[1:])
