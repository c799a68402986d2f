"""Draw an :class:`~gatgs_ros.evaluation.episodes.Episode`: an animated GIF and a final-paths PNG.

So a run can be looked at, not only scored.  Matplotlib (Agg) draws, Pillow
writes the GIF.  One frame per time step ``t = 0..T``: agents are circles in
their own colour, goals hollow squares of the same colour; an agent whose
last move (``t - 1 -> t``) was expert-guided (strategy switch) is a hollow
circle.  The title counts the step, so no two frames are alike (Pillow would
merge equal frames).  A lifelong episode draws each step's goals and counts the
goals reached.  The PNG shows every path, expert-guided moves dashed,
starts as small dots, goals as squares and agents that did not arrive with a
cross.  Sizes and colours: ``style``, the ``render:`` section of ``config/bench.yaml``.
"""

from __future__ import annotations

from pathlib import Path
from typing import List, Mapping, Tuple

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402 (the backend must be chosen first)
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.colors import ListedColormap  # noqa: E402
from PIL import Image  # noqa: E402

from .episodes import Episode  # noqa: E402

LEGEND = "filled: learned   hollow: expert-guided   square: goal"


def _colours(n: int, cfg: dict) -> np.ndarray:
    cmap = plt.get_cmap(cfg["colormap"])
    return np.array([cmap(i / max(n, 1)) for i in range(n)])


def _figure(episode: Episode, cfg: dict):
    h, w = episode.gmap.grid.shape
    scale = min(cfg["max_inches"] / max(h, w), cfg["cell_inches"])
    size = (max(cfg["min_inches"], w * scale), max(cfg["min_inches"], h * scale) + 0.5)
    fig, ax = plt.subplots(figsize=size, dpi=cfg["dpi"])
    ax.imshow(episode.gmap.grid, cmap=ListedColormap([cfg["free_color"],
                                                      cfg["obstacle_color"]]),
              vmin=0, vmax=1, interpolation="nearest")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    fig.tight_layout()
    bbox = ax.get_window_extent().transformed(fig.dpi_scale_trans.inverted())
    points_per_cell = min(bbox.width / w, bbox.height / h) * 72.0
    return fig, ax, points_per_cell


def _xy(cells) -> np.ndarray:
    return np.array([[c[1], c[0]] for c in cells], dtype=float)


def _goals(ax, goals, colours, size: float, cfg: dict):
    return ax.scatter(*_xy(goals).T, s=size, marker="s", facecolors="none",
                      edgecolors=colours, linewidths=1.2)


def _canvas(episode: Episode, cfg: Mapping, draw_goals: bool = True):
    """Set up what every picture shares: config, colours, the map, the goals."""
    n = len(episode.paths)
    colours = _colours(n, cfg)
    fig, ax, ppc = _figure(episode, cfg)
    if draw_goals:
        _goals(ax, episode.goals, colours, (cfg["goal_size"] * ppc) ** 2, cfg)
    return cfg, n, colours, fig, ax, ppc


def _frame(fig) -> Image.Image:
    return Image.fromarray(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())


def write_gif(episode: Episode, path, style: Mapping) -> Path:
    """Write the animation (``T + 1`` frames) to ``path``.

    A lifelong episode's goals move: each frame draws every robot's goal of that
    step, and the title counts the goals reached so far.
    """
    lifelong = episode.goal_track is not None
    cfg, n, colours, fig, ax, ppc = _canvas(episode, style, draw_goals=not lifelong)
    goals = None
    if lifelong:
        goals = _goals(ax, episode.goals_at(0), colours, (cfg["goal_size"] * ppc) ** 2, cfg)
        goals.set_animated(True)
    agents = ax.scatter(*_xy([p[0] for p in episode.paths]).T,
                        s=(cfg["agent_size"] * ppc) ** 2, c=colours, edgecolors=colours,
                        linewidths=1.5, zorder=3)
    title = ax.set_title(f"{episode.title}\n{LEGEND}", fontsize="small")
    # Blitting: the map and goals are drawn once, each frame only redraws the
    # agents and the title over that background.
    agents.set_animated(True)
    title.set_animated(True)
    fig.canvas.draw()
    background = fig.canvas.copy_from_bbox(fig.bbox)
    frames: List[Image.Image] = []
    for t in range(episode.steps + 1):
        fig.canvas.restore_region(background)
        agents.set_offsets(_xy([p[t] for p in episode.paths]))
        guided = [t > 0 and (t - 1) in episode.expert[i] for i in range(n)]
        face = colours.copy()
        face[guided] = (0.0, 0.0, 0.0, 0.0)
        agents.set_facecolors(face)
        done = f"   goals reached {episode.reached_by(t)}" if lifelong else ""
        title.set_text(f"{episode.title}   t = {t}/{episode.steps}{done}\n{LEGEND}")
        if goals is not None:
            goals.set_offsets(_xy(episode.goals_at(t)))
            ax.draw_artist(goals)
        ax.draw_artist(agents)
        ax.draw_artist(title)
        frames.append(_frame(fig))
    plt.close(fig)
    durations = [int(cfg["frame_ms"])] * len(frames)
    durations[-1] = int(cfg["last_frame_ms"])
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=durations,
                   loop=0)
    return path


def _segments(path, guided) -> Tuple[list, list]:
    learned, expert = [], []
    for t in range(len(path) - 1):
        if path[t] != path[t + 1]:
            (expert if t in guided else learned).append((path[t], path[t + 1]))
    return learned, expert


def write_paths_png(episode: Episode, path, style: Mapping) -> Path:
    """Write the final-paths picture to ``path``."""
    cfg, n, colours, fig, ax, ppc = _canvas(episode, style)
    lines = {"solid": ([], []), "dashed": ([], [])}
    for i, p in enumerate(episode.paths):
        for kind, segs in zip(lines, _segments(p, episode.expert[i])):
            lines[kind][0].extend([(a[1], a[0]), (b[1], b[0])] for a, b in segs)
            lines[kind][1].extend([colours[i]] * len(segs))
    for width, (kind, (segs, cols)) in zip((1, 2), lines.items()):
        if segs:
            ax.add_collection(LineCollection(segs, colors=cols, linestyles=kind,
                                             linewidths=cfg["path_width"] * width))
    ax.scatter(*_xy(episode.starts).T, s=(cfg["agent_size"] * ppc / 3) ** 2, c=colours,
               zorder=3)
    missed = [i for i, (p, g) in enumerate(zip(episode.paths, episode.goals)) if p[-1] != g]
    if missed:
        ax.scatter(*_xy([episode.paths[i][-1] for i in missed]).T,
                   s=(cfg["agent_size"] * ppc) ** 2, marker="x", c=colours[missed], zorder=4)
    outcome = "all arrived" if not missed else f"{len(missed)} of {n} not at goal (x)"
    ax.set_title(f"{episode.title}   T = {episode.steps}, {outcome}\n"
                 "dots: starts   squares: goals   dashed: expert-guided moves",
                 fontsize="small")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=cfg["dpi"])
    plt.close(fig)
    return path
