"""The grid's symmetries as data augmentation: observations turned, actions relabelled.

A square field of view has 8 symmetries (4 rotations, each with or without a
mirror); a non-square one keeps 4 (identity, half turn, the two mirrors).  An
observation is a picture centred on its agent, and every channel is built the
same way in every direction (the goal's projection rounds half away from zero,
so it is symmetric too), so turning the world turns the observation.  The
expert's action turns with it: :func:`action_map` finds each move's image by
turning a picture of that move, so it cannot disagree with
:func:`transform`.  The A* path channel is the one approximation: among
equally short paths, the turned world may have chosen another.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Tuple

import numpy as np

from gatgs_ros.core.grid import DELTAS

COUNT = 8


def transform(images: np.ndarray, k: int) -> np.ndarray:
    """Apply symmetry ``k`` (0..7) to the last two axes (rows, columns) of ``images``."""
    out = np.rot90(images, k % 4, axes=(-2, -1))
    return np.flip(out, axis=-1) if k >= 4 else out


def allowed(shape: Tuple[int, int]) -> Tuple[int, ...]:
    """Return the symmetries that keep a ``rows x columns`` picture's shape."""
    if shape[0] == shape[1]:
        return tuple(range(COUNT))
    return tuple(k for k in range(COUNT) if transform(np.zeros(shape), k).shape == shape)


@lru_cache(maxsize=None)
def action_map(k: int) -> np.ndarray:
    """``new[action]``: the action that symmetry ``k`` turns each action into."""
    out = np.zeros(len(DELTAS), dtype=np.int64)
    for action, (dr, dc) in enumerate(DELTAS):
        picture = np.zeros((3, 3), dtype=np.uint8)
        picture[1 + dr, 1 + dc] = 1
        r, c = np.argwhere(transform(picture, k))[0]
        out[action] = DELTAS.index((int(r) - 1, int(c) - 1))
    return out
