"""Regenerate the README pictures in docs/images/ (an annotated camera frame and a mission-map composite).

Usage::

    python benchmarks/make_readme_images.py [--out docs/images] [--seed 7]

:func:`make_demo_images` lives here, not in :mod:`maritime_env.rendering`: it needs both the renderer and the image
detector, and the image detector imports the renderer, so keeping it in the renderer made an import circle.
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # run from a checkout without installing

import cv2
import numpy as np

from maritime_env.image_detector import detect_objects
from maritime_env.rendering import (
    CameraScene,
    annotate_frame,
    compose_render,
    render_camera_frame,
    render_mission_map,
)

__all__ = ["make_demo_images"]


def make_demo_images(out_dir: str = "docs/images", seed: int = 7) -> list[str]:
    """Regenerate the README pictures: an annotated camera frame and a mission-map composite.

    ``python benchmarks/make_readme_images.py`` (or ``from benchmarks.make_readme_images import make_demo_images``)
    rewrites ``docs/images/camera_frame_annotated.png`` and ``docs/images/mission_map_composite.png``.

    :param out_dir: the folder to write into (created if missing).
    :param seed: seed of the renderer's noise.
    :return: the paths written.
    """
    os.makedirs(out_dir, exist_ok=True)
    rng = np.random.default_rng(seed)
    paths = []

    # 1) close-up at 42 m: the ship and a swimmer are clear (green); a second swimmer almost hidden in a
    #    wave trough (visible fraction 0.07) is a low-confidence detection (red)
    scene = CameraScene(
        uav_position=np.array([250.0, 250.0, 42.0]),
        fov_deg=80.0,
        image_size=(512, 288),
        object_positions=np.array([[244.0, 249.0], [259.0, 255.0], [272.0, 243.0]]),
        object_classes=np.array([1, 0, 0]),
        object_sizes=np.array([[24.0, 7.0], [0.7, 0.5], [0.7, 0.5]]),
        object_headings=np.array([0.35, 0.0, 1.0]),
        object_visible_fraction=np.array([1.0, 1.0, 0.07]),
        wave_length=1800.0,
        wave_amplitude=25.0,
        time_s=3.0,
        extinction_per_m=0.004,
        whitecap_fraction=0.0,
        glint_strength=0.12,
        sun_azimuth=0.9,
        sun_elevation=1.0,
    )
    frame = render_camera_frame(scene, rng)
    dets = detect_objects(frame, scene, max_detections=8)
    path = os.path.join(out_dir, "camera_frame_annotated.png")
    # sea clutter (wake fragments, glint) below 0.33 is left undrawn so the labels stay readable
    cv2.imwrite(path, cv2.cvtColor(annotate_frame(frame, dets, min_confidence=0.33), cv2.COLOR_RGB2BGR))
    paths.append(path)

    # 2) a mission: five UAVs at different altitudes over the 500 m x 500 m area, light fog (beta 0.003/m)
    area = 500.0
    objects = np.array([[150.0, 310.0], [335.0, 140.0], [162.0, 322.0]])
    classes = np.array([0, 0, 1])
    sizes = np.array([[0.7, 0.5], [0.7, 0.5], [30.0, 8.0]])
    uavs = np.array(
        [[158.0, 312.0, 45.0], [340.0, 150.0, 110.0], [90.0, 90.0, 260.0], [400.0, 400.0, 160.0], [250.0, 240.0, 70.0]]
    )
    frames, all_dets, feet = [], [], []
    for i, pose in enumerate(uavs):
        sc = CameraScene(
            uav_position=pose,
            fov_deg=80.0,
            image_size=(256, 144),
            object_positions=objects,
            object_classes=classes,
            object_sizes=sizes,
            object_headings=np.array([0.0, 0.0, 2.2]),
            object_visible_fraction=np.array([0.9, 0.8, 1.0]),
            wave_length=2200.0,
            wave_amplitude=30.0,
            time_s=5.0 + i,
            extinction_per_m=0.003,
            whitecap_fraction=0.002,
            glint_strength=0.3,
            sun_azimuth=0.9,
            sun_elevation=0.75,
        )
        f = render_camera_frame(sc, rng)
        d = detect_objects(f, sc)
        frames.append(annotate_frame(f, d, min_confidence=0.2))
        all_dets.append(d)
        feet.append([256 * sc.gsd, 144 * sc.gsd])
    confirmed = np.array([True, False, True])
    mission = render_mission_map(
        area,
        uavs,
        np.array(feet),
        objects,
        classes,
        confirmed,
        all_dets,
        size_px=400,
        fov_deg=80.0,
        image_size=(256, 144),
        min_confidence=0.2,
    )
    path = os.path.join(out_dir, "mission_map_composite.png")
    cv2.imwrite(path, cv2.cvtColor(compose_render(mission, frames), cv2.COLOR_RGB2BGR))
    paths.append(path)
    return paths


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
