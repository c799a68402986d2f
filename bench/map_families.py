"""Cases on maps unlike the training maps: rooms, mazes and warehouse aisles, as MovingAI files.

The policies are trained on random maps with 10% scattered obstacles; these
families test whether they carry over to structured maps:

* ``rooms``: 33x33, 8x8 rooms with one or two doors in each wall (20 robots);
* ``maze``: 25x25, a random spanning-tree maze with 1-wide corridors and a few
  walls knocked out (10 robots): PIBT's hardest case, dead ends everywhere;
* ``maze2``: 33x33, the same with 2-wide corridors and walls (15 robots), like
  MovingAI's ``maze-32-32-2``;
* ``warehouse``: 31x45, rows of 2x4 shelves between 2-wide aisles (30 robots).

Starts and goals are distinct cells of the largest connected region.  The
files go to ``OUT/<family>/`` for ``gatgs eval --cases OUT/<family>``:

    PYTHONPATH=. python bench/map_families.py --out runs/families --count 30
    gatgs eval --cases runs/families/rooms --variants gat_gs,pibt
"""

from __future__ import annotations

import argparse
import random
import sys
from collections import deque
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from gatgs_ros.core.cases import Case  # noqa: E402
from gatgs_ros.core.grid import GridMap  # noqa: E402
from gatgs_ros.core.movingai import write_map, write_scen  # noqa: E402


def rooms(rng: random.Random, size: int = 33, room: int = 8) -> np.ndarray:
    """Draw walls every ``room`` cells with one or two doors in each wall segment."""
    g = np.zeros((size, size), dtype=np.uint8)
    g[::room, :] = 1
    g[:, ::room] = 1
    for wall in range(room, size - 1, room):
        for start in range(0, size - 1, room):
            for _ in range(rng.randint(1, 2)):
                g[wall, rng.randint(start + 1, min(start + room - 1, size - 2))] = 0
                g[rng.randint(start + 1, min(start + room - 1, size - 2)), wall] = 0
    return g


def maze(rng: random.Random, size: int = 25, loops: float = 0.15) -> np.ndarray:
    """Carve a depth-first spanning tree of 1-wide corridors; open a ``loops`` share of walls."""
    g = np.ones((size, size), dtype=np.uint8)
    g[1, 1] = 0
    stack = [(1, 1)]
    while stack:
        r, c = stack[-1]
        options = [(r + dr, c + dc) for dr, dc in ((2, 0), (-2, 0), (0, 2), (0, -2))
                   if 0 < r + dr < size - 1 and 0 < c + dc < size - 1 and g[r + dr, c + dc]]
        if not options:
            stack.pop()
            continue
        nr, nc = rng.choice(options)
        g[(r + nr) // 2, (c + nc) // 2] = 0
        g[nr, nc] = 0
        stack.append((nr, nc))
    for r in range(1, size - 1):
        for c in range(1, size - 1):
            between = (not g[r - 1, c] and not g[r + 1, c]) \
                or (not g[r, c - 1] and not g[r, c + 1])
            if g[r, c] and between and rng.random() < loops:
                g[r, c] = 0
    return g


def maze2(rng: random.Random) -> np.ndarray:
    """Scale a 17x17 maze by two: 2-wide corridors and walls, 33x33."""
    return np.kron(maze(rng, 17, 0.1), np.ones((2, 2), dtype=np.uint8))[:33, :33]


def warehouse(rng: random.Random, height: int = 31, width: int = 45) -> np.ndarray:
    """Lay out rows of 2x4 shelves with 2-wide aisles (``rng`` unused: one layout)."""
    g = np.zeros((height, width), dtype=np.uint8)
    for r in range(3, height - 3, 4):
        for c in range(4, width - 4, 6):
            g[r:r + 2, c:c + 4] = 1
    return g


FAMILIES = {"rooms": (rooms, 20), "maze": (maze, 10), "maze2": (maze2, 15),
            "warehouse": (warehouse, 30)}


def largest_region(g: np.ndarray) -> list:
    """Return the free cells of the largest 4-connected region, in row-major order."""
    seen = np.zeros(g.shape, dtype=bool)
    best: list = []
    for start in zip(*np.nonzero(g == 0)):
        if seen[start]:
            continue
        seen[start] = True
        region, queue = [], deque([start])
        while queue:
            r, c = queue.popleft()
            region.append((int(r), int(c)))
            for nr, nc in ((r + 1, c), (r - 1, c), (r, c + 1), (r, c - 1)):
                if 0 <= nr < g.shape[0] and 0 <= nc < g.shape[1] and not g[nr, nc] \
                        and not seen[nr, nc]:
                    seen[nr, nc] = True
                    queue.append((nr, nc))
        if len(region) > len(best):
            best = region
    return sorted(best)


def main() -> int:
    """Write ``--count`` cases of each family."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="folder; one subfolder per family")
    parser.add_argument("--families", nargs="+", default=list(FAMILIES), choices=FAMILIES)
    parser.add_argument("--count", type=int, default=30)
    parser.add_argument("--seed", type=int, default=1234)
    args = parser.parse_args()
    for family in args.families:
        make, robots = FAMILIES[family]
        rng = random.Random(f"{args.seed}:{family}")
        folder = Path(args.out) / family
        folder.mkdir(parents=True, exist_ok=True)
        for i in range(args.count):
            grid = make(rng)
            cells = rng.sample(largest_region(grid), 2 * robots)
            name = f"{family}_{i:03d}"
            case = Case(GridMap(grid), tuple(cells[:robots]), tuple(cells[robots:]), name)
            write_map(case.gmap, folder / f"{name}.map")
            write_scen(case, folder / f"{name}.scen", f"{name}.map")
        print(f"{args.count} {family} cases in {folder}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
