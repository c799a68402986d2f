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
from gatgs_ros.core.maps import maze, maze2, rooms, warehouse  # noqa: E402
from gatgs_ros.core.movingai import write_map, write_scen  # noqa: E402


# family: (generator, height, width, robots)
FAMILIES = {"rooms": (rooms, 33, 33, 20), "maze": (maze, 25, 25, 10),
            "maze2": (maze2, 33, 33, 15), "warehouse": (warehouse, 31, 45, 30)}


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
        make, height, width, robots = FAMILIES[family]
        rng = random.Random(f"{args.seed}:{family}")
        folder = Path(args.out) / family
        folder.mkdir(parents=True, exist_ok=True)
        for i in range(args.count):
            grid = make(rng, height, width)
            cells = rng.sample(largest_region(grid), 2 * robots)
            name = f"{family}_{i:03d}"
            case = Case(GridMap(grid), tuple(cells[:robots]), tuple(cells[robots:]), name)
            write_map(case.gmap, folder / f"{name}.map")
            write_scen(case, folder / f"{name}.scen", f"{name}.map")
        print(f"{args.count} {family} cases in {folder}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
