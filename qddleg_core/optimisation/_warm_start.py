"""The warm-start policy the CasADi jump optimisers share (see ``docs/optimiser.md``).

The jump NLP is not convex: besides the optimum the cold start finds, it has other local optima
(a long slow push from a shallower crouch, or which nodes carry the torque peak). IPOPT is a
local method, and a warm start from a solution (with its multipliers, ``mu_init`` 1e-6 and tiny
bound pushes) stays in that solution's basin. So a solution warm-starts a later solve only if

* it was a success (a failure is never a start),
* it was solved at *nearby* limits: every limit within a factor ``limit_ratio`` (default
  :data:`WARM_START_LIMIT_RATIO`) of the requested one; otherwise the solve starts cold, which
  gives bit for bit the result of a freshly built optimiser;

and a warm result is checked by a cold solve (the better of the two is returned, the cold one on
a tie) if it failed, took more than :data:`WARM_START_MAX_ITERATIONS` iterations (it wandered far
from its start), or is worse than its start although every limit only grew (the start is then
still feasible, so that result is provably not the optimum).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

WARM_START_LIMIT_RATIO = 1.25
"""Default largest factor between a warm start's limits and the requested ones. The thesis
grid's neighbours are 6-7 % apart; the poisoned starts of issue 12 were 100-1e5 x apart."""

WARM_START_MAX_ITERATIONS = 40
"""A warm solve needing more iterations than this is checked by a cold solve. Measured at N = 50:
warm solves between thesis-grid neighbours take 5-17 iterations, cold solves 25-65."""

COLD_START_NAMES: tuple[str, ...] = ("default", "late_push", "shallow_crouch")
"""Names of the deterministic cold starts, by index (``plan.extras["start"]``; see
``KneeExtensorOptimiser.cold_guesses``). ``extras["start"] = -1`` is a warm start."""


def start_name(index: float | None) -> str:
    """The name of ``extras["start"]``: a cold start's name, ``"warm"`` (-1) or ``"unknown"``."""
    if index is None or not math.isfinite(index):
        return "unknown"
    if int(index) == -1:
        return "warm"
    if 0 <= int(index) < len(COLD_START_NAMES):
        return COLD_START_NAMES[int(index)]
    return "unknown"


WARM_IPOPT_OPTIONS: dict[str, float | str] = {
    "ipopt.warm_start_init_point": "yes",
    "ipopt.warm_start_bound_push": 1e-9,
    "ipopt.warm_start_bound_frac": 1e-9,
    "ipopt.warm_start_slack_bound_frac": 1e-9,
    "ipopt.warm_start_slack_bound_push": 1e-9,
    "ipopt.warm_start_mult_bound_push": 1e-9,
    "ipopt.mu_init": 1e-6,
}
"""IPOPT options of a warm solve from a previous optimum with its multipliers (the knee
extensor's warm instance, and the detailed leg's ``solver="fast"``): start at the point, tiny
bound pushes, a small initial barrier parameter."""

MONOTONE_TOLERANCE_M = 1e-7
"""Slack (m) of the check that a warm result is not below its start when the limits only grew."""


def limits_near(start: Sequence[float], requested: Sequence[float], ratio: float) -> bool:
    """Whether every limit of ``requested`` is within a factor ``ratio`` of ``start``'s.

    Limits must be finite and positive; ``ratio = 1`` accepts only identical limits.
    """
    if len(start) != len(requested):
        return False
    bound = math.log(ratio) + 1e-12
    for a, b in zip(start, requested):
        if not (math.isfinite(a) and math.isfinite(b) and a > 0.0 and b > 0.0):
            return False
        if abs(math.log(b / a)) > bound:
            return False
    return True


def limits_grew(start: Sequence[float], requested: Sequence[float]) -> bool:
    """Whether no limit of ``requested`` is below ``start``'s (the start stays feasible)."""
    return len(start) == len(requested) and all(b >= a for a, b in zip(start, requested))


@dataclass(frozen=True, eq=False)
class WarmStart:
    """A successful optimum kept to warm-start a later solve.

    Attributes:
        x: Decision vector.
        lam_x: IPOPT's bound multipliers (None if unknown, e.g. for a plan from elsewhere).
        lam_g: IPOPT's constraint multipliers (None if unknown).
        limits: The limits it was solved with (all positive; compared by :func:`limits_near`).
        h_max_m: Its objective, the apex height (m).
    """

    x: np.ndarray
    lam_x: np.ndarray | None
    lam_g: np.ndarray | None
    limits: tuple[float, ...]
    h_max_m: float

    def multipliers(self) -> dict[str, np.ndarray]:
        """``lam_x0`` / ``lam_g0`` for IPOPT (empty if unknown)."""
        if self.lam_x is None or self.lam_g is None:
            return {}
        return {"lam_x0": self.lam_x, "lam_g0": self.lam_g}

    def is_solution(self, x: np.ndarray) -> bool:
        """Whether ``x`` is this start's decision vector (then its multipliers belong to it)."""
        return self.x.shape == x.shape and bool(np.array_equal(self.x, x))


@dataclass(frozen=True, eq=False)
class SolveOutcome:
    """One IPOPT run: its solution, multipliers, status and objective."""

    x: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    success: bool
    status: str
    iterations: int
    h_max_m: float
    warm: bool

    def at_least_as_good_as(self, other: SolveOutcome) -> bool:
        """Success beats failure; between successes the higher apex (a tie counts)."""
        if not self.success:
            return not other.success
        return not other.success or self.h_max_m >= other.h_max_m - 1e-12

    def needs_cold_check(
        self,
        start: WarmStart,
        limits_grew: bool,
        max_iterations: int | None = WARM_START_MAX_ITERATIONS,
    ) -> bool:
        """Whether this warm result must be compared with a cold solve (module doc).

        Args:
            start: The warm start it came from.
            limits_grew: Whether the start is still feasible under the new limits (every limit
                only grew), so that the result must not be below it.
            max_iterations: More iterations than this trigger the check (None: never).
        """
        if not self.success:
            return True
        if max_iterations is not None and self.iterations > max_iterations:
            return True
        return limits_grew and self.h_max_m < start.h_max_m - MONOTONE_TOLERANCE_M


def run_ipopt(
    solver: Any,
    x0: np.ndarray,
    params: np.ndarray,
    bounds: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    target_apex_m: float,
    apex_of: Callable[[np.ndarray], float],
    warm: bool,
    multipliers: dict[str, np.ndarray] | None = None,
) -> SolveOutcome:
    """One IPOPT run of a jump NLP (CasADi ``nlpsol`` whose parameters end with the heat
    weight) from ``x0`` clipped into ``bounds = (lbx, ubx, lbg, ubg)``: a target > 0 (its
    bounds already fixed in ``lbg``/``ubg`` by the caller) sets the heat weight 1, so the run
    minimises the Joule-heat proxy instead of maximising the apex. ``apex_of(x)`` gives a
    success's apex (NaN on failure)."""
    lbx, ubx, lbg, ubg = bounds
    result = solver(
        x0=np.clip(x0, lbx, ubx),
        p=np.append(params, 1.0 if target_apex_m > 0.0 else 0.0),  # [..., heat_weight]
        lbx=lbx,
        ubx=ubx,
        lbg=lbg,
        ubg=ubg,
        **(multipliers or {}),
    )
    stats = solver.stats()
    x_opt = np.asarray(result["x"]).reshape(-1)
    success = bool(stats.get("success", False))
    return SolveOutcome(
        x=x_opt,
        lam_x=np.asarray(result["lam_x"]).reshape(-1),
        lam_g=np.asarray(result["lam_g"]).reshape(-1),
        success=success,
        status=str(stats.get("return_status", "unknown")),
        iterations=int(stats.get("iter_count", 0)),
        h_max_m=apex_of(x_opt) if success else math.nan,
        warm=warm,
    )
