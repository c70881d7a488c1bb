"""Residual plots of the fits (needs matplotlib: ``pip install 'pkmstiff[plot]'``; imported only
when a plot is drawn, through matplotlib's object API: no pyplot, no global backend change)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._util.optional import require
from ..errors import InputError, MeasurementError
from .measurements import COMPONENTS
from .regression import ActuatorFit, ComplianceFit
from .results import IdentificationResult

__all__ = ["plot_residuals"]


def _figure(nrows=1, ncols=1, size=(7.0, 5.0)):
    """A matplotlib Figure on an Agg canvas and its (nrows, ncols) axes."""
    agg = require("matplotlib.backends.backend_agg", "plot", "plotting", package="matplotlib")
    figure = require("matplotlib.figure", "plot", "plotting", package="matplotlib")
    fig = figure.Figure(figsize=size)
    agg.FigureCanvasAgg(fig)
    return fig, fig.subplots(nrows, ncols, squeeze=False)


def plot_residuals(fit, path, *, title: str | None = None) -> Path:
    """Residual plot of a fit, written to ``path`` (format from the extension: .png, .pdf, .svg).

    ``fit`` is an :class:`ActuatorFit` (data with the fitted line above, residuals against the load
    below with +-2 s bands), a :class:`ComplianceFit` (residuals of each twist component against the
    experiment index) or an :class:`IdentificationResult` (relative residual entries of each
    measurement). Uses matplotlib's object API (no pyplot, no global backend change).

    Raises
    ------
    MissingDependencyError
        matplotlib is not installed (``pip install 'pkmstiff[plot]'``).
    """
    path = Path(path)
    if isinstance(fit, ActuatorFit):
        fig = _actuator(fit, title)
    elif isinstance(fit, ComplianceFit):
        fig = _compliance(fit, title)
    elif isinstance(fit, IdentificationResult):
        fig = _identification(fit, title)
    else:
        raise InputError(f"plot_residuals expects an ActuatorFit, ComplianceFit or "
                         f"IdentificationResult, got {type(fit).__name__}", argument="fit")
    fig.tight_layout()
    try:
        fig.savefig(path)
    except (OSError, ValueError) as exc:
        raise MeasurementError(f"cannot write the plot: {exc}", file=str(path)) from None
    return path


def _actuator(fit, title):
    """Data and fitted line above, residuals against the load with +-2 s bands below."""
    fig, ax = _figure(2, 1, (7.0, 6.0))
    top, bottom = ax[0, 0], ax[1, 0]
    order = np.argsort(fit.loads)
    top.plot(fit.loads, fit.deflections, "o", label="measured")
    top.plot(fit.loads[order], fit.fitted[order], "-",
             label=f"fit: k = {fit.stiffness:.4g} ± {fit.stiffness_std_error:.2g}")
    top.set_ylabel("deflection")
    top.legend(loc="best")
    top.grid(True, alpha=0.3)
    bottom.axhline(0.0, color="k", lw=0.8)
    for sgn in (-2, 2):
        bottom.axhline(sgn * fit.residual_std, color="0.5", ls="--", lw=0.8)
    bottom.plot(fit.loads, fit.residuals, "o")
    bottom.set_xlabel("load")
    bottom.set_ylabel("residual (±2 s dashed)")
    bottom.grid(True, alpha=0.3)
    fig.suptitle(title or "actuator stiffness: static load experiment")
    return fig


def _compliance(fit, title):
    """The residuals of each twist component against the experiment index (3 x 2 panels)."""
    fig, ax = _figure(3, 2, (9.0, 7.0))
    n = np.arange(1, len(fit.residuals) + 1)
    for j in range(6):
        a = ax[j % 3, j // 3]
        a.axhline(0.0, color="k", lw=0.8)
        a.plot(n, fit.residuals[:, j], "o")
        a.set_ylabel(f"{COMPONENTS[j]} residual")
        a.grid(True, alpha=0.3)
    for a in ax[-1]:
        a.set_xlabel("experiment")
    fig.suptitle(title or "6x6 compliance fit: residuals")
    return fig


def _identification(fit, title):
    """The weighted relative residual entries of each measurement, one column per measurement."""
    fig, ax = _figure(1, 1, (8.0, 4.5))
    a = ax[0, 0]
    a.axhline(0.0, color="k", lw=0.8)
    for i, m in enumerate(fit.residuals):
        a.plot(np.full(len(m.entries), i), m.entries, "o", alpha=0.7)
    a.set_xticks(range(len(fit.residuals)))
    several = len(fit.targets) > 1
    a.set_xticklabels([f"{m.target}: {m.name}" if several else m.name for m in fit.residuals],
                      rotation=30, ha="right")
    a.set_ylabel("relative residual (weighted)")
    a.grid(True, alpha=0.3)
    fig.suptitle(title or f"identification: rms relative residual {fit.rms:.3g}")
    return fig
