"""``gatgs render``: an episode as an animated GIF and a PNG of the final paths.

Reads a ``gatgs bench`` folder (or its ``cases.jsonl``), ``gatgs eval --out``
JSON lines, an in-process ``EpisodeResult`` JSON or a ``grid_sim`` result; see
``docs/evaluation.md``.
"""

from __future__ import annotations

from pathlib import Path

from gatgs_ros.cli.main import EXIT_OK, UsageError
from gatgs_ros.core.arbiter import SHIELDS


def register(subparsers):
    """Add the ``render`` subcommand."""
    parser = subparsers.add_parser(
        "render", help="draw an episode as an animated GIF and a final-paths PNG",
        description="Render one episode of a bench folder, eval JSON lines, an "
        "EpisodeResult JSON or a grid_sim result.")
    parser.add_argument("episode", help="bench folder, cases.jsonl, eval .jsonl or episode .json")
    parser.add_argument("--case", help="case name (or bench case index)")
    parser.add_argument("--method", help="method / variant (bench: 'expert' for ECBS)")
    parser.add_argument("--out", required=True, help="folder for <case>_<method>.gif and .png")
    parser.add_argument("--map", help="MovingAI .map of the case (eval / EpisodeResult input)")
    parser.add_argument("--scen", help="MovingAI .scen of the case")
    parser.add_argument("--cases-dir", help="a `gatgs cases` folder holding the case")
    parser.add_argument("--preset", help="preset the case was drawn from (default: from its name)")
    parser.add_argument("--seed", type=int, help="seed the case was drawn with "
                        "(default: config/bench.yaml's)")
    parser.add_argument("--shield", choices=list(SHIELDS), default=None,
                        help="the episode of --method under this shield (bench rows "
                        "METHOD / METHOD+pibt; eval lines by their shield)")
    parser.add_argument("--no-gif", action="store_true", help="only the PNG")
    parser.set_defaults(func=run)


def _stem(text: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in text.strip())


def run(args) -> int:
    """Load the episode, write the GIF and the PNG, print their paths."""
    from gatgs_ros.evaluation.episodes import CaseHints, EpisodeError, load_episode  # noqa
    from gatgs_ros.config import load_config  # noqa: PLC0415
    from gatgs_ros.evaluation.render import write_gif, write_paths_png  # noqa: PLC0415

    bench = load_config("bench")
    hints = CaseHints(args.map, args.scen, args.cases_dir, args.preset, args.seed)
    try:
        episode = load_episode(args.episode, args.case, args.method, hints, args.shield,
                               bench=bench)
    except (EpisodeError, ValueError, OSError, KeyError) as err:
        raise UsageError(str(err)) from None
    out = Path(args.out)
    stem = _stem("_".join(episode.title.split()))
    written = [write_paths_png(episode, out / f"{stem}.png", bench["render"])]
    if not args.no_gif:
        written.append(write_gif(episode, out / f"{stem}.gif", bench["render"]))
    print(f"rendered {episode.title}: {episode.steps} steps, "
          + (f"{episode.reached_by(episode.steps)} goals reached (lifelong)"
             if episode.goal_track is not None
             else 'success' if episode.success else 'not all at goal'))
    for path in written:
        print(f"  {path}")
    return EXIT_OK
