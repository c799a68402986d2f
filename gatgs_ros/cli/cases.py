"""``gatgs cases``: write seeded test cases of a Table 1 preset as MovingAI files.

The same seed gives the same files, so a test set can be rebuilt anywhere
instead of shipped.  Each case is a ``.map``/``.scen`` pair, and an index lists
them with the preset and seed they came from.
"""

from __future__ import annotations

import json
from pathlib import Path

from gatgs_ros.cli.main import EXIT_OK, UsageError, non_negative_int
from gatgs_ros.config import load_config
from gatgs_ros.presets import PRESETS, generate_cases
from gatgs_ros.core.movingai import write_map, write_scen


def register(subparsers):
    """Add the ``cases`` subcommand."""
    defaults = load_config("cases")["cli"]
    parser = subparsers.add_parser(
        "cases", help="generate seeded cases of a Table 1 preset as .map/.scen files",
        description="Generate random cases (one fresh map each) of a named preset.")
    parser.add_argument("--preset", help="preset name, e.g. 20x20_10 (--list shows all)")
    parser.add_argument("--count", type=int, default=defaults["count"],
                        help="number of cases (default %(default)s)")
    parser.add_argument("--seed", type=non_negative_int, default=defaults["seed"],
                        help="random seed (default %(default)s)")
    parser.add_argument("--out", help="folder to write the cases into")
    parser.add_argument("--list", action="store_true", help="list the presets and exit")
    parser.set_defaults(func=run)


def run(args) -> int:
    """Write the cases and their index, or list the presets."""
    if args.list:
        for preset in PRESETS.values():
            print(f"{preset.name}\t{preset.height}x{preset.width}\t{preset.num_agents} agents"
                  f"\tdensity {preset.density}")
        return EXIT_OK
    if not args.preset or not args.out:
        raise UsageError("--preset and --out are required (or --list)")
    if args.preset not in PRESETS:
        raise UsageError(f"unknown preset {args.preset!r} (known: {', '.join(PRESETS)})")
    if args.count <= 0:
        raise UsageError(f"--count must be positive, got {args.count}")
    defaults = load_config("cases")["cli"]
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UsageError(f"--out: cannot create {out}: {err.strerror}") from None
    preset = PRESETS[args.preset]
    index = {"preset": preset.name, "height": preset.height, "width": preset.width,
             "agents": preset.num_agents, "density": preset.density, "seed": args.seed,
             "cases": []}
    for i, case in enumerate(generate_cases(preset, args.count, args.seed)):
        stem = defaults["file_stem"].format(index=i)
        write_map(case.gmap, out / f"{stem}.map")
        write_scen(case, out / f"{stem}.scen", f"{stem}.map")
        index["cases"].append({"name": case.name, "map": f"{stem}.map", "scen": f"{stem}.scen"})
    (out / defaults["index_file"]).write_text(json.dumps(index, indent=2) + "\n")
    print(f"wrote {args.count} cases of {preset.name} (seed {args.seed}) to {out}")
    return EXIT_OK
