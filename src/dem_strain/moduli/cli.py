"""CLI commands of the moduli package (registered by dem_strain.cli)."""


def register(sub) -> None:
    """Add the moduli subcommands to the top-level parser's subparsers."""
