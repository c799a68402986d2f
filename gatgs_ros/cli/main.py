"""Entry point of ``gatgs``: collects the subcommands and maps errors to exit codes.

Each subcommand module exposes ``register(subparsers)`` which adds its parser and
sets ``func`` (called with the parsed namespace, returns an exit code).  Bad input
raises :class:`UsageError`; it is printed as one line and exits 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import math
import sys
from pathlib import Path

# Subcommand modules under gatgs_ros.cli, in the order --help lists them.
SUBCOMMANDS = (
    "version",
    "cases",
    "solve",
    "eval",
    "dataset",
    "train",
    "export",
    "bench",
    "render",
)

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


class UsageError(Exception):
    """Bad input from the user: reported as ``gatgs: error: <message>``, exit 2."""


def finite_float(text: str) -> float:
    """Parse a finite float, for argparse's ``type=`` (``nan``, ``inf``: exit 2).

    Range checks (positive, at least 1, ...) stay with the subcommand, as
    :class:`UsageError`; this only keeps values no comparison can refuse out.
    """
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


def non_negative_int(text: str) -> int:
    """Parse an integer >= 0, e.g. a random seed, for argparse's ``type=`` (else exit 2)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def output_folder(flag: str, path) -> Path:
    """Return ``path`` as a folder to write into, or raise :class:`UsageError`.

    It must be a folder or not exist yet, below a folder (not below a regular
    file); nothing is created here.
    """
    path = Path(path)
    for existing in (path, *path.parents):
        if existing.exists():
            if not existing.is_dir():
                raise UsageError(f"{flag}: {existing} exists and is not a folder")
            break
    return path


def build_parser() -> argparse.ArgumentParser:
    """Build the argument parser with every registered subcommand."""
    parser = argparse.ArgumentParser(
        prog="gatgs",
        description="GAT-GS decentralized multi-robot path planning: "
        "cases, expert, policy, training, evaluation.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    subparsers.required = True
    for name in SUBCOMMANDS:
        importlib.import_module(f"gatgs_ros.cli.{name}").register(subparsers)
    return parser


def main(argv=None) -> int:
    """Run ``gatgs`` with ``argv`` and return its exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or EXIT_OK)
    except UsageError as err:
        # One line even when the message quotes a library's multi-line text.
        print(f"gatgs: error: {' '.join(str(err).split())}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("gatgs: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    # Run through the canonical module: under ``python -m`` this file is loaded a
    # second time as __main__, and its UsageError would not be the one subcommands raise.
    from gatgs_ros.cli.main import main as canonical_main

    sys.exit(canonical_main())
