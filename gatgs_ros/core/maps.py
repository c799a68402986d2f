"""Structured map generators: rooms, mazes with 1- and 2-wide corridors, shelf warehouses.

The policies are trained on random maps with scattered obstacles
(:func:`gatgs_ros.core.cases.random_map`); these layouts test whether they carry
over to the maps robots really work on, and make the dense presets of
``config/cases.yaml`` (``map: maze2`` or ``map: warehouse``) and the map
families of ``bench/map_families.py``.  Every generator takes a
``random.Random`` and the map's height and width, and returns a ``uint8``
occupancy array (1 = obstacle).  Written by hand: the MAPF benchmarks ship
fixed map files, not generators.
"""

from __future__ import annotations

import random
from typing import Callable, Dict

import numpy as np


def rooms(rng: random.Random, height: int = 33, width: int = 33, room: int = 8) -> np.ndarray:
    """Draw walls every ``room`` cells with one or two doors in each wall segment."""
    size = max(height, width)
    g = np.zeros((size, size), dtype=np.uint8)
    g[::room, :] = 1
    g[:, ::room] = 1
    for wall in range(room, size - 1, room):
        for start in range(0, size - 1, room):
            for _ in range(rng.randint(1, 2)):
                g[wall, rng.randint(start + 1, min(start + room - 1, size - 2))] = 0
                g[rng.randint(start + 1, min(start + room - 1, size - 2)), wall] = 0
    return g[:height, :width]


def maze(rng: random.Random, height: int = 25, width: int = 25,
         loops: float = 0.15) -> np.ndarray:
    """Carve a depth-first spanning tree of 1-wide corridors; open a ``loops`` share of walls."""
    g = np.ones((height, width), dtype=np.uint8)
    g[1, 1] = 0
    stack = [(1, 1)]
    while stack:
        r, c = stack[-1]
        options = [(r + dr, c + dc) for dr, dc in ((2, 0), (-2, 0), (0, 2), (0, -2))
                   if 0 < r + dr < height - 1 and 0 < c + dc < width - 1 and g[r + dr, c + dc]]
        if not options:
            stack.pop()
            continue
        nr, nc = rng.choice(options)
        g[(r + nr) // 2, (c + nc) // 2] = 0
        g[nr, nc] = 0
        stack.append((nr, nc))
    for r in range(1, height - 1):
        for c in range(1, width - 1):
            between = (not g[r - 1, c] and not g[r + 1, c]) \
                or (not g[r, c - 1] and not g[r, c + 1])
            if g[r, c] and between and rng.random() < loops:
                g[r, c] = 0
    return g


def maze2(rng: random.Random, height: int = 33, width: int = 33) -> np.ndarray:
    """Scale a maze by two: 2-wide corridors and walls (like MovingAI's ``maze-32-32-2``)."""
    half = [(n + 1) // 2 + 1 for n in (height, width)]
    half = [n - 1 if n % 2 == 0 else n for n in half]  # a maze has odd sides
    base = maze(rng, half[0], half[1], 0.1)
    return np.kron(base, np.ones((2, 2), dtype=np.uint8))[:height, :width]


def warehouse(rng: random.Random, height: int = 31, width: int = 45) -> np.ndarray:
    """Lay out rows of 2x4 shelves with 2-wide aisles (``rng`` unused: one layout per size)."""
    g = np.zeros((height, width), dtype=np.uint8)
    for r in range(3, height - 3, 4):
        for c in range(4, width - 4, 6):
            g[r:r + 2, c:c + 4] = 1
    return g


GENERATORS: Dict[str, Callable[[random.Random, int, int], np.ndarray]] = {
    "rooms": rooms, "maze": maze, "maze2": maze2, "warehouse": warehouse}
