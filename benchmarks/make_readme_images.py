"""Regenerate the README pictures in docs/images/ (an annotated camera frame and a mission-map composite).

Usage::

    python benchmarks/make_readme_images.py [--out docs/images] [--seed 7]
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # run from a checkout without installing

from maritime_env.rendering import make_demo_images


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out", default=os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "docs", "images")
    )
    parser.add_argument("--seed", type=int, default=7)
    args = parser.parse_args()
    for path in make_demo_images(args.out, seed=args.seed):
        print("wrote", path)


if __name__ == "__main__":
    main()
