"""CLI commands of the moduli package (registered by dem_strain.cli)."""


def register(sub, studies) -> None:
    """Add ``moduli`` to the top-level subparsers and ``moduli`` to the ``study`` ones.

    Each parser sets ``func=callable(args) -> int`` (exit code); raise DemStrainError
    subclasses for bad input (the CLI prints them as one line and exits non-zero).
    """
