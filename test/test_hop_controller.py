"""Hopping in the controller (qddleg_core.controller) on the pybullet stand, without ROS.

The loop is :class:`qddleg_core.simulation.hop_shooting.HopShooter`: the controller, the
bridge's scheduler and the pybullet backend stepped as the lockstep bridge steps them.
References: the thrust law's formula, the drive command the scheduler holds after a stop
(damping: kp 0, kd the damping gain, no feed-forward), the commanded apex, and the measured
decay of a perturbed start against the shot map's slope.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import yaml

from qddleg_core.controller import ControllerConfig, JumpController, Phase
from qddleg_core.errors import ConfigError
from qddleg_core.hopping import fit_return_map, kicked_pairs
from qddleg_core.leg import config_path, load_leg_description
from qddleg_core.simulation.hop_shooting import HopShooter, predict, simulate_hops

LEG = load_leg_description(config_path("leg_knee_extensor.yaml"))
BRIDGE = yaml.safe_load(config_path("sim_bridge.yaml").read_text())["sim_bridge"][
    "ros__parameters"
]
THRUST_N = 24.17  # the shot stand's calibrated thrust for 0.3 m (qddleg hop prints it)


def config(**changes: object) -> ControllerConfig:
    return replace(ControllerConfig(hop_thrust_n=THRUST_N, hop_count=6), **changes)


def test_hop_parameters_are_validated() -> None:
    with pytest.raises(ConfigError):
        ControllerConfig(hop_strategy="bouncy")
    with pytest.raises(ConfigError):
        ControllerConfig(hop_count=0)
    with pytest.raises(ConfigError):
        ControllerConfig(hop_apex_m=-0.1)
    with pytest.raises(ConfigError):
        ControllerConfig(hop_thrust_n=float("nan"))


def test_thrust_law_is_the_base_plus_the_apex_feedback_clipped() -> None:
    controller = JumpController(LEG, config(hop_apex_gain_n_per_m=300.0, hop_thrust_max_n=40.0))
    assert controller.hop_thrust_n(0.15) == pytest.approx(THRUST_N)  # no apex yet: no feedback
    controller.hop_apexes.append((1.0, 0.31))
    assert controller.hop_thrust_n(0.15) == pytest.approx(THRUST_N + 300.0 * (0.3 - 0.31))
    controller.hop_apexes.append((2.0, 0.2))
    assert controller.hop_thrust_n(0.15) == pytest.approx(40.0)  # clipped at the bound
    controller.hop_apexes.append((3.0, 0.5))
    assert controller.hop_thrust_n(0.15) == 0.0  # never pulls


def test_hop_is_refused_with_a_reason() -> None:
    controller = JumpController(LEG, config())
    ok, reason = controller.request_hop()
    assert not ok and "disabled" in reason
    with HopShooter(LEG, config(hop_height_m=0.5), BRIDGE) as shooter:
        shooter.stand_up()
        ok, reason = shooter.controller.request_hop()
        assert not ok and "reach" in reason
    with HopShooter(LEG, config(hop_strategy="optimised"), BRIDGE) as shooter:
        shooter.stand_up()
        ok, reason = shooter.controller.request_hop()
        assert not ok and "no plan" in reason


def test_hops_the_count_at_the_commanded_apex_then_lands_and_stands() -> None:
    apexes = simulate_hops(LEG, config(hop_count=8), BRIDGE)
    assert len(apexes) == 8
    assert np.all(np.abs(apexes[2:] - 0.3) < 0.05 * 0.3)


@pytest.mark.parametrize(
    ("phase", "occurrence"),
    [
        (Phase.HOP_THRUST, 1),  # the first push from the stand
        (Phase.HOP_FLIGHT, 1),
        (Phase.HOP_COMPRESSION, 1),
        (Phase.HOP_THRUST, 2),  # a thrust from the bottom of a stance
        (Phase.LANDING, 1),  # after the last hop
    ],
)
def test_stop_in_every_hopping_phase_damps_the_leg(phase: Phase, occurrence: int) -> None:
    cfg = config(hop_count=1 if phase == Phase.LANDING else 6)
    with HopShooter(LEG, cfg, BRIDGE) as shooter:
        shooter.stand_up()
        controller = shooter.controller
        ok, reason = controller.request_hop()
        assert ok, reason
        start = len(controller.transitions)

        def reached() -> bool:
            seen = [t for t in controller.transitions[start:] if t.phase == phase]
            return len(seen) >= occurrence

        shooter.run_until(reached, 3.0, f"phase {phase.value}")
        assert controller.phase == phase
        controller.stop()
        shooter.tick()
        assert controller.phase == Phase.DAMPING
        assert controller.transitions[-1].previous == phase
        shooter.run_until(lambda: shooter.backend.now_s() > controller.transitions[-1].stamp_s
                          + 1.5, 2.0, "1.5 s of damping", damping_ok=True)
        # what the bridge executes: the damping command, no stiffness, no feed-forward
        setpoint = shooter.scheduler.setpoint_at(shooter.backend.now_s())
        np.testing.assert_array_equal(setpoint.kp_nm_per_rad, [0.0, 0.0])
        np.testing.assert_array_equal(setpoint.kd_nm_s_per_rad, cfg.damping_kd_nm_s_per_rad)
        np.testing.assert_array_equal(setpoint.feedforward_nm, [0.0, 0.0])
        state, _ = shooter.backend.read()
        assert np.max(np.abs(state.velocity)) < 0.05  # at rest on the ground
        assert controller.request_hop()[0] is False  # latched until enabled
        # and it can be stood up again
        ok, reason = controller.enable(True)
        assert ok, reason
        shooter.tick()
        shooter.run_until(controller.is_standing, 5.0, "the stand pose")


def test_shot_map_predicts_the_decay_of_kicked_hops() -> None:
    """The shot prediction (the carriage moved at the apex, a regression over +-2 cm) against
    the decays after thrust kicks on both sides of the orbit in an unperturbed run (apex
    feedback 150 N/m; the kicked pairs are inputs and left out)."""
    cfg = config(hop_apex_gain_n_per_m=150.0, hop_count=32, hop_kick_every=8,
                 hop_kick_thrust_n=10.0)
    prediction = predict(LEG, cfg, BRIDGE)
    assert abs(prediction.fixed_point_m - 0.3) < 0.001
    apexes = simulate_hops(LEG, replace(cfg, hop_thrust_n=prediction.thrust_n), BRIDGE)
    assert len(apexes) == 32
    fit = fit_return_map(apexes, exclude=kicked_pairs(len(apexes), 8))
    assert fit.spread_m > 0.02  # the kicks perturbed it
    assert abs(fit.fixed_point_m - prediction.fixed_point_m) < 0.03 * 0.3
    assert abs(fit.slope - prediction.eigenvalue) < 0.1
    assert prediction.verdict == fit.verdict == "stable"


def test_without_a_calibrated_thrust_the_trim_brings_the_apex_to_the_command() -> None:
    """hop_thrust_n 0: the energy estimate alone settles about 20 % high; its integral trim
    brings the apex to the command (reference: the commanded apex)."""
    plain = simulate_hops(LEG, config(hop_thrust_n=0.0, hop_count=16,
                                      hop_thrust_adapt_n_per_m=0.0), BRIDGE)
    trimmed = simulate_hops(LEG, config(hop_thrust_n=0.0, hop_count=16), BRIDGE)
    assert np.min(np.abs(plain[-5:] - 0.3)) > 0.1 * 0.3
    assert np.max(np.abs(trimmed[-5:] - 0.3)) < 0.03 * 0.3
