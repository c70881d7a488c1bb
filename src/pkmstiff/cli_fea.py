"""The ``pkmstiff link-fea`` command (FEA-based link stiffness identification)."""


def register(subparsers) -> None:
    """Add the ``link-fea`` subcommand (not yet available)."""
