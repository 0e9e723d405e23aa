"""``render_mode="human"``: show the env's RGB frames in a pygame window.

The OpenCV that ``maritime_env`` depends on is the headless build (no ``cv2.imshow``), so the window comes from
pygame, an optional extra: ``pip install sb3-erppo[human]``. pygame is imported at the first frame shown, never at
construction, so an env built with ``render_mode="human"`` works without it until ``render()`` is called, which
then raises an ``ImportError`` naming the extra. Headless (CI, a server): set ``SDL_VIDEODRIVER=dummy``.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

__all__ = ["HUMAN_EXTRA", "HumanViewer", "import_pygame"]

#: The pip extra that installs pygame.
HUMAN_EXTRA = "sb3-erppo[human]"


def import_pygame() -> Any:
    """``import pygame`` (without its banner), or an ``ImportError`` that says how to install it."""
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        import pygame
    except ImportError as exc:
        raise ImportError(
            f"render_mode='human' needs pygame, an optional extra: pip install {HUMAN_EXTRA} (or pip install pygame); "
            f"render_mode='rgb_array' needs no extra. Import failed: {exc}"
        ) from exc
    return pygame


class HumanViewer:
    """A pygame window, opened at the first :meth:`show`, sized to the frame, ticking at ``fps`` frames per second.

    :param caption: the window title.
    :param fps: the frame rate :meth:`show` keeps to (it waits for the rest of each frame's 1/fps seconds); > 0.
    """

    def __init__(self, caption: str, fps: float) -> None:
        if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not fps > 0:
            raise ValueError(f"fps={fps!r}: allowed a number of frames per second > 0")
        self.caption = caption
        self.fps = fps
        self._pygame: Any = None
        self._screen: Any = None
        self._clock: Any = None

    @property
    def is_open(self) -> bool:
        return self._screen is not None

    def show(self, frame: np.ndarray) -> None:
        """Draw an RGB uint8 ``(h, w, 3)`` frame, pump the window's events and wait for the frame rate."""
        frame = np.asarray(frame)
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise ValueError(f"frame must be an RGB uint8 (h, w, 3) array, got {frame.dtype} {frame.shape}")
        if self._pygame is None:
            self._pygame = import_pygame()
        pygame = self._pygame
        height, width = frame.shape[:2]
        if self._screen is None:
            pygame.display.init()
            pygame.display.set_caption(self.caption)
            self._clock = pygame.time.Clock()
        if self._screen is None or self._screen.get_size() != (width, height):
            self._screen = pygame.display.set_mode((width, height))
        pygame.surfarray.blit_array(self._screen, frame.transpose(1, 0, 2))  # pygame's arrays are (x, y)
        pygame.event.pump()
        pygame.display.flip()
        self._clock.tick(self.fps)

    def close(self) -> None:
        """Close the window (a later :meth:`show` opens a new one); nothing happens if none is open."""
        if self._screen is not None:
            self._pygame.display.quit()
            self._screen = None
            self._clock = None

    def __getstate__(self) -> dict[str, Any]:  # a copy (pickle, SuperSuit's cloudpickle) has no window
        return {"caption": self.caption, "fps": self.fps, "_pygame": None, "_screen": None, "_clock": None}
