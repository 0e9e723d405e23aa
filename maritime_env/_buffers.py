"""Result arrays that are written into memory already mapped, instead of fresh pages every step.

The batched step hands out large fresh arrays (observations, global states, detections: megabytes at
``n_envs=1024``). Fresh arrays of that size come from memory the allocator has just returned to the system, so
each step pays a page fault per 4 KiB page on first write. Measured at n_envs=1024 (analytic detector, minimal
infos): 209 minor faults per step without the rings, 5 with them; over 6 interleaved 3-s rounds in fresh processes on
the shared 2-core machine, a median of 0.90 M agent-steps/s without and 0.99 M with (best rounds equal, 1.05 M: the
rings remove the slow rounds, not work). A :class:`BufferRing` keeps a few arrays of one kind and hands one out again only once nothing
else refers to it: no view of it (infos hold views of the detections), no caller (SB3 keeps the last observation
until the next step returns). The test is CPython's reference count against a count calibrated on an array
nobody else holds, so it stays right where the interpreter counts borrowed references differently. An array that
anyone still holds is never written: the ring then allocates a fresh one, exactly as without it.
"""

from __future__ import annotations

import sys

import numpy as np

__all__ = ["BufferRing"]


def _count(arrays: list[np.ndarray], i: int) -> int:
    """``sys.getrefcount`` of ``arrays[i]``: one expression for the test and its calibration alike."""
    return sys.getrefcount(arrays[i])


def _free_count() -> int:
    """The count of an array held only by a ring's list."""
    return _count([np.empty(1)], 0)


class BufferRing:
    """Up to ``size`` reusable arrays; :meth:`take` returns one that nothing else refers to, or a new one."""

    _FREE: int | None = None

    def __init__(self, size: int = 3) -> None:
        if size < 1:
            raise ValueError(f"size={size!r}: allowed an integer >= 1")
        self.size = size
        self._arrays: list[np.ndarray] = []
        if BufferRing._FREE is None:
            BufferRing._FREE = _free_count()

    def __getstate__(self) -> dict:  # a pickled or copied env starts with an empty ring
        return {"size": self.size, "_arrays": []}

    def take(self, shape: tuple[int, ...], dtype: np.dtype | type) -> np.ndarray:
        """An uninitialised C-contiguous array of ``shape`` and ``dtype`` that no one else holds."""
        dtype = np.dtype(dtype)
        free = BufferRing._FREE
        arrays = self._arrays
        for i in range(len(arrays)):
            if _count(arrays, i) == free and arrays[i].shape == shape and arrays[i].dtype == dtype:
                arrays.append(arrays.pop(i))  # to the back: the oldest array is tried first next time
                return arrays[-1]
        out = np.empty(shape, dtype)
        if len(self._arrays) >= self.size:  # the ring is full of held (or other-shaped) arrays: forget the oldest
            self._arrays.pop(0)
        self._arrays.append(out)
        return out
