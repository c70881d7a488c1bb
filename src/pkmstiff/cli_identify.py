"""The ``pkmstiff identify`` commands (stiffness parameter identification)."""


def register(subparsers) -> None:
    """Add the identification subcommands (not yet available)."""
