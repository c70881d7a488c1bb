"""Stiffness parameters from measurements (paper section 4.1, and beyond it).

Two tools, documented in ``docs/identification.md``:

1. **Actuator stiffness from static load experiments** (paper 4.1): :func:`fit_actuator_stiffness`
   fits ``deflection = c * load (+ offset)`` by linear regression and returns the stiffness
   ``k = 1 / c`` with standard errors, confidence intervals, residuals and R^2;
   :func:`fit_compliance_matrix` fits a 6x6 compliance ``t = C w`` from N >= 6 (wrench, twist)
   pairs. :func:`plot_residuals` draws a residual plot (needs matplotlib: ``pkmstiff[plot]``).

2. **Identification of selected parameters of a robot file**: :func:`identify` changes numbers of the
   robot file's parsed YAML (addressed by paths like ``springs.leg.scale`` or
   ``chains[0].elements[0].stiffness``), rebuilds the robot with
   :func:`pkmstiff.robotfile.robot_from_dict` and fits them by nonlinear least squares
   (``scipy.optimize.least_squares``, in log-parameters by default so they stay positive) to measured
   Cartesian compliance matrices (or some of their 3x3 blocks) or (wrench, displacement) pairs at
   several postures. The result reports the fitted values with standard errors and confidence
   intervals from the Jacobian at the optimum, the correlation matrix, an identifiability
   diagnostic, the residual at each posture and the fitted robot (writable back to YAML).
   ``identify(targets=[(robot, measurements), ...], parameters=...)`` fits several robots at once
   (each with its own file and measurements), with parameters shared by all of them, private to
   some (``Parameter.robots``, ``"NAME:path"``) or with per-robot paths and factors.

The modules, in the order a fit uses them:

- :mod:`.regression` -- the linear fits of static load experiments (one actuator, a 6x6 compliance);
- :mod:`.measurements` -- measurement objects; :mod:`.readers` -- the measurements file and the CSV;
- :mod:`.places` -- the numbers of a robot dict addressed by parameter paths (get, set, mirror);
- :mod:`.targets` -- the robots of a fit; :mod:`.parameters` -- parameters, places, start values,
  the optimizer's coordinates; :mod:`.problem` -- one robot's residuals as a function of them;
- :mod:`.fit` -- :func:`identify`; :mod:`.statistics` -- t quantiles, identifiability, covariance,
  estimates; :mod:`.results` -- the result objects; :mod:`.reporter` -- progress;
  :mod:`.plots` -- residual plots.

Nothing here imports matplotlib unless a plot is asked for.
"""

from __future__ import annotations

from .._util.jsonconv import jsonable as _jsonable  # noqa: F401  (paper imports it from here)
from ..errors import MeasurementError, MissingDependencyError
from ..robotdict import parse_path
from .fit import FTOL, GTOL, X_SCALE, XTOL, identify  # noqa: F401  (the fit's tolerances)
from .measurements import (BLOCKS, COMPONENTS, ComplianceMeasurement,  # noqa: F401
                           LoadMeasurement, compliance_measurement, load_measurement)
from .parameters import Parameter
from .parameters import as_parameter as _as_parameter  # noqa: F401  (the CLI imports it)
from .places import get_value, set_value
from .plots import plot_residuals
from .readers import (MEASUREMENTS_FORMAT, load_measurements,  # noqa: F401
                      measurements_from_list, read_load_csv)
from .regression import ActuatorFit, ComplianceFit, fit_actuator_stiffness, fit_compliance_matrix
from .reporter import Reporter as _Reporter  # noqa: F401  (tests import it from here)
from .results import IdentificationResult, MeasurementResidual, ParameterEstimate, TargetFit
from .targets import Target

__all__ = [
    "MeasurementError",
    "MissingDependencyError",
    "ActuatorFit",
    "fit_actuator_stiffness",
    "read_load_csv",
    "ComplianceFit",
    "fit_compliance_matrix",
    "plot_residuals",
    "parse_path",
    "get_value",
    "set_value",
    "Parameter",
    "ComplianceMeasurement",
    "LoadMeasurement",
    "compliance_measurement",
    "load_measurement",
    "measurements_from_list",
    "load_measurements",
    "ParameterEstimate",
    "MeasurementResidual",
    "IdentificationResult",
    "Target",
    "TargetFit",
    "identify",
    "BLOCKS",
]
