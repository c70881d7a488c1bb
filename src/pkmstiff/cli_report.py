"""The ``pkmstiff report`` command."""


def register(subparsers) -> None:
    """Add the ``report`` subcommand (not yet available)."""
