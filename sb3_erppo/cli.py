"""``sb3-erppo``: one console script for the workflow's commands.

    sb3-erppo train ...     rl_zoo3's train with ERPPO, MAPPO and the simulator (python -m sb3_erppo.train)
    sb3-erppo enjoy ...     run a trained agent, print task metrics, write a video (python -m sb3_erppo.enjoy)
    sb3-erppo plot ...      learning curves over seeds (python -m sb3_erppo.plot)
    sb3-erppo survey ...    survey detections for the DSA learner (python -m sb3_erppo.survey)
    sb3-erppo fit-dsa ...   fit the DSA learner on a survey (python -m sb3_erppo.fit_dsa)
"""

from __future__ import annotations

import importlib
import sys

COMMANDS = {
    "train": "sb3_erppo.train",
    "enjoy": "sb3_erppo.enjoy",
    "plot": "sb3_erppo.plot",
    "survey": "sb3_erppo.survey",
    "fit-dsa": "sb3_erppo.fit_dsa",
}


def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        sys.exit(0 if argv else 2)
    command, rest = argv[0], argv[1:]
    if command not in COMMANDS:
        print(f"sb3-erppo: unknown command {command!r}; choose one of {sorted(COMMANDS)}", file=sys.stderr)
        sys.exit(2)
    module = importlib.import_module(COMMANDS[command])
    sys.argv = [f"sb3-erppo {command}", *rest]
    module.main(rest)


if __name__ == "__main__":
    main()
