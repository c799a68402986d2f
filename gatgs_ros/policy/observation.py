"""The local observation o_i^t (paper section 4.2): four channels over the field of view.

The FOV is ``r_h x r_w`` cells (rows x columns, both odd) centred on the agent;
index ``[rh, rw]`` (``rh = r_h // 2``, ``rw = r_w // 2``) is the agent itself,
and a cell at offset ``(dr, dc)`` from the agent sits at ``[rh + dr, rw + dc]``.
Channels (``uint8``, 0 or 1):

0. ``OBSTACLES``: static obstacles; cells off the map count as obstacles.
1. ``GOAL``: the goal when it is inside the FOV, otherwise its projection onto
   the FOV boundary: the boundary cell where the straight segment from the
   agent to the goal leaves the FOV, rounded half away from zero in exact
   integer arithmetic (:func:`goal_projection`).
2. ``PATH``: the intercepted A* path e_i^t: the agent's shortest path on the
   static map (other agents ignored, :func:`gatgs_ros.core.astar.path_along_field`),
   from the agent's own cell up to the last cell before it first leaves the
   FOV.  A path that leaves and re-enters the FOV is cut at the first exit.
   Empty for variants without the global static feature (GAT-S, baselines).
3. ``AGENTS``: the other agents inside the FOV (not the agent itself).

Everything here uses only what a robot knows: the static map, its goal, its
position and the relative offsets of the agents it sees.  There is one
implementation, batched over agents (:func:`build_observations`); the
single-agent :func:`build_observation` is the same code with one row, so the
simulator and a ROS agent build bit-identical observations.
"""

from __future__ import annotations

from typing import List, Optional, Sequence, Tuple

import numpy as np

from gatgs_ros.core.grid import Cell, GridMap

OBSTACLES, GOAL, PATH, AGENTS = 0, 1, 2, 3
NUM_CHANNELS = 4

# A visible neighbour as a robot knows it: (agent id, row offset, column offset).
Neighbour = Tuple[int, int, int]


def fov_shape(fov: Sequence[int]) -> Tuple[int, int]:
    """Validate a ``[r_h, r_w]`` FOV (both odd, >= 3) and return it as a tuple."""
    rh, rw = (int(fov[0]), int(fov[1]))
    if rh < 3 or rw < 3 or rh % 2 == 0 or rw % 2 == 0:
        raise ValueError(f"the FOV must be odd and at least 3x3, not {rh}x{rw}")
    return rh, rw


def half_widths(fov: Sequence[int]) -> Tuple[int, int]:
    """``(r_h // 2, r_w // 2)``: how far the agent sees up/down and left/right."""
    rh, rw = fov_shape(fov)
    return rh // 2, rw // 2


def _round_div(num: int, den: int) -> int:
    """``round(num / den)`` for ``num >= 0, den > 0``, halves away from zero, exactly."""
    return (2 * num + den) // (2 * den)


def goal_projection(dr: int, dc: int, fov: Sequence[int]) -> Tuple[int, int]:
    """Return the goal offset if inside the FOV, else where the ray to it leaves the FOV.

    The ray from the centre to ``(dr, dc)`` leaves through the top/bottom edge
    when ``|dr| / hr >= |dc| / hc`` (ties: top/bottom), else through the
    left/right edge; the other coordinate is scaled and rounded half away from
    zero in integers, so every runtime gets the same cell.
    """
    hr, hc = half_widths(fov)
    dr, dc = int(dr), int(dc)
    if abs(dr) <= hr and abs(dc) <= hc:
        return dr, dc
    sr = 1 if dr > 0 else -1
    sc = 1 if dc > 0 else -1
    if abs(dr) * hc >= abs(dc) * hr:
        return sr * hr, sc * _round_div(abs(dc) * hr, abs(dr))
    return sr * _round_div(abs(dr) * hc, abs(dc)), sc * hc


def intercepted_path(path: Optional[Sequence[Cell]], position: Cell,
                     fov: Sequence[int]) -> List[Tuple[int, int]]:
    """Offsets of the path cells from the agent's own cell up to the first FOV exit."""
    if not path:
        return []
    hr, hc = half_widths(fov)
    r0, c0 = int(position[0]), int(position[1])
    out = []
    for cell in path:
        dr, dc = int(cell[0]) - r0, int(cell[1]) - c0
        if abs(dr) > hr or abs(dc) > hc:
            break
        out.append((dr, dc))
    return out


def _padded_grid(gmap: GridMap, hr: int, hc: int) -> np.ndarray:
    return np.pad(gmap.grid, ((hr, hr), (hc, hc)), constant_values=1)


class ObstacleWindows:
    """Channel 0 for any agent on one map: the map padded once with obstacles."""

    def __init__(self, gmap: GridMap, fov: Sequence[int]):
        self.fov = fov_shape(fov)
        hr, hc = half_widths(fov)
        self._windows = np.lib.stride_tricks.sliding_window_view(
            _padded_grid(gmap, hr, hc), self.fov)

    def __call__(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """``[N, r_h, r_w]`` obstacle windows centred on ``(rows[i], cols[i])``."""
        return self._windows[rows, cols]


def build_observations(
    gmap: GridMap,
    positions: Sequence[Cell],
    goals: Sequence[Cell],
    paths: Sequence[Optional[Sequence[Cell]]],
    neighbours: Sequence[Sequence[Neighbour]],
    fov: Sequence[int],
    use_path_channel: bool = True,
    windows: Optional[ObstacleWindows] = None,
) -> np.ndarray:
    """Observations of ``N`` agents, ``uint8 [N, 4, r_h, r_w]``.

    ``paths[i]`` is agent ``i``'s static A* path starting at ``positions[i]``
    (ignored without the path channel); ``neighbours[i]`` lists the agents it
    sees as ``(id, dr, dc)``.  ``windows`` caches channel 0 for a map.
    """
    fh, fw = fov_shape(fov)
    hr, hc = fh // 2, fw // 2
    n = len(positions)
    obs = np.zeros((n, NUM_CHANNELS, fh, fw), dtype=np.uint8)
    if n == 0:
        return obs
    pos = np.asarray(positions, dtype=np.int64).reshape(n, 2)
    if windows is None:
        windows = ObstacleWindows(gmap, fov)
    obs[:, OBSTACLES] = windows(pos[:, 0], pos[:, 1])

    rel = np.asarray(goals, dtype=np.int64).reshape(n, 2) - pos
    for i in range(n):
        pr, pc = goal_projection(rel[i, 0], rel[i, 1], fov)
        obs[i, GOAL, hr + pr, hc + pc] = 1

    if use_path_channel:
        for i in range(n):
            for dr, dc in intercepted_path(paths[i], positions[i], fov):
                obs[i, PATH, hr + dr, hc + dc] = 1

    rows, rr, cc = [], [], []
    for i, seen in enumerate(neighbours):
        for _, dr, dc in seen:
            if not (abs(dr) <= hr and abs(dc) <= hc) or (dr == 0 and dc == 0):
                raise ValueError(f"agent {i}: neighbour offset ({dr}, {dc}) is outside "
                                 "the FOV or on the agent itself")
            rows.append(i)
            rr.append(hr + dr)
            cc.append(hc + dc)
    if rows:
        obs[rows, AGENTS, rr, cc] = 1
    return obs


def build_observation(
    gmap: GridMap,
    position: Cell,
    goal: Cell,
    path: Optional[Sequence[Cell]],
    neighbours: Sequence[Neighbour],
    fov: Sequence[int],
    use_path_channel: bool = True,
    windows: Optional[ObstacleWindows] = None,
) -> np.ndarray:
    """One agent's observation ``uint8 [4, r_h, r_w]`` (:func:`build_observations`, one row)."""
    return build_observations(gmap, [position], [goal], [path], [neighbours], fov,
                              use_path_channel, windows)[0]


def visible_neighbours(positions: Sequence[Cell], fov: Sequence[int]) -> List[List[Neighbour]]:
    """For each agent, the agents inside its FOV as ``(id, dr, dc)``, ids ascending.

    This is what a simulator (or ``grid_sim``) tells each robot its sensor sees.
    """
    hr, hc = half_widths(fov)
    pos = np.asarray(positions, dtype=np.int64).reshape(-1, 2)
    diff = pos[None, :, :] - pos[:, None, :]
    seen = (np.abs(diff[..., 0]) <= hr) & (np.abs(diff[..., 1]) <= hc)
    np.fill_diagonal(seen, False)
    out: List[List[Neighbour]] = [[] for _ in range(len(pos))]
    for i, j in zip(*np.nonzero(seen)):
        out[int(i)].append((int(j), int(diff[i, j, 0]), int(diff[i, j, 1])))
    return out
