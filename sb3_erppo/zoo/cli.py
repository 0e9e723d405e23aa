"""``sb3-erppo``: one console script for the workflow's commands.

    sb3-erppo train ...     rl_zoo3's train with ERPPO, MAPPO and the simulator (python -m sb3_erppo.train)
    sb3-erppo enjoy ...     run a trained agent, print task metrics, write a video (python -m sb3_erppo.enjoy)
    sb3-erppo plot ...      learning curves over seeds (python -m sb3_erppo.plot)
    sb3-erppo demo ...      a short ERPPO + DSA training and its pictures (python -m sb3_erppo.demo)
    sb3-erppo survey ...    survey detections for the DSA learner (python -m sb3_erppo.zoo.survey)
    sb3-erppo fit-dsa ...   fit the DSA learner on a survey (python -m sb3_erppo.zoo.fit_dsa)
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Sequence

COMMANDS = {
    "train": "sb3_erppo.zoo.train",
    "enjoy": "sb3_erppo.zoo.enjoy",
    "plot": "sb3_erppo.zoo.plot",
    "demo": "sb3_erppo.zoo.demo",
    "survey": "sb3_erppo.zoo.survey",
    "fit-dsa": "sb3_erppo.zoo.fit_dsa",
}


def run_command(command: str, argv: Sequence[str]) -> None:
    """Run one command's ``main(argv)``; a missing file or a bad value ends with its message and exit status 2
    instead of a traceback."""
    module = importlib.import_module(COMMANDS[command])
    sys.argv = [f"sb3-erppo {command}", *argv]
    try:
        module.main(list(argv))
    except (FileNotFoundError, ValueError) as error:
        print(f"sb3-erppo {command}: error: {error}", file=sys.stderr)
        sys.exit(2)


def main(argv: Sequence[str] | None = None) -> None:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help"):
        print(__doc__)
        sys.exit(0 if args else 2)
    command, rest = args[0], args[1:]
    if command not in COMMANDS:
        print(f"sb3-erppo: unknown command {command!r}; choose one of {sorted(COMMANDS)}", file=sys.stderr)
        sys.exit(2)
    run_command(command, rest)


if __name__ == "__main__":
    main()
