"""Result arrays that are written into memory already mapped, instead of fresh pages every step.

The batched step hands out large fresh arrays (observations, global states, detections: megabytes at
``n_envs=1024``). Fresh arrays of that size come from memory the allocator has just returned to the system, so each
step pays a page fault per 4 KiB page on first write. Measured at n_envs=1024 (analytic detector, minimal infos):
209 minor faults per step without the rings, 5 with them; over 6 interleaved 3-s rounds in fresh processes on the
shared 2-core machine, a median of 0.90 M agent-steps/s without and 0.99 M with (best rounds equal, 1.05 M: the
rings remove the slow rounds, not work).

A :class:`BufferRing` keeps a few arrays of one kind and hands one out again only once nothing else refers to it: no
view of it (infos hold views of the detections), no caller (SB3 keeps the last observation until the next step
returns), no weak reference, and only while it is writeable. An array that anyone still holds is never written: the
ring then allocates a fresh one, exactly as without it.
"""

from __future__ import annotations

import sys
import sysconfig
import weakref

import numpy as np

__all__ = ["BufferRing"]


def _count(arrays: list[np.ndarray], i: int) -> int:
    """``sys.getrefcount`` of ``arrays[i]``: one expression for the candidates and the sentinel alike."""
    return sys.getrefcount(arrays[i])


def _reuse_supported() -> bool:
    """Reference counts are a safe test only with CPython's GIL: without ``sys.getrefcount`` (other interpreters) or
    on a free-threaded build (whose split counts can be read between two threads' updates) the ring never reuses."""
    return hasattr(sys, "getrefcount") and not sysconfig.get_config_var("Py_GIL_DISABLED")


class BufferRing:
    """Up to ``size`` reusable arrays; :meth:`take` returns one that nothing else refers to, or a new one.

    An array is reused only when its reference count equals that of a private sentinel held by the same list, read
    by the same code in the same call (so an interpreter that counts borrowed references differently moves both
    alike), when no weak reference points at it, and when it is still writeable (a caller may have frozen it).
    Raw pointers (``arr.ctypes.data``, ``__array_interface__``) hold no reference: as with any freed array, they
    must not outlive the array they came from.
    """

    def __init__(self, size: int = 3) -> None:
        if size < 1:
            raise ValueError(f"size={size!r}: allowed an integer >= 1")
        self.size = size
        self._init_arrays()

    def _init_arrays(self) -> None:
        # slot 0: the sentinel, never handed out
        self._arrays: list[np.ndarray] = [np.empty(0)]
        self._reuse = _reuse_supported()

    def __getstate__(self) -> dict:  # a pickled or copied env starts with an empty ring
        return {"size": self.size}

    def __setstate__(self, state: dict) -> None:
        self.size = state["size"]
        self._init_arrays()

    def take(self, shape: tuple[int, ...], dtype: np.dtype | type) -> np.ndarray:
        """An uninitialised C-contiguous array of ``shape`` and ``dtype`` that no one else holds."""
        dtype = np.dtype(dtype)
        arrays = self._arrays
        if self._reuse:
            free = _count(arrays, 0)
            for i in range(1, len(arrays)):
                a = arrays[i]
                if a.shape != shape or a.dtype != dtype or not a.flags.writeable or weakref.getweakrefcount(a):
                    continue
                del a  # the test below must see the list's reference only
                if _count(arrays, i) == free:
                    arrays.append(arrays.pop(i))  # to the back: the oldest array is tried first next time
                    return arrays[-1]
        out = np.empty(shape, dtype)
        if len(arrays) - 1 >= self.size:  # the ring is full of held (or other-shaped) arrays: forget the oldest
            arrays.pop(1)
        arrays.append(out)
        return out
