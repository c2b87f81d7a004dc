"""The Poincare map of hopping by shooting the pybullet stand itself (thesis chapter 3).

Why shooting, not an extended reduced model: the leg that hops is the simulated stand -- link
masses, the foot sphere rolling on pybullet's rigid contact, the actuator envelope, the
bridge's 4 kHz drive law and the controller's 1 kHz supervisor with its contact detector. A
reduced model extended by each of these would still be a second model to disagree with. The
prediction here runs *the same code*: the project's :class:`~qddleg_core.controller.
JumpController` (the hopping law, phases, contact detector), the bridge's
:class:`~qddleg_core.bridge_logic.SetpointScheduler` and the pybullet backend, stepped exactly
as the lockstep bridge steps them (state published at t, the controller's answer to it applied
from t on, one publish period of physics, repeat), with no ROS in between.

The section is the apex (rail velocity turning negative in flight). The map's coordinate is the
apex height ``x``; at an apex the carriage is moved to ``x`` (rail velocity 0, joints as they
are: held by the flight PD, they have settled) before the controller sees the state, and the
next apex is ``P(x)``. One run evaluates ``P`` at a chosen ``x`` every hop, so:

* :meth:`HopShooter.calibrate_thrust`: the thrust ``F0`` whose fixed point is the commanded
  apex ``A`` (secant on ``P(A; F0) - A``; with the apex feedback ``F = F0 + k (A - x)`` the
  fixed point stays ``A`` for every gain ``k``);
* :meth:`HopShooter.fixed_point`: Newton on ``P(x) - x`` with the finite-difference slope;
* :meth:`HopShooter.eigenvalue`: ``(P(x* + d) - P(x* - d)) / 2d``, the 1x1 monodromy matrix.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from qddleg_core.bridge_logic import SetpointScheduler
from qddleg_core.clock import monotonic_s
from qddleg_core.controller import ControllerConfig, JumpController, Phase
from qddleg_core.errors import ConfigError
from qddleg_core.leg import LegDescription
from qddleg_core.simulation.pybullet_backend import create_backend

DEFAULT_STEP_M = 0.02
"""Half-range of the apex perturbations the slope is fitted over (m)."""


class ShootingError(RuntimeError):
    """The simulated hop did not reach the next apex (fell, damping, timeout)."""


@dataclass(frozen=True)
class HopPrediction:
    """The shot map at the commanded apex.

    Attributes:
        apex_m: Commanded apex ``A`` (m).
        thrust_n: The calibrated thrust ``F0`` (N) whose fixed point is ``A``.
        apex_gain_n_per_m: The apex feedback gain ``k`` it was computed for.
        fixed_point_m: ``x*`` found by Newton (m).
        eigenvalue: ``dP/dx`` at ``x*`` by central differences.
        step_m: The finite-difference step (m).
        residual_m: ``|P(x*) - x*|`` (m).
        evaluations: Hops shot.
    """

    apex_m: float
    thrust_n: float
    apex_gain_n_per_m: float
    fixed_point_m: float
    eigenvalue: float
    step_m: float
    residual_m: float
    evaluations: int

    @property
    def verdict(self) -> str:
        """``stable`` when ``|eigenvalue| < 1``."""
        return "stable" if abs(self.eigenvalue) < 1.0 else "unstable"

    def as_dict(self) -> dict[str, object]:
        """JSON-ready mapping."""
        return {
            "apex_m": self.apex_m,
            "thrust_n": self.thrust_n,
            "apex_gain_n_per_m": self.apex_gain_n_per_m,
            "fixed_point_m": self.fixed_point_m,
            "eigenvalue": self.eigenvalue,
            "step_m": self.step_m,
            "residual_m": self.residual_m,
            "evaluations": self.evaluations,
            "verdict": self.verdict,
            "method": "shooting the pybullet stand (controller, scheduler, backend in lockstep)",
        }


class HopShooter:
    """The stand, the bridge's scheduler and the controller in lockstep, without ROS.

    Args:
        leg: The stand's leg description.
        config: The controller's configuration (the node's, ``config/controller.yaml``).
        bridge_parameters: The sim bridge's parameters (``config/sim_bridge.yaml``: physics
            rate, contact, solver iterations, reflected inertia).
        publish_rate_hz: The bridge's publish rate (one controller step per period).
    """

    def __init__(
        self,
        leg: LegDescription,
        config: ControllerConfig,
        bridge_parameters: Mapping[str, Any] | None = None,
        publish_rate_hz: float = 1000.0,
    ) -> None:
        if not math.isfinite(publish_rate_hz) or publish_rate_hz <= 0.0:
            raise ConfigError("publish_rate_hz", f"must be > 0, got {publish_rate_hz}")
        self.leg = leg
        self.backend = create_backend(dict(bridge_parameters or {}), leg)
        self.scheduler = SetpointScheduler()
        self.controller = JumpController(leg, config)
        self.period_s = 1.0 / publish_rate_hz
        self.evaluations = 0
        self._target: float | None = None

    def close(self) -> None:
        """Release the physics server."""
        self.backend.close()

    def __enter__(self) -> HopShooter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- lockstep ----------------------------------------------------------------------

    def tick(self) -> None:
        """One lockstep period: the controller answers the newest state, physics advances."""
        state, wrench = self.backend.read()
        controller = self.controller
        if self._target is not None and controller.awaiting_apex:
            if float(state.velocity[0]) <= 0.0:
                # the apex: the carriage to the section's chosen coordinate
                self._move_carriage(self._target)
                controller.forget_flight_apex()
                self._target = None
                state, wrench = self.backend.read()
        now = self.backend.now_s()
        # the bridge publishes the state, then the wrench: the node steps on the state with the
        # wrenches up to the previous period, and takes this one into the detector after
        result = controller.step(state)
        controller.add_wrench(wrench)
        if result.trajectory is not None:
            self.scheduler.submit(result.trajectory, now, monotonic_s())
        else:
            self.scheduler.heartbeat(monotonic_s())
        self.scheduler.update(now, monotonic_s())
        self.backend.advance(self.period_s, self.scheduler)

    def _move_carriage(self, height_m: float) -> None:
        stand = self.backend.stand
        position, velocity = stand.joint_positions_velocities()
        stand.reset(
            (height_m, float(position[1]), float(position[2])),
            (0.0, float(velocity[1]), float(velocity[2])),
        )

    def run_until(self, done: Any, max_s: float, what: str, damping_ok: bool = False) -> None:
        """Tick until ``done()``; :class:`ShootingError` after ``max_s`` simulated seconds or
        in damping (unless ``damping_ok``)."""
        end = self.backend.now_s() + max_s
        while not done():
            if self.controller.phase == Phase.DAMPING and not damping_ok:
                raise ShootingError(f"damping while waiting for {what}: "
                                    f"{self.controller.last_reason}")
            if self.backend.now_s() > end:
                raise ShootingError(f"no {what} within {max_s:g} s (phase "
                                    f"{self.controller.phase.value})")
            self.tick()

    def stand_up(self) -> None:
        """Enable and wait for the stand pose (as the node's ``auto_enable``)."""
        self.tick()
        ok, reason = self.controller.enable(True)
        if not ok:
            raise ShootingError(f"enable refused: {reason}")
        self.run_until(self.controller.is_standing, 5.0, "the stand pose")

    def start_hopping(self) -> None:
        """Request hopping and run to the first apex."""
        ok, reason = self.controller.request_hop()
        if not ok:
            raise ShootingError(f"hopping refused: {reason}")
        self.run_until(lambda: len(self.controller.hop_apexes) >= 1, 3.0, "the first apex")
        self._last_apexes = len(self.controller.hop_apexes)

    def next_apex(self, from_apex_m: float | None = None) -> float:
        """Run one hop; with ``from_apex_m`` the carriage is first moved there at the apex
        (the map's argument), else the hop starts from where the last ended. Returns the next
        apex (m)."""
        controller = self.controller
        if from_apex_m is not None:
            # the coming apex is where the carriage is moved: wait for it
            self._target = float(from_apex_m)
            count = len(controller.hop_apexes)
            self.run_until(lambda: len(controller.hop_apexes) > count, 3.0, "an apex")
        count = len(controller.hop_apexes)
        self.run_until(lambda: len(controller.hop_apexes) > count, 3.0, "the next apex")
        self.evaluations += 1
        return controller.hop_apexes[-1][1]

    def map(self, apex_m: float) -> float:
        """``P(x)``: moves the carriage to ``apex_m`` at the next apex, returns the one after.

        The controller's apex memory (the feedback's previous apex) sees ``apex_m`` too: the
        moved carriage is the largest rail position of that flight.
        """
        return self.next_apex(apex_m)

    # --- the map -----------------------------------------------------------------------

    def set_thrust(self, thrust_n: float) -> None:
        """Use a new base thrust from the next decompression on."""
        self.controller.reconfigure(replace(self.controller.config, hop_thrust_n=thrust_n))

    def calibrate_thrust(self, tolerance_m: float = 2e-4, max_iterations: int = 12) -> float:
        """The base thrust ``F0`` with ``P(A) = A`` (secant); left configured. Returns it."""
        config = self.controller.config
        apex = config.hop_apex_m
        f0 = config.hop_thrust_n if config.hop_thrust_n > 0.0 else 10.0
        self.set_thrust(f0)
        e0 = self.map(apex) - apex
        f1 = f0 * (1.0 + 0.2 * (1.0 if e0 < 0.0 else -1.0))
        for _ in range(max_iterations):
            self.set_thrust(f1)
            e1 = self.map(apex) - apex
            if abs(e1) < tolerance_m:
                return f1
            if e1 == e0:
                break
            f0, f1, e0 = f1, f1 - e1 * (f1 - f0) / (e1 - e0), e1
            f1 = float(min(max(f1, 0.1), config.hop_thrust_max_n))
        raise ShootingError(f"thrust calibration did not converge (last error {e1:.4g} m)")

    def fixed_point(self, guess_m: float, step_m: float = DEFAULT_STEP_M,
                    tolerance_m: float = 5e-4, max_iterations: int = 6) -> tuple[float, float]:
        """Newton on ``P(x) - x`` with the regression slope; returns ``(x*, |P(x*) - x*|)``.

        The tolerance is the map's millimetre-scale roughness (see :meth:`eigenvalue`)."""
        x = float(guess_m)
        slope: float | None = None
        residual = math.inf
        for _ in range(max_iterations):
            image = self.map(x)
            residual = image - x
            if abs(residual) < tolerance_m:
                return x, abs(residual)
            if slope is None:
                slope = self.eigenvalue(x, step_m)
            x = x + residual / (1.0 - slope)
        raise ShootingError(f"fixed point not found (residual {residual:.4g} m)")

    def eigenvalue(self, apex_m: float, step_m: float = DEFAULT_STEP_M, points: int = 9) -> float:
        """``dP/dx`` at ``apex_m``: the least-squares slope of ``P`` at ``points`` apexes
        evenly over ``apex_m +- step_m``.

        Not a two-point difference: the stand's map is repeatable to 1e-5 m but rough at the
        millimetre scale (the controller sees contact, the bottom of the stance and take-off
        at its 1 kHz state rate, so an event moves by a whole period between neighbouring
        apexes: about 2 mm of jitter in ``P``). The slope over the perturbation range is the
        linearisation a measured perturbation decay sees.
        """
        xs = np.linspace(apex_m - step_m, apex_m + step_m, points)
        images = np.array([self.map(float(x)) for x in xs])
        return float(np.polyfit(xs, images, 1)[0])


def predict(
    leg: LegDescription,
    config: ControllerConfig,
    bridge_parameters: Mapping[str, Any] | None = None,
    calibrate: bool = True,
    step_m: float = DEFAULT_STEP_M,
) -> HopPrediction:
    """Stand up, hop, calibrate the thrust for ``config.hop_apex_m`` (unless ``calibrate`` is
    False: the configured ``hop_thrust_n``), find the fixed point and its eigenvalue."""
    # hops until the shooting is done; the map of the law itself (no kicks)
    shooting = replace(config, hop_count=100000, hop_kick_every=0)
    with HopShooter(leg, shooting, bridge_parameters) as shooter:
        shooter.stand_up()
        shooter.start_hopping()
        thrust = shooter.calibrate_thrust() if calibrate else config.hop_thrust_n
        fixed, residual = shooter.fixed_point(config.hop_apex_m, step_m)
        slope = shooter.eigenvalue(fixed, step_m)
        return HopPrediction(
            apex_m=config.hop_apex_m,
            thrust_n=float(thrust),
            apex_gain_n_per_m=config.hop_apex_gain_n_per_m,
            fixed_point_m=fixed,
            eigenvalue=float(slope),
            step_m=step_m,
            residual_m=residual,
            evaluations=shooter.evaluations,
        )


def first_apex(
    leg: LegDescription,
    config: ControllerConfig,
    bridge_parameters: Mapping[str, Any] | None = None,
) -> float:
    """The first hop's apex from the stand (m)."""
    with HopShooter(leg, replace(config, hop_count=100000), bridge_parameters) as shooter:
        shooter.stand_up()
        shooter.start_hopping()
        return shooter.controller.hop_apexes[0][1]


def calibrate_start(
    leg: LegDescription,
    config: ControllerConfig,
    target_m: float,
    bridge_parameters: Mapping[str, Any] | None = None,
    tolerance_m: float = 5e-4,
    max_iterations: int = 6,
) -> float:
    """The ``hop_start_apex_m`` whose first hop from the stand reaches ``target_m`` (secant on
    the first-hop spring's energy estimate, which lands a few per cent off)."""
    aim0 = target_m
    e0 = first_apex(leg, replace(config, hop_start_apex_m=aim0), bridge_parameters) - target_m
    aim1 = aim0 - e0
    for _ in range(max_iterations):
        e1 = first_apex(leg, replace(config, hop_start_apex_m=aim1), bridge_parameters) - target_m
        if abs(e1) < tolerance_m or e1 == e0:
            return aim1
        aim0, aim1, e0 = aim1, aim1 - e1 * (aim1 - aim0) / (e1 - e0), e1
        aim1 = max(aim1, 0.01)
    return aim1


def simulate_hops(
    leg: LegDescription,
    config: ControllerConfig,
    bridge_parameters: Mapping[str, Any] | None = None,
) -> np.ndarray:
    """The controller's apexes of one ``hop_count`` run from the stand (no perturbation)."""
    with HopShooter(leg, config, bridge_parameters) as shooter:
        shooter.stand_up()
        shooter.start_hopping()
        controller = shooter.controller
        shooter.run_until(
            lambda: controller.phase in (Phase.STAND, Phase.LANDING)
            and len(controller.hop_apexes) >= config.hop_count,
            3.0 * config.hop_count + 5.0,
            "the end of hopping",
        )
        return np.array([apex for _, apex in controller.hop_apexes])
