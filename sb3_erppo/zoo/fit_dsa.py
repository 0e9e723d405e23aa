"""``python -m sb3_erppo.fit_dsa``: fit the DSA learner on a survey dataset, save it, plot its map.

Example::

    python -m sb3_erppo.fit_dsa survey.npz -o dsa_learner.pt --epochs 20 --plot ambiguity_map.png
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence


def build_parser() -> argparse.ArgumentParser:
    """The command's parser; its defaults are :class:`~sb3_erppo.DSALearner`'s and :meth:`~sb3_erppo.DSALearner.fit`'s
    (those of a run's ``dsa:`` block, :class:`~sb3_erppo.zoo.run.DSASettings`)."""
    from sb3_erppo.dsa import DSALearner
    from sb3_erppo.zoo.run import DSASettings, _default

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("dataset", help="survey dataset (.npz) written by `sb3-erppo survey`")
    parser.add_argument("-o", "--output", required=True, help="learner file to write")
    parser.add_argument("--epochs", type=int, default=DSASettings.fit_epochs, help="default %(default)s")
    parser.add_argument("--batch-size", type=int, default=DSASettings.fit_batch_size, help="default %(default)s")
    parser.add_argument("--weight-decay", type=float, default=DSASettings.weight_decay,
                        help="the paper's lambda (default %(default)s)")
    parser.add_argument("--val-fraction", type=float, default=_default(DSALearner.fit, "val_fraction"))
    parser.add_argument("--hidden-sizes", type=int, nargs="+", default=list(DSASettings.hidden_sizes),
                        help="default %(default)s")
    parser.add_argument("--seed", type=int, default=_default(DSALearner.fit, "seed"))
    parser.add_argument("--plot", default=None, help="also write heat-map slices of the learned map (PNG)")
    parser.add_argument("--no-progress", action="store_true")
    return parser


def main(argv: Sequence[str] | None = None) -> None:
    from sb3_erppo.dsa import DetectionDataset, DSALearner

    args = build_parser().parse_args(argv)
    dataset = DetectionDataset.load(args.dataset)
    learner = DSALearner(hidden_sizes=args.hidden_sizes, seed=args.seed)
    history = learner.fit(
        dataset,
        epochs=args.epochs,
        batch_size=args.batch_size,
        weight_decay=args.weight_decay,
        val_fraction=args.val_fraction,
        seed=args.seed,
        progress=not args.no_progress,
    )
    learner.save(args.output)
    last = {key: round(values[-1], 4) for key, values in history.items() if values}
    print(f"wrote {args.output}; last epoch: {last}")
    if args.plot:
        from sb3_erppo.dsa.plotting import plot_ambiguity_map

        print(f"wrote {plot_ambiguity_map(learner, args.plot)}")


if __name__ == "__main__":
    import sys

    from sb3_erppo.zoo.cli import run_command

    run_command("fit-dsa", sys.argv[1:])
