"""Optional dependencies: one way to import them and to say which extra installs them."""

from __future__ import annotations

import importlib

from ..errors import MissingDependencyError

__all__ = ["require", "EXTRAS"]

#: extra of pkmstiff: what it is for
EXTRAS = {"fea": "link FEA", "plot": "plots", "dask": "distributed sweeps", "fast": "compiled kernels"}


def require(module: str, extra: str, what: str, *, package: str | None = None,
            error=MissingDependencyError):
    """Import and return ``module``, or raise ``error`` (a :class:`MissingDependencyError`)
    saying that ``what`` needs ``package`` (default: the module's top-level name) and that
    ``pip install 'pkmstiff[extra]'`` installs it."""
    try:
        return importlib.import_module(module)
    except ImportError:
        package = package or module.split(".")[0]
        raise error(f"{what} needs {package}, which is not installed: "
                    f"pip install 'pkmstiff[{extra}]' (or pip install {package})",
                    extra=extra, package=package) from None
