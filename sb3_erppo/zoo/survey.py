"""``python -m sb3_erppo.survey``: survey the simulator's detections for the DSA learner and save the dataset.

Example::

    python -m sb3_erppo.survey -n 50000 --preset paper --detector analytic --seed 0 -o survey.npz
    python -m sb3_erppo.survey --mode grid --resolution 25 --preset paper -o grid.npz

``--set KEY=VALUE`` passes simulator config overrides (values parsed as YAML: ``--set n_uavs=3 fog_range=[0,0.1]``).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

import yaml


def parse_overrides(items: Sequence[str]) -> dict[str, Any]:
    overrides: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--set {item!r}: expected KEY=VALUE")
        parsed = yaml.safe_load(value)
        overrides[key] = tuple(parsed) if isinstance(parsed, list) else parsed
    return overrides


def build_parser() -> argparse.ArgumentParser:
    """The command's parser; its defaults are :func:`~sb3_erppo.dsa.survey`'s (those of a run's ``dsa:`` block,
    :class:`~sb3_erppo.zoo.run.DSASettings`)."""
    from sb3_erppo.dsa import survey
    from sb3_erppo.zoo.run import DSASettings, _default

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("-n", "--n-samples", type=int, default=DSASettings.survey_samples,
                        help="poses to survey (random mode; default %(default)s)")
    parser.add_argument("--preset", default=_default(survey, "preset"))
    parser.add_argument("--detector", choices=["analytic", "image", "onnx"], default=DSASettings.detector,
                        help="onnx: also --set detector_weights=PATH (and optionally detector_classes)")
    parser.add_argument("--mode", choices=["random", "grid"], default=_default(survey, "mode"))
    parser.add_argument("--resolution", type=float, default=_default(survey, "resolution"),
                        help="grid spacing in metres (grid mode; default %(default)s)")
    parser.add_argument("--seed", type=int, default=DSASettings.survey_seed)
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="simulator config overrides")
    parser.add_argument("-o", "--output", required=True, help="dataset file (.npz)")
    parser.add_argument("--no-progress", action="store_true")
    return parser


def main(argv: Sequence[str] | None = None) -> None:
    from sb3_erppo.dsa import survey

    args = build_parser().parse_args(argv)
    dataset = survey(
        n_samples=args.n_samples if args.mode == "random" else None,
        preset=args.preset,
        detector=args.detector,
        seed=args.seed,
        progress=not args.no_progress,
        mode=args.mode,
        resolution=args.resolution,
        **parse_overrides(args.set),
    )
    dataset.save(args.output)
    print(f"wrote {args.output}: {len(dataset)} records, ambiguous fraction {float(dataset.labels.mean()):.3f}")


if __name__ == "__main__":
    import sys

    from sb3_erppo.zoo.cli import run_command

    run_command("survey", sys.argv[1:])
