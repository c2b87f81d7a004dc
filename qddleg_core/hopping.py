"""Repeated hopping: the measured apex-to-apex return map (thesis chapter 3), ROS-free.

Chapter 3 linearises the Poincare map of a periodic orbit: perturbations of the state at the
section propagate through the monodromy matrix, and the orbit is stable when its eigenvalues
lie inside the unit circle. On the stand the section is the apex of the carriage (rail velocity
zero in flight) and the measured coordinate is the apex height ``x_n`` of hop ``n``. The other
apex coordinates (joint angles and speeds) are held by the flight PD and have settled by the
apex, so the map is, to measurement accuracy, one-dimensional: ``x_{n+1} = P(x_n)``.

* :func:`hop_apexes`: every hop's apex from the recorded (or live) ground-force and joint-state
  streams, through :func:`qddleg_core.jump_metrics.analyse` -- the project's one contact
  detector (:class:`qddleg_core.contact.ContactDetector`) and the same per-flight apex (the
  largest rail position between take-off and touch-down) ``qddleg jump`` and the force logger
  report.
* :func:`apex_pairs`: the pairs ``(x_n, x_{n+1})`` of consecutive hops.
* :func:`fit_return_map`: the fitted linearisation ``x_{n+1} = x* + lambda (x_n - x*)`` by least
  squares on the pairs (the perturbation's decay is what the fit sees), with the standard errors
  and confidence intervals of the slope ``lambda`` (the map's eigenvalue) and of the fixed point
  ``x* = b / (1 - lambda)`` (delta method), and the verdict (``|lambda| < 1``: stable).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from qddleg_core.contact import ContactConfig
from qddleg_core.errors import ConfigError
from qddleg_core.jump_metrics import JumpMetrics, analyse

FloatArray = NDArray[np.float64]

__all__ = [
    "HopRun",
    "ReturnMapFit",
    "apex_pairs",
    "fit_return_map",
    "hop_apexes",
    "kicked_pairs",
]


def hop_apexes(
    wrench_time_s: Sequence[float] | FloatArray,
    force_z_n: Sequence[float] | FloatArray,
    state_time_s: Sequence[float] | FloatArray,
    rail_position_m: Sequence[float] | FloatArray,
    rail_velocity_m_s: Sequence[float] | FloatArray,
    config: ContactConfig | None = None,
) -> tuple[FloatArray, list[JumpMetrics]]:
    """Apex height of every complete hop (take-off then touch-down) in the streams.

    Returns:
        ``(apexes, flights)``: the apex heights (m, the largest rail position of each flight,
        in hop order) and the per-flight metrics they come from.
    """
    flights = analyse(
        wrench_time_s, force_z_n, state_time_s, rail_position_m, rail_velocity_m_s,
        config=config,
    )
    apexes = np.array([flight.apex_m for flight in flights], dtype=float)
    return apexes, flights


def apex_pairs(
    apexes: Sequence[float] | FloatArray, skip: int = 0, exclude: Sequence[int] = ()
) -> tuple[FloatArray, FloatArray]:
    """``(x_n, x_{n+1})`` for consecutive apexes from hop ``skip`` on (0-based), NaN hops
    dropped, and the pairs whose first apex has an index in ``exclude`` (0-based: a hop whose
    thrust was kicked is an input, not the map)."""
    values = np.asarray(apexes, dtype=float)
    index = np.arange(values.size - 1)
    x, y = values[:-1], values[1:]
    keep = np.isfinite(x) & np.isfinite(y) & (index >= int(skip))
    keep &= ~np.isin(index, np.asarray(list(exclude), dtype=int))
    return x[keep], y[keep]


def kicked_pairs(hops: int, every: int) -> list[int]:
    """The pair indices :func:`apex_pairs` should exclude when the controller kicked the thrust
    every ``every`` hops (``hop_kick_every``): the kick follows apex ``k every`` (1-based), so
    the pair starting at 0-based apex ``k every - 1``."""
    if every <= 0:
        return []
    return [k * every - 1 for k in range(1, hops // every + 1)]


@dataclass(frozen=True)
class ReturnMapFit:
    """The fitted linear return map ``x_{n+1} = intercept + slope x_n``.

    Attributes:
        slope: ``lambda``, the eigenvalue of the linearised map.
        intercept_m: ``b`` (m).
        fixed_point_m: ``x* = b / (1 - lambda)`` (m).
        slope_standard_error: Standard error of ``lambda`` (least squares).
        fixed_point_standard_error_m: Standard error of ``x*`` (delta method, with the
            covariance of ``(b, lambda)``).
        slope_interval: ``confidence`` interval of ``lambda`` (Student t, ``pairs - 2`` dof).
        fixed_point_interval_m: The same for ``x*``.
        residual_rms_m: RMS of the fit's residuals (m).
        pairs: Number of pairs fitted.
        spread_m: Range of the ``x_n`` fitted (m): the perturbation the fit has seen.
        confidence: Confidence level of the intervals.
    """

    slope: float
    intercept_m: float
    fixed_point_m: float
    slope_standard_error: float
    fixed_point_standard_error_m: float
    slope_interval: tuple[float, float]
    fixed_point_interval_m: tuple[float, float]
    residual_rms_m: float
    pairs: int
    spread_m: float
    confidence: float = 0.95

    @property
    def verdict(self) -> str:
        """``stable`` (``|lambda| < 1``), ``unstable`` or ``marginal`` (the interval holds 1
        in modulus on both sides)."""
        low, high = self.slope_interval
        if max(abs(low), abs(high)) < 1.0:
            return "stable"
        if low > 1.0 or high < -1.0:
            return "unstable"
        return "stable" if abs(self.slope) < 1.0 else "unstable"

    @property
    def stable(self) -> bool:
        """The slope lies inside the unit circle."""
        return abs(self.slope) < 1.0

    def as_dict(self) -> dict[str, object]:
        """JSON-ready mapping."""
        return {
            "slope": self.slope,
            "intercept_m": self.intercept_m,
            "fixed_point_m": self.fixed_point_m,
            "slope_standard_error": self.slope_standard_error,
            "fixed_point_standard_error_m": self.fixed_point_standard_error_m,
            "slope_interval": list(self.slope_interval),
            "fixed_point_interval_m": list(self.fixed_point_interval_m),
            "residual_rms_m": self.residual_rms_m,
            "pairs": self.pairs,
            "spread_m": self.spread_m,
            "confidence": self.confidence,
            "verdict": self.verdict,
        }


def fit_return_map(
    apexes: Sequence[float] | FloatArray,
    skip: int = 0,
    confidence: float = 0.95,
    min_spread_m: float = 1e-6,
    exclude: Sequence[int] = (),
) -> ReturnMapFit:
    """Least-squares line through the apex pairs from hop ``skip`` on (without the pairs in
    ``exclude``, see :func:`apex_pairs`).

    Raises:
        ConfigError: Fewer than 3 pairs, or the ``x_n`` spread less than ``min_spread_m`` (no
            perturbation to decay: the slope is not observable).
    """
    if not 0.0 < confidence < 1.0:
        raise ConfigError("confidence", f"must be within (0, 1), got {confidence}")
    x, y = apex_pairs(apexes, skip, exclude)
    n = int(x.size)
    if n < 3:
        raise ConfigError("apexes", f"need at least 3 apex pairs to fit, got {n}")
    spread = float(np.max(x) - np.min(x))
    if spread < min_spread_m:
        raise ConfigError(
            "apexes", f"the apexes spread {spread:.3g} m: no perturbation, slope not observable"
        )
    design = np.column_stack([np.ones(n), x])
    coefficients, *_ = np.linalg.lstsq(design, y, rcond=None)
    intercept, slope = float(coefficients[0]), float(coefficients[1])
    residuals = y - design @ coefficients
    dof = n - 2
    sigma2 = float(residuals @ residuals) / dof if dof > 0 else math.nan
    covariance = sigma2 * np.linalg.inv(design.T @ design)
    slope_se = math.sqrt(max(float(covariance[1, 1]), 0.0))
    fixed = intercept / (1.0 - slope) if slope != 1.0 else math.nan
    # x* = b / (1 - l): gradient (1 / (1 - l), b / (1 - l)^2)
    gradient = np.array([1.0 / (1.0 - slope), intercept / (1.0 - slope) ** 2])
    fixed_se = math.sqrt(max(float(gradient @ covariance @ gradient), 0.0))
    t = float(stats.t.ppf(0.5 + confidence / 2.0, dof)) if dof > 0 else math.inf
    return ReturnMapFit(
        slope=slope,
        intercept_m=intercept,
        fixed_point_m=fixed,
        slope_standard_error=slope_se,
        fixed_point_standard_error_m=fixed_se,
        slope_interval=(slope - t * slope_se, slope + t * slope_se),
        fixed_point_interval_m=(fixed - t * fixed_se, fixed + t * fixed_se),
        residual_rms_m=float(np.sqrt(np.mean(residuals**2))),
        pairs=n,
        spread_m=spread,
        confidence=confidence,
    )


class HopRun:
    """Live return map: the flights of one hopping run, fitted as they come.

    A flight belongs to the current run when its take-off follows the previous flight's
    touch-down within ``max_stance_s`` (a hop's stance is tens of milliseconds; a jump, a stand
    and another jump start a new run). Used by the force logger for ``/qddleg/jump_metrics``.

    Args:
        max_stance_s: Longest stance between two hops of one run (s).
        min_hops: Flights a run needs before it is fitted.
        max_hops: Flights kept (the newest).
    """

    def __init__(self, max_stance_s: float = 0.5, min_hops: int = 4, max_hops: int = 500) -> None:
        self.max_stance_s = max_stance_s
        self.min_hops = max(int(min_hops), 4)
        self.max_hops = max(int(max_hops), self.min_hops)
        self.apexes: list[float] = []
        self._touchdown_s = -math.inf

    def add(self, flight: JumpMetrics) -> ReturnMapFit | None:
        """Add a completed flight; returns the run's fit once it has ``min_hops`` flights
        (None before, or when the fit is not possible)."""
        if flight.takeoff_s - self._touchdown_s > self.max_stance_s:
            self.apexes = []
        self._touchdown_s = flight.touchdown_s
        self.apexes.append(float(flight.apex_m))
        del self.apexes[: -self.max_hops]
        if len(self.apexes) < self.min_hops:
            return None
        try:
            return fit_return_map(self.apexes)
        except ConfigError:
            return None
