"""The ``pkmstiff sweep`` command."""


def register(subparsers) -> None:
    """Add the ``sweep`` subcommand (not yet available)."""
