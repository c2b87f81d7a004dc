"""The jump-to-a-height policy the CasADi jump optimisers share (docs/optimiser.md, "Jump to a
height"): :func:`solve_target_apex`.

Both :class:`~qddleg_core.optimisation.knee_extensor.KneeExtensorOptimiser` and
:class:`~qddleg_core.optimisation.detailed_leg.DetailedLegOptimiser` plan a jump to a requested
apex the same way; only their NLP runs, their Joule-heat proxy and their plan records differ,
and they pass those in.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import numpy as np

from qddleg_core.optimisation._warm_start import (
    WARM_START_MAX_ITERATIONS,
    SolveOutcome,
    WarmStart,
)
from qddleg_core.plan import JumpPlan

APEX_TOLERANCE_M = 1e-6
"""A target apex within this of the highest feasible apex is that maximum (m): its plan is the
maximum-height plan, no target solve (the equality would sit on the edge of the feasible set)."""

PlanBuilder = Callable[[np.ndarray, bool, str, int, float, dict[str, float]], JumpPlan]
"""``(x, success, status, iterations, elapsed_s, extras) -> JumpPlan`` at the solve's limits."""


def target_infeasible_reason(
    target_apex_m: float, lowest_apex_m: float, highest_apex_m: float
) -> str | None:
    """Why a target apex cannot be planned at these limits, or None if it is in range.

    The range is ``(lowest, highest]``: ``highest`` is the maximum-height plan's apex, ``lowest``
    the hip height with the leg at its extension limit (a lower apex does not lift the foot off
    the ground: no jump; see docs/optimiser.md).
    """
    if target_apex_m > highest_apex_m + APEX_TOLERANCE_M:
        return (
            f"target apex {target_apex_m:.6f} m is above the highest feasible apex "
            f"{highest_apex_m:.6f} m at these limits"
        )
    if target_apex_m <= lowest_apex_m:
        return (
            f"target apex {target_apex_m:.6f} m is not above the extended leg's hip height "
            f"{lowest_apex_m:.6f} m (the foot would not leave the ground); feasible apexes are "
            f"above that, up to the highest feasible apex {highest_apex_m:.6f} m"
        )
    return None


def solve_target_apex(
    target_apex_m: float,
    limits: tuple[float, ...],
    *,
    fresh_maximum: bool,
    solve_maximum: Callable[[], JumpPlan],
    current_maximum: Callable[[], WarmStart | None],
    previous_target: WarmStart | None,
    lowest_apex_m: float,
    run_target: Callable[[np.ndarray, bool], SolveOutcome],
    cold_guess: Callable[[], np.ndarray],
    joule_heat: Callable[[np.ndarray], float],
    make_plan: PlanBuilder,
) -> tuple[JumpPlan, WarmStart | None]:
    """Jump to ``target_apex_m`` with the least Joule heat at ``limits``.

    The maximum-height solution at exactly these limits (``current_maximum()``, the optimiser's
    previous success) is reused unless ``fresh_maximum`` (a warm-start plan was given) or it was
    solved at other limits; then ``solve_maximum()`` solves it (with the optimiser's warm-start
    policy). A target above its apex (by more than :data:`APEX_TOLERANCE_M`) or not above
    ``lowest_apex_m`` (the extended leg's hip height) gives ``success=False`` with the reason
    naming the highest feasible apex (``extras["highest_feasible_apex_m"]``,
    ``extras["target_infeasible"]`` 1). A target within ``APEX_TOLERANCE_M`` of the maximum
    returns the maximum's plan. Otherwise the target NLP (apex == target, objective the
    Joule-heat proxy) runs from ``previous_target`` if it was solved at these limits, else from
    the maximum (``run_target(x, True)``). If that fails or takes more than
    ``WARM_START_MAX_ITERATIONS`` (it wandered far), ``run_target(cold_guess(), False)`` is run
    too (``cold_checked`` 1) and the success with the lower Joule heat is returned.

    Returns:
        The plan, and the target solution to keep as the next ``previous_target`` (None: keep
        the old one).
    """
    start = time.perf_counter()
    iterations = 0
    maximum_start = current_maximum()
    if fresh_maximum or maximum_start is None or maximum_start.limits != limits:
        maximum = solve_maximum()
        iterations += maximum.iterations
        if not maximum.success:
            failed = dataclasses.replace(
                maximum,
                status=f"maximum-height solve failed: {maximum.status}",
                solve_time_s=time.perf_counter() - start,
                extras={**maximum.extras, "target_apex_m": target_apex_m},
            )
            return failed, None
        maximum_start = current_maximum()
    assert maximum_start is not None
    highest = maximum_start.h_max_m
    extras = {
        "target_apex_m": target_apex_m,
        "highest_feasible_apex_m": highest,
        "warm_started": 0.0,
        "cold_checked": 0.0,
    }
    reason = target_infeasible_reason(target_apex_m, lowest_apex_m, highest)
    if reason is not None or target_apex_m >= highest - APEX_TOLERANCE_M:
        plan = make_plan(
            maximum_start.x,
            reason is None,
            reason or "Solve_Succeeded",
            iterations,
            time.perf_counter() - start,
            {**extras, "target_infeasible": float(reason is not None)},
        )
        return plan, None
    near = previous_target
    if near is None or near.limits != limits:
        near = maximum_start
    outcome = run_target(near.x, True)
    iterations += outcome.iterations
    if not outcome.success or outcome.iterations > WARM_START_MAX_ITERATIONS:
        cold = run_target(cold_guess(), False)
        iterations += cold.iterations
        extras["cold_checked"] = 1.0
        if cold.success and (
            not outcome.success or joule_heat(cold.x) <= joule_heat(outcome.x) + 1e-12
        ):
            outcome = cold
    extras["warm_started"] = float(outcome.success and outcome.warm)
    kept = WarmStart(outcome.x, None, None, limits, target_apex_m) if outcome.success else None
    plan = make_plan(
        outcome.x,
        outcome.success,
        outcome.status,
        iterations,
        time.perf_counter() - start,
        {**extras, "target_infeasible": 0.0},
    )
    return plan, kept
