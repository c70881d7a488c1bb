"""The ``pkmstiff map`` command."""


def register(subparsers) -> None:
    """Add the ``map`` subcommand (not yet available)."""
