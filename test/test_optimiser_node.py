"""The optimiser node as a separate process: service, published plan, parameter validation."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")

from conftest import spin_until  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rcl_interfaces.srv import GetParameters  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

from qddleg_core.optimisation.knee_extensor import (  # noqa: E402
    KneeExtensorConfig,
    KneeExtensorOptimiser,
)
from qddleg_msgs_py.client import OptimiseError, optimise, set_optimiser_parameters  # noqa: E402
from qddleg_msgs_py.conversions import jump_plan_from_msg  # noqa: E402
from qddleg_msgs_py.names import (  # noqa: E402
    DIAGNOSTICS_TOPIC,
    JUMP_PLAN_TOPIC,
    OPTIMISE_SERVICE,
)
from qddleg_msgs_py.qos import PLAN_QOS, STATUS_QOS  # noqa: E402

pytestmark = pytest.mark.ros

CONFIG_FILE = Path(__file__).resolve().parent.parent / "config" / "optimiser.yaml"
SUMMARY_KEYS = {"h_max", "h_to", "v_to", "stance_time", "solve_time_ms", "iterations", "status"}


def call_trigger(node, timeout_s: float = 10.0) -> Trigger.Response:
    client = node.create_client(Trigger, OPTIMISE_SERVICE)
    try:
        assert client.wait_for_service(timeout_sec=timeout_s)
        future = client.call_async(Trigger.Request())
        assert spin_until(node, future.done, timeout_s)
        return future.result()
    finally:
        node.destroy_client(client)


def get_parameter(node, name: str):
    client = node.create_client(GetParameters, "/optimiser/get_parameters")
    try:
        assert client.wait_for_service(timeout_sec=10.0)
        future = client.call_async(GetParameters.Request(names=[name]))
        assert spin_until(node, future.done, 10.0)
        value = future.result().values[0]
        if value.type == 1:  # PARAMETER_BOOL
            return value.bool_value
        return value.double_value if value.type == 3 else value.integer_value
    finally:
        node.destroy_client(client)


def test_optimiser_node_serves_plans(start_node, ros_node) -> None:
    process = start_node("optimiser", "--ros-args", "--params-file", str(CONFIG_FILE))
    reference_optimiser = KneeExtensorOptimiser(KneeExtensorConfig.load(CONFIG_FILE))
    reference = reference_optimiser.solve()
    assert reference.success

    # 1. The raw service reply: JSON summary with the documented keys.
    response = call_trigger(ros_node, timeout_s=30.0)
    assert response.success, response.message
    summary = json.loads(response.message)
    assert SUMMARY_KEYS <= summary.keys()
    assert summary["status"] == "Solve_Succeeded"
    assert summary["h_max"] == pytest.approx(reference.h_max_m, abs=1e-6)

    # 2. A late subscriber still gets the plan (transient local), equal to the in-process solve.
    plans: list[JointTrajectory] = []
    ros_node.create_subscription(JointTrajectory, JUMP_PLAN_TOPIC, plans.append, PLAN_QOS)
    assert spin_until(ros_node, lambda: len(plans) >= 1, 10.0), process.output()
    received = jump_plan_from_msg(plans[-1])
    assert received.node_count == reference.node_count
    assert received.h_max_m == pytest.approx(reference.h_max_m, abs=1e-6)
    np.testing.assert_allclose(received.z_m, reference.z_m, atol=1e-6)
    np.testing.assert_allclose(received.force_z_n, reference.force_z_n, atol=1e-3)
    np.testing.assert_allclose(received.knee_torque_nm, reference.knee_torque_nm, atol=1e-4)
    np.testing.assert_allclose(
        received.knee_velocity_rad_s, reference.knee_velocity_rad_s, atol=1e-3
    )
    np.testing.assert_allclose(received.time_s, reference.time_s, atol=1e-8)

    # 3. The client: new limits, compared with an in-process solve at the same limits.
    plan = optimise(ros_node, timeout_s=20.0, tau_max=8.0, omega_max=30.0)
    expected = reference_optimiser.solve(8.0, 30.0)
    assert plan.tau_max_nm == 8.0 and plan.omega_max_rad_s == 30.0
    assert plan.status == "Solve_Succeeded"
    assert plan.h_max_m == pytest.approx(expected.h_max_m, abs=1e-6)
    np.testing.assert_allclose(plan.z_m, expected.z_m, atol=1e-6)
    assert np.max(np.abs(plan.knee_torque_nm)) <= 8.0 * (1 + 1e-6)

    # 3b. The solver parameter (issue 13): reduced_ipm rebuilds the optimiser (a cold solve,
    # the reference's), then solves warm, to the reference IPOPT's optimum at both limits.
    for tau, omega in ((8.3, 31.0), (8.6, 32.0)):
        plan = optimise(
            ros_node, timeout_s=20.0, solver="reduced_ipm", tau_max=tau, omega_max=omega
        )
        expected = reference_optimiser.solve(tau, omega)
        assert plan.h_max_m == pytest.approx(expected.h_max_m, abs=1e-6), (tau, omega)
        assert np.max(np.abs(plan.knee_torque_nm)) <= tau * (1 + 1e-6)
    assert plan.extras["warm_started"] == 1.0 and plan.extras["fallback"] == 0.0
    with pytest.raises(OptimiseError, match="solver"):
        set_optimiser_parameters(ros_node, solver="newton")
    # 3c. dense_torque_bound: refused with the reduced solver (the node keeps False) ...
    with pytest.raises(OptimiseError, match="dense_torque_bound"):
        set_optimiser_parameters(ros_node, dense_torque_bound=True)
    assert get_parameter(ros_node, "dense_torque_bound") is False
    # ... and with ipopt the plan holds the torque bound between the nodes too (the core's own
    # dense re-sampling: <= 1e-4 of tau_max), the in-process dense optimum to 1e-6 m.
    plan = optimise(ros_node, timeout_s=60.0, solver="ipopt", dense_torque_bound=True,
                    tau_max=9.7, omega_max=37.0)
    dense = KneeExtensorOptimiser(KneeExtensorConfig.load(CONFIG_FILE), dense_torque_bound=True)
    assert plan.h_max_m == pytest.approx(dense.solve(9.7, 37.0).h_max_m, abs=1e-6)
    resampled = dense.dense_trajectory(plan)
    assert np.max(np.abs(resampled["knee_torque_nm"])) <= 9.7 * (1.0 + 1e-4)
    set_optimiser_parameters(ros_node, solver="ipopt", dense_torque_bound=False, tau_max=8.0,
                             omega_max=30.0)

    # 4. Bad values are rejected with a reason; the node keeps its last good values and serves.
    for bad, reason in (
        ({"tau_max": -1.0}, "tau_max"),
        ({"tau_max": 0.01}, "cannot lift the weight"),
        ({"node_count": 3}, "node_count"),
        ({"body_mass_kg": float("nan")}, "body_mass_kg"),
        ({"knee_position_min_rad": 2.95}, "knee_position_min_rad"),
    ):
        with pytest.raises(OptimiseError, match=reason):
            set_optimiser_parameters(ros_node, **bad)
    assert get_parameter(ros_node, "tau_max") == 8.0
    assert get_parameter(ros_node, "node_count") == 50

    # 5. A solver failure: success=false with IPOPT's status, nothing published.
    before = len(plans)
    set_optimiser_parameters(ros_node, max_iterations=2, node_count=20)
    response = call_trigger(ros_node)
    assert not response.success
    assert "Maximum_Iterations_Exceeded" in response.message
    spin_until(ros_node, lambda: len(plans) > before, 0.5)
    assert len(plans) == before

    # 6. ... and it keeps serving once the parameters are good again (model rebuilt).
    plan = optimise(
        ros_node, timeout_s=20.0, max_iterations=300, node_count=50, tau_max=9.7, omega_max=37.0
    )
    assert plan.h_max_m == pytest.approx(reference.h_max_m, abs=1e-6)

    # 7. Diagnostics report the solves.
    diagnostics: list[DiagnosticArray] = []
    ros_node.create_subscription(
        DiagnosticArray, DIAGNOSTICS_TOPIC, diagnostics.append, STATUS_QOS
    )
    assert spin_until(ros_node, lambda: len(diagnostics) >= 1, 5.0)
    values = {kv.key: kv.value for kv in diagnostics[-1].status[0].values}
    assert int(values["solves"]) >= 4 and int(values["failures"]) >= 1

    # 8. Parameter services answer while a long solve (rebuild at N = 300) is in progress.
    set_optimiser_parameters(ros_node, node_count=300)
    trigger = ros_node.create_client(Trigger, OPTIMISE_SERVICE)
    getter = ros_node.create_client(GetParameters, "/optimiser/get_parameters")
    assert trigger.wait_for_service(timeout_sec=5.0) and getter.wait_for_service(timeout_sec=5.0)
    solve = trigger.call_async(Trigger.Request())
    answered_during_solve = 0
    while not solve.done():
        query = getter.call_async(GetParameters.Request(names=["tau_max"]))
        assert spin_until(ros_node, lambda q=query: q.done() or solve.done(), 30.0)
        if query.done() and not solve.done():
            answered_during_solve += 1
    assert solve.result().success
    assert answered_during_solve >= 2, "parameter service blocked by the solve"
    assert process.alive(), process.output()


def test_a_tiny_torque_solve_does_not_poison_the_node(start_node, ros_node) -> None:
    """Issue 12 over ROS: set tau_max 0.06, optimise, set it back to 9.7, optimise -> 0.2398 m.
    Every answer must equal an in-process cold solve (a fresh optimiser) at the same limits."""
    process = start_node("optimiser", "--ros-args", "--params-file", str(CONFIG_FILE))
    config = KneeExtensorConfig.load(CONFIG_FILE)

    def cold(tau: float, omega: float, node_count: int = 50):
        plan = KneeExtensorOptimiser(config.replace(node_count=node_count)).solve(tau, omega)
        assert plan.success, plan.status
        return plan

    def trigger_h_max() -> float:
        response = call_trigger(ros_node, timeout_s=30.0)
        assert response.success, response.message
        return float(json.loads(response.message)["h_max"])

    thesis = cold(9.7, 37.0)
    # 1. The sequence, through the raw service. At 0.06 N m no upward take-off exists,
    #    so that solve may fail; either way the next one must not be poisoned.
    set_optimiser_parameters(ros_node, tau_max=0.06)
    tiny = call_trigger(ros_node, timeout_s=30.0)
    if tiny.success:
        expected_tiny = KneeExtensorOptimiser(config).solve(0.06, 37.0)
        assert json.loads(tiny.message)["h_max"] == pytest.approx(expected_tiny.h_max_m, abs=1e-6)
    set_optimiser_parameters(ros_node, tau_max=9.7)
    assert trigger_h_max() == pytest.approx(thesis.h_max_m, abs=1e-6)
    again = json.loads(call_trigger(ros_node).message)  # the same limits: a warm re-solve
    assert again["warm_started"] is True and again["h_max"] == pytest.approx(thesis.h_max_m)

    # 2. After a successful tiny-torque solve: 1e4 / 1e4, then the thesis point again.
    plan = optimise(ros_node, timeout_s=30.0, tau_max=0.07)
    assert plan.h_max_m == pytest.approx(cold(0.07, 37.0).h_max_m, abs=1e-6)
    plan = optimise(ros_node, timeout_s=30.0, tau_max=1e4, omega_max=1e4)
    assert plan.h_max_m == pytest.approx(cold(1e4, 1e4).h_max_m, abs=1e-6)
    plan = optimise(ros_node, timeout_s=30.0, tau_max=9.7, omega_max=37.0)
    assert plan.h_max_m == pytest.approx(thesis.h_max_m, abs=1e-6)

    # 3. Changing node_count (a rebuild) after a tiny-torque solve.
    optimise(ros_node, timeout_s=30.0, tau_max=0.08)
    plan = optimise(ros_node, timeout_s=30.0, tau_max=9.7)
    assert plan.h_max_m == pytest.approx(thesis.h_max_m, abs=1e-6)
    plan = optimise(ros_node, timeout_s=30.0, node_count=30)
    assert plan.node_count == 30
    assert plan.h_max_m == pytest.approx(cold(9.7, 37.0, node_count=30).h_max_m, abs=1e-6)
    assert process.alive(), process.output()


def test_bad_params_file_fails_cleanly(start_node, tmp_path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "optimiser:\n  ros__parameters:\n    tau_max: 9.7\n    crouch_min_height_m: 0.5\n"
    )
    process = start_node("optimiser", "--ros-args", "--params-file", str(bad))
    deadline = time.monotonic() + 20.0
    while process.alive() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not process.alive()
    assert process.process.returncode == 1
    assert "crouch_min_height_m" in process.output()


def test_the_plan_describes_itself_for_both_models(start_node, ros_node) -> None:
    """Issue 13: a late subscriber of /qddleg/jump_plan + /qddleg/jump_plan_info learns the
    model, the limits, the predicted apex (a detailed plan's is not h_to + v_to^2/2g) and the
    warm start; the client returns that described plan for either model."""
    from std_msgs.msg import String

    from qddleg_core.leg import config_path, load_leg_description
    from qddleg_core.optimisation.detailed_leg import DetailedLegOptimiser
    from qddleg_msgs_py.conversions import PlanPairing
    from qddleg_msgs_py.names import JUMP_PLAN_INFO_TOPIC
    from qddleg_msgs_py.qos import PLAN_INFO_QOS

    process = start_node(
        "optimiser", "--ros-args", "--params-file", str(CONFIG_FILE), "-p", "model:=detailed_leg",
        "-p", "solver:=reduced_ipm",  # its warm solves: the reduced NLP's interior point
    )
    leg = load_leg_description(config_path("leg.yaml"))
    reference = DetailedLegOptimiser(leg, KneeExtensorConfig.load(CONFIG_FILE)).solve()
    response = call_trigger(ros_node, timeout_s=60.0)
    assert response.success, response.message
    summary = json.loads(response.message)
    assert summary["model"] == "detailed_leg"

    pairing = PlanPairing()
    updates = []
    ros_node.create_subscription(
        String, JUMP_PLAN_INFO_TOPIC, lambda m: updates.append(pairing.add_info(m)), PLAN_INFO_QOS
    )
    ros_node.create_subscription(
        JointTrajectory, JUMP_PLAN_TOPIC, lambda m: updates.append(pairing.add_plan(m)), PLAN_QOS
    )
    assert spin_until(
        ros_node, lambda: pairing.current is not None and pairing.current.described, 10.0
    ), process.output()
    plan = pairing.current.plan
    assert plan.model == "detailed_leg"
    assert plan.h_max_m == summary["h_max"]
    assert plan.h_max_m == pytest.approx(reference.h_max_m, abs=1e-6)
    assert plan.h_max_m < plan.take_off_apex_m - 0.02  # what the points alone would say
    _, hip, knee = DetailedLegOptimiser(leg).limits_for()
    assert plan.joint_limits["knee"].stall_torque_nm == knee.stall_torque_nm
    assert plan.joint_limits["knee"].no_load_speed_rad_s == knee.no_load_speed_rad_s
    assert plan.joint_limits["hip"].peak_torque_nm == hip.peak_torque_nm
    assert plan.joint_limits["knee"].gear_ratio == leg.knee_actuator.gear_ratio
    for key in ("z0", "alpha_1", "alpha_4", "stance_time_s", "node_count", "gear_ratio"):
        assert plan.extras[key] == pytest.approx(reference.extras[key], rel=1e-5, abs=1e-9)

    described = optimise(ros_node, timeout_s=60.0)  # warm: the reduced interior point
    assert described.model == "detailed_leg" and described.h_max_m < described.take_off_apex_m
    assert described.h_max_m == pytest.approx(reference.h_max_m, abs=1e-6)
    assert described.extras["warm_started"] == 1.0 and described.extras["fallback"] == 0.0
    boxed = optimise(ros_node, timeout_s=60.0, model="knee_extensor", tau_max=9.7, omega_max=37.0)
    assert boxed.model == "knee_extensor"
    assert boxed.joint_limits["knee"].peak_torque_nm == 9.7
    assert boxed.joint_limits["knee"].stall_torque_nm is None
    assert boxed.h_max_m == pytest.approx(boxed.take_off_apex_m, rel=1e-9)
    assert process.alive(), process.output()


def test_target_apex_over_ros(start_node, ros_node) -> None:
    """Issue 13 over ROS: target_apex_m 0.6 -> a plan to 0.6 m; 5.0 -> success=false naming
    the highest feasible apex (the in-process maximum); -1 -> refused, the node keeps 0.6. Only
    the target changes: the NLP is never rebuilt."""
    process = start_node("optimiser", "--ros-args", "--params-file", str(CONFIG_FILE))
    reference = KneeExtensorOptimiser(KneeExtensorConfig.load(CONFIG_FILE))
    maximum = reference.solve()
    expected = reference.solve(target_apex_m=0.6)
    assert maximum.success and expected.success

    set_optimiser_parameters(ros_node, target_apex_m=0.6)
    response = call_trigger(ros_node, timeout_s=30.0)
    assert response.success, response.message
    summary = json.loads(response.message)
    assert summary["target_apex_m"] == 0.6
    assert summary["h_max"] == pytest.approx(0.6, abs=1e-6)
    assert summary["highest_feasible_apex_m"] == pytest.approx(maximum.h_max_m, abs=1e-6)
    assert summary["joule_heat_proxy_nm2s"] == pytest.approx(
        expected.extras["joule_heat_proxy_nm2s"], rel=1e-4
    )
    assert summary["joule_heat_proxy_nm2s"] < maximum.extras["joule_heat_proxy_nm2s"]
    plan = optimise(ros_node, timeout_s=30.0)  # the published plan is the target's
    assert plan.h_max_m == pytest.approx(0.6, abs=1e-6)
    np.testing.assert_allclose(plan.z_m, expected.z_m, atol=1e-5)

    set_optimiser_parameters(ros_node, target_apex_m=5.0)
    response = call_trigger(ros_node, timeout_s=30.0)
    assert not response.success
    reply = json.loads(response.message)
    assert "highest feasible apex" in reply["error"]
    assert f"{maximum.h_max_m:.6f} m" in reply["error"]
    assert reply["highest_feasible_apex_m"] == pytest.approx(maximum.h_max_m, abs=1e-6)

    set_optimiser_parameters(ros_node, target_apex_m=0.6)
    for bad in (-1.0, float("nan")):
        with pytest.raises(OptimiseError, match="target_apex_m"):
            set_optimiser_parameters(ros_node, target_apex_m=bad)
    assert get_parameter(ros_node, "target_apex_m") == 0.6
    response = call_trigger(ros_node, timeout_s=30.0)
    assert response.success and json.loads(response.message)["h_max"] == pytest.approx(0.6)

    set_optimiser_parameters(ros_node, target_apex_m=0.0)  # back to maximising
    response = call_trigger(ros_node, timeout_s=30.0)
    assert json.loads(response.message)["h_max"] == pytest.approx(maximum.h_max_m, abs=1e-6)
    assert process.alive(), process.output()
    assert "optimiser ready" in process.output()  # its log is read ...
    assert "rebuilding the NLP" not in process.output()  # ... and holds no rebuild


def test_build_optimiser_gives_the_detailed_leg_its_solver() -> None:
    """``solver`` reaches the detailed leg as named where it has it (``ipopt``, ``fast``,
    ``reduced_ipm``); the knee extensor's experimental ``sqp`` picks its ``fast``."""
    from qddleg_ros.optimiser_node import build_optimiser

    config = KneeExtensorConfig.load(CONFIG_FILE)
    for solver, expected in (("reduced_ipm", "reduced_ipm"), ("ipopt", "ipopt"),
                             ("fast", "fast"), ("sqp", "fast")):
        built = build_optimiser(config, {"model": "detailed_leg", "solver": solver,
                                         "leg_description": "leg.yaml"})
        assert built.solver == expected, solver
