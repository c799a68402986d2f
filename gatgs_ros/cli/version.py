"""``gatgs version``: print the package version."""

from gatgs_ros import __version__


def register(subparsers):
    """Add the ``version`` subcommand."""
    parser = subparsers.add_parser("version", help="print the package version")
    parser.set_defaults(func=lambda args: print(f"gatgs_ros {__version__}"))
