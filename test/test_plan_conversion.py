"""JumpPlan <-> trajectory_msgs/JointTrajectory and its info, std_msgs/String JSON
(qddleg_msgs_py.conversions), and their pairing by stamp."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
from functools import lru_cache

import numpy as np
import pytest

pytest.importorskip("trajectory_msgs")

from std_msgs.msg import String  # noqa: E402

from qddleg_core import GRAVITY_M_S2  # noqa: E402
from qddleg_core.plan import JointLimits, JumpPlan  # noqa: E402
from qddleg_msgs_py.conversions import (  # noqa: E402
    MessageError,
    PlanPairing,
    jump_plan_from_msg,
    jump_plan_info_from_msg,
    jump_plan_info_to_msg,
    jump_plan_to_msg,
    jump_plan_to_msgs,
)

ARRAYS = (
    "time_s",
    "z_m",
    "z_dot_m_s",
    "force_z_n",
    "hip_position_rad",
    "hip_velocity_rad_s",
    "hip_torque_nm",
    "knee_position_rad",
    "knee_velocity_rad_s",
    "knee_torque_nm",
)


def synthetic_plan(n: int = 23) -> JumpPlan:
    """A plan with distinct, irrational-looking values in every array (no optimiser needed)."""
    rng = np.random.default_rng(3)
    time_s = np.linspace(0.0, 0.0417815462, n)
    z = 0.05 + 0.07 * (time_s / time_s[-1]) ** 2
    zd = np.gradient(z, time_s)
    h_to, v_to = float(z[-1]), float(zd[-1])
    return JumpPlan(
        time_s=time_s,
        z_m=z,
        z_dot_m_s=zd,
        force_z_n=rng.uniform(0, 90, n),
        hip_position_rad=rng.uniform(-3, -1.5, n),
        hip_velocity_rad_s=rng.normal(size=n),
        hip_torque_nm=rng.normal(scale=1e-9, size=n),
        knee_position_rad=rng.uniform(0.2, 2.9, n),
        knee_velocity_rad_s=rng.normal(scale=30, size=n),
        knee_torque_nm=rng.uniform(-9.7, 0, n),
        h_to_m=h_to,
        v_to_m_s=v_to,
        h_max_m=h_to + v_to**2 / (2 * GRAVITY_M_S2),
        stance_time_s=float(time_s[-1]),
        success=True,
        status="Solve_Succeeded",
    )


def test_round_trip_preserves_every_array() -> None:
    plan = synthetic_plan()
    msg = jump_plan_to_msg(plan, stamp_s=1234.5)
    assert list(msg.joint_names) == ["rail", "hip", "knee"]
    assert len(msg.points) == plan.node_count
    assert msg.header.stamp.sec == 1234 and msg.header.stamp.nanosec == 500_000_000
    back = jump_plan_from_msg(msg)
    for name in ARRAYS:
        atol = 1e-9 if name == "time_s" else 0.0  # durations carry nanoseconds
        np.testing.assert_allclose(getattr(back, name), getattr(plan, name), rtol=0, atol=atol)
    assert back.h_to_m == plan.h_to_m and back.v_to_m_s == plan.v_to_m_s
    assert back.h_max_m == pytest.approx(plan.h_max_m, rel=1e-15)
    assert back.stance_time_s == pytest.approx(plan.stance_time_s, abs=1e-9)
    assert back.success


def test_layout_of_a_point() -> None:
    plan = synthetic_plan()
    point = jump_plan_to_msg(plan).points[5]
    assert list(point.positions) == [
        plan.z_m[5],
        plan.hip_position_rad[5],
        plan.knee_position_rad[5],
    ]
    assert list(point.velocities) == [
        plan.z_dot_m_s[5],
        plan.hip_velocity_rad_s[5],
        plan.knee_velocity_rad_s[5],
    ]
    assert list(point.effort) == [plan.force_z_n[5], plan.hip_torque_nm[5], plan.knee_torque_nm[5]]


def test_joint_order_on_the_wire_is_respected() -> None:
    plan = synthetic_plan()
    msg = jump_plan_to_msg(plan)
    order = [2, 0, 1]  # knee, rail, hip
    msg.joint_names = [msg.joint_names[i] for i in order]
    for point in msg.points:
        point.positions = [point.positions[i] for i in order]
        point.velocities = [point.velocities[i] for i in order]
        point.effort = [point.effort[i] for i in order]
    back = jump_plan_from_msg(msg)
    np.testing.assert_array_equal(back.z_m, plan.z_m)
    np.testing.assert_array_equal(back.knee_torque_nm, plan.knee_torque_nm)


def _mutate(msg, how: str):
    msg = copy.deepcopy(msg)
    if how == "wrong_joint":
        msg.joint_names = ["rail", "hip", "ankle"]
    elif how == "repeated_joint":
        msg.joint_names = ["rail", "hip", "hip"]
    elif how == "one_point":
        msg.points = msg.points[:1]
    elif how == "ragged_positions":
        msg.points[3].positions = [0.1, 0.2]
    elif how == "missing_effort":
        msg.points[4].effort = []
    elif how == "nan_velocity":
        msg.points[2].velocities = [float("nan"), 0.0, 0.0]
    elif how == "inf_effort":
        msg.points[2].effort = [float("inf"), 0.0, 0.0]
    elif how == "time_backwards":
        msg.points[6].time_from_start = msg.points[4].time_from_start
    return msg


@pytest.mark.parametrize(
    "how",
    [
        "wrong_joint",
        "repeated_joint",
        "one_point",
        "ragged_positions",
        "missing_effort",
        "nan_velocity",
        "inf_effort",
        "time_backwards",
    ],
)
def test_malformed_plans_rejected(how: str) -> None:
    msg = _mutate(jump_plan_to_msg(synthetic_plan()), how)
    with pytest.raises(MessageError):
        jump_plan_from_msg(msg)


# --- the plan's info (/qddleg/jump_plan_info) and the pairing -----------------------------

@lru_cache(maxsize=1)
def detailed_plan() -> JumpPlan:
    """A detailed-leg plan of config/leg.yaml, described as the optimiser node describes it."""
    from qddleg_core.leg import config_path, load_leg_description
    from qddleg_core.optimisation.detailed_leg import DetailedLegOptimiser
    from qddleg_core.optimisation.knee_extensor import KneeExtensorConfig
    from qddleg_ros.optimiser_node import describe_plan

    config = KneeExtensorConfig()
    optimiser = DetailedLegOptimiser(load_leg_description(config_path("leg.yaml")), config)
    plan = optimiser.solve()
    assert plan.success
    return describe_plan(plan, "detailed_leg", optimiser, config)


def knee_extensor_plan() -> JumpPlan:
    """The synthetic plan described as a knee-extensor plan (box 9.7 N m / 37 rad/s)."""
    box = JointLimits(9.7, 37.0)
    return dataclasses.replace(
        synthetic_plan(),
        model="knee_extensor",
        tau_max_nm=9.7,
        omega_max_rad_s=37.0,
        joint_limits={"hip": box, "knee": box},
        iterations=17,
        solve_time_s=0.0123,
        extras={"z0": 0.0512, "alpha_1": 25.0, "alpha_2": 30.5, "alpha_3": 12.25,
                "alpha_4": 3.0, "stance_time_s": 0.0417815462, "node_count": 23.0},
    )


def test_the_detailed_plan_apex_is_not_the_hip_take_off_apex() -> None:
    plan = detailed_plan()
    assert plan.h_max_m < plan.take_off_apex_m - 0.02  # 0.912 m against 0.999 m
    knee = plan.joint_limits["knee"]
    assert knee.stall_torque_nm is not None and knee.no_load_speed_rad_s is not None
    assert knee.gear_ratio == pytest.approx(plan.extras["gear_ratio"])


@pytest.mark.parametrize("which", ["knee_extensor", "detailed_leg"])
def test_plan_and_info_round_trip(which: str) -> None:
    plan = knee_extensor_plan() if which == "knee_extensor" else detailed_plan()
    plan_msg, info_msg = jump_plan_to_msgs(plan, stamp_s=1234.5)
    assert isinstance(info_msg, String) and json.loads(info_msg.data)["model"] == which
    info = jump_plan_info_from_msg(info_msg)
    assert info.plan_stamp_ns == 1234_500_000_000
    back = jump_plan_from_msg(plan_msg, info)
    assert back.model == which and back.is_described
    assert back.h_max_m == plan.h_max_m  # the predicted apex, exactly
    assert back.tau_max_nm == plan.tau_max_nm and back.omega_max_rad_s == plan.omega_max_rad_s
    assert dict(back.joint_limits) == dict(plan.joint_limits)
    assert back.extras == plan.extras  # the warm start: z0, alpha_1..4, stance, nodes
    for key in ("z0", "alpha_1", "alpha_2", "alpha_3", "alpha_4", "stance_time_s",
                "node_count"):
        assert key in back.extras
    assert (back.status, back.iterations, back.solve_time_s) == (
        plan.status, plan.iterations, plan.solve_time_s)
    for name in ARRAYS:
        np.testing.assert_allclose(getattr(back, name), getattr(plan, name), atol=1e-9)
    # without its info the plan is what it was before the info existed
    alone = jump_plan_from_msg(plan_msg)
    assert alone.model == "" and alone.h_max_m == alone.take_off_apex_m


def test_detailed_plan_warm_starts_from_the_received_plan() -> None:
    """The received, described plan carries what DetailedLegOptimiser needs to warm-start."""
    from qddleg_core.leg import config_path, load_leg_description
    from qddleg_core.optimisation.detailed_leg import DetailedLegOptimiser

    plan = detailed_plan()
    plan_msg, info_msg = jump_plan_to_msgs(plan, stamp_s=7.0)
    back = jump_plan_from_msg(plan_msg, jump_plan_info_from_msg(info_msg))
    optimiser = DetailedLegOptimiser(load_leg_description(config_path("leg.yaml")))
    np.testing.assert_allclose(
        optimiser.decision_vector_from_plan(back), optimiser.decision_vector_from_plan(plan),
        atol=1e-9,
    )


def _info_data(plan: JumpPlan | None = None) -> dict:
    _, info_msg = jump_plan_to_msgs(plan or knee_extensor_plan(), stamp_s=3.25)
    return json.loads(info_msg.data)


def _broken(how: str) -> str:
    data = _info_data()
    if how == "not_json":
        return "{model: knee_extensor"
    if how == "not_an_object":
        return "[1, 2]"
    if how == "nan_apex":
        return json.dumps(data).replace(
            f'"predicted_apex_m": {json.dumps(data["predicted_apex_m"])}',
            '"predicted_apex_m": NaN')
    if how == "infinite_limit":
        return json.dumps(data).replace(
            '"peak_torque_nm": 9.7', '"peak_torque_nm": Infinity', 1)
    if how == "apex_is_text":
        data["predicted_apex_m"] = "0.9"
    elif how == "apex_is_bool":
        data["predicted_apex_m"] = True
    elif how == "missing_model":
        del data["model"]
    elif how == "empty_model":
        data["model"] = ""
    elif how == "wrong_version":
        data["version"] = 2
    elif how == "wrong_schema":
        data["schema"] = "robot_description"
    elif how == "bad_stamp":
        data["plan_stamp"] = {"sec": 3, "nanosec": 2_000_000_000}
    elif how == "float_iterations":
        data["solver"]["iterations"] = 3.5
    elif how == "negative_limit":
        data["limits"]["joints"]["knee"]["speed_limit_rad_s"] = -1.0
    elif how == "missing_joint":
        del data["limits"]["joints"]["hip"]
    elif how == "half_a_line":
        data["limits"]["joints"]["knee"]["stall_torque_nm"] = 19.4
    elif how == "extras_not_numbers":
        data["extras"]["z0"] = [0.05]
    elif how == "limits_not_object":
        data["limits"] = 9.7
    return json.dumps(data)


MALFORMED_INFO = [
    "not_json", "not_an_object", "nan_apex", "infinite_limit", "apex_is_text", "apex_is_bool",
    "missing_model", "empty_model", "wrong_version", "wrong_schema", "bad_stamp",
    "float_iterations", "negative_limit", "missing_joint", "half_a_line",
    "extras_not_numbers", "limits_not_object",
]


@pytest.mark.parametrize("how", MALFORMED_INFO)
def test_malformed_info_is_refused_with_message_error(how: str) -> None:
    msg = String(data=_broken(how))
    with pytest.raises(MessageError):
        jump_plan_info_from_msg(msg)
    pairing = PlanPairing()  # the pairing refuses it the same way and keeps nothing
    with pytest.raises(MessageError):
        pairing.add_info(msg)
    plan_msg, _ = jump_plan_to_msgs(knee_extensor_plan(), stamp_s=3.25)
    assert not pairing.add_plan(plan_msg).described


def test_non_finite_info_is_not_published() -> None:
    plan = dataclasses.replace(knee_extensor_plan(), solve_time_s=math.nan)
    with pytest.raises(MessageError):
        jump_plan_to_msgs(plan)


def test_an_info_of_another_plan_does_not_describe_it() -> None:
    plan_msg, info_msg = jump_plan_to_msgs(knee_extensor_plan(), stamp_s=3.25)
    other = jump_plan_info_from_msg(jump_plan_to_msgs(knee_extensor_plan(), stamp_s=4.0)[1])
    with pytest.raises(MessageError, match="stamp"):
        jump_plan_from_msg(plan_msg, other)
    wrong = dataclasses.replace(jump_plan_info_from_msg(info_msg), h_to_m=0.5)
    with pytest.raises(MessageError, match="h_to_m"):
        jump_plan_from_msg(plan_msg, wrong)
    pairing = PlanPairing()
    pairing.add_plan(plan_msg)
    with pytest.raises(MessageError, match="refused"):
        pairing.add_info(jump_plan_info_to_msg(wrong))
    assert not pairing.current.described


@pytest.mark.parametrize("info_first", [True, False])
def test_pairing_in_either_order(info_first: bool) -> None:
    plan = detailed_plan()
    plan_msg, info_msg = jump_plan_to_msgs(plan, stamp_s=55.125)
    pairing = PlanPairing()
    if info_first:
        assert pairing.add_info(info_msg) is None  # waits for its plan
        update = pairing.add_plan(plan_msg)
        assert update.described and not update.redescribed and update.note == ""
    else:
        first = pairing.add_plan(plan_msg)
        assert not first.described and "no qddleg/jump_plan_info" in first.note
        assert first.plan.h_max_m == pytest.approx(plan.take_off_apex_m)  # the fallback
        update = pairing.add_info(info_msg)
        assert update is not None and update.described and update.redescribed
    assert update.plan.model == "detailed_leg" and update.plan.h_max_m == plan.h_max_m
    assert pairing.add_info(info_msg) is None  # a re-delivered latched info changes nothing


def test_pairing_keeps_a_newer_plan_apart_from_an_older_info() -> None:
    old_msg, old_info = jump_plan_to_msgs(knee_extensor_plan(), stamp_s=1.0)
    new_msg, new_info = jump_plan_to_msgs(detailed_plan(), stamp_s=2.0)
    pairing = PlanPairing()
    pairing.add_info(old_info)
    pairing.add_plan(old_msg)
    update = pairing.add_plan(new_msg)
    assert not update.described  # the old info is not this plan's
    assert pairing.add_info(old_info) is None  # stale: the current plan is the newer one
    described = pairing.add_info(new_info)
    assert described is not None and described.plan.model == "detailed_leg"


def test_an_undescribed_plan_has_no_info_to_publish() -> None:
    with pytest.raises(MessageError):  # NaN limits
        jump_plan_to_msgs(synthetic_plan())
    boxed = dataclasses.replace(knee_extensor_plan(), model="")
    with pytest.raises(MessageError, match="model"):
        jump_plan_to_msgs(boxed)
