"""CLI commands of this layer (registered by dem_strain.cli)."""


def register(sub, studies) -> None:
    """Add this layer's subcommands to the top-level and ``study`` subparsers.

    Each parser sets ``func=callable(args) -> int``; bad input raises DemStrainError.
    """
