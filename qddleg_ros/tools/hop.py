"""``qddleg hop``: continuous hopping on the simulated stand, measured against the shot map.

Steps: predict the return map of the hopping law on this stand by shooting the pybullet stand
itself (:mod:`qddleg_core.simulation.hop_shooting`: the same controller, scheduler and backend
in lockstep, no ROS), which also gives the thrust whose fixed point is the commanded apex;
bring up optimiser, sim bridge, controller (its ``hop_*`` parameters) and force logger as
processes; record a bag; stand; call ``/qddleg/hop``; wait until the leg has hopped
``--hops`` times, landed and stands; close the bag; extract every hop's apex from the recorded
streams (:func:`qddleg_core.hopping.hop_apexes`, the one contact detector), fit the return map
(:func:`qddleg_core.hopping.fit_return_map`) and print it beside the prediction; write the
figures (``hop.png``: apex against hop number, the return map with the fitted and the predicted
line; plus the report tool's figures of the bag) and, with ``--json``, the summary (the bag
under the key ``bag``).

``--strategy impedance`` (default): the stability study's impedance-plus-thrust law (thesis
chapter 3) with the apex feedback ``--apex-gain`` (0: the plain law). ``--strategy optimised``:
the optimiser service plans a jump to ``--apex`` with the least Joule heat (its
``target_apex_m``), and every hop is that push-off from the stand (each hop starts from rest,
so the map is flat: eigenvalue 0, fixed point the plan's apex).

Exit code 0 when the run met the issue's acceptance (every hop from the third on within 5 % of
the commanded apex, landed and standing), 1 otherwise or on failure, 2 on bad options.
"""

from __future__ import annotations

import argparse
import math
import os
import random
import sys
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from qddleg_core.controller import HOP_STRATEGIES, ControllerConfig
from qddleg_core.errors import ConfigError
from qddleg_core.hopping import ReturnMapFit, fit_return_map, hop_apexes, kicked_pairs
from qddleg_core.leg import config_path, load_leg_description
from qddleg_ros.tools.bringup import ProcessSet, node_set
from qddleg_ros.tools.jump import (
    HIL_DRIVE_CONFIGS,
    STAND_SETS,
    THESIS_OMEGA_MAX_RAD_S,
    THESIS_TAU_MAX_NM,
    JumpError,
    Monitor,
    _arrays,
    _clean,
    _count,
    _positive,
    check_output_paths,
    obtain_plan,
    start_session,
    wait_for_command_readers,
    wait_for_recorder_streams,
    wait_for_stand,
    write_summary,
)

LEG = "leg_knee_extensor.yaml"
OBSERVE_EVERY_HOPS = 50
"""Progress line (and the observer's call) every this many hops."""
TOLERANCE = 0.05
FROM_HOP = 3
"""Acceptance: every hop from the third (1-based) within 5 % of the commanded apex."""


def _progress(message: str) -> None:
    print(f"qddleg hop: {message}", flush=True)


def node_parameters(name: str) -> dict[str, Any]:
    """The ``ros__parameters`` of ``config/<name>.yaml``."""
    data = yaml.safe_load(config_path(f"{name}.yaml").read_text())
    return dict(data[name]["ros__parameters"])


def controller_settings(args: argparse.Namespace) -> tuple[dict[str, Any], ControllerConfig]:
    """The controller's hop parameters from the options, and the core config they make (the
    node's own ``config/controller.yaml`` with them)."""
    from qddleg_ros.controller_node import PARAMETER_SPECS, controller_config

    values = {spec.name: spec.default for spec in PARAMETER_SPECS}
    values.update(node_parameters("controller"))
    hop: dict[str, Any] = {
        "hop_strategy": args.strategy,
        "hop_count": int(args.hops),
        "hop_apex_m": float(args.apex),
    }
    if args.apex_gain is not None:
        hop["hop_apex_gain_n_per_m"] = float(args.apex_gain)
    if args.start_apex is not None:
        hop["hop_start_apex_m"] = float(args.start_apex)
    if args.thrust is not None:
        hop["hop_thrust_n"] = float(args.thrust)
    if args.kick_every:
        hop["hop_kick_every"] = int(args.kick_every)
        hop["hop_kick_thrust_n"] = float(args.kick_thrust)
    values.update(hop)
    return hop, controller_config(values)


def predict(config: ControllerConfig, calibrate: bool) -> dict[str, Any]:
    """The shot stand's fixed point and eigenvalue for this law (impedance strategy)."""
    from qddleg_core.simulation.hop_shooting import calibrate_start
    from qddleg_core.simulation.hop_shooting import predict as shoot

    leg = load_leg_description(config_path(LEG))
    bridge = node_parameters("sim_bridge")
    started = time.monotonic()
    prediction = shoot(leg, config, bridge, calibrate=calibrate)
    result = prediction.as_dict()
    target = config.hop_start_apex_m if config.hop_start_apex_m > 0.0 else config.hop_apex_m
    result["start_target_m"] = target
    result["start_aim_m"] = calibrate_start(
        leg, replace(config, hop_thrust_n=prediction.thrust_n), target, bridge
    )
    result["wall_s"] = time.monotonic() - started
    return result


def write_figure(
    path: Path,
    apexes: np.ndarray,
    commanded_m: float,
    fit: ReturnMapFit | None,
    predicted: dict[str, Any] | None,
    title: str,
    excluded: Sequence[int] = (),
) -> None:
    """Apex against hop number, and the return map (pairs, fitted and predicted lines; the
    pairs in ``excluded``, kicked hops, marked apart: they are inputs, not the map)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, (left, right) = plt.subplots(1, 2, figsize=(11, 4.5))
    hops = np.arange(1, len(apexes) + 1)
    left.plot(hops, apexes, "o-", label="measured apex")
    left.axhline(commanded_m, color="k", lw=0.8, label="commanded")
    left.axhspan(commanded_m * (1 - TOLERANCE), commanded_m * (1 + TOLERANCE), color="0.9",
                 label="+-5 %")
    if predicted is not None:
        left.axhline(predicted["fixed_point_m"], color="C1", ls="--", label="predicted x*")
    left.set_xlabel("hop")
    left.set_ylabel("apex of the carriage (m)")
    left.legend(fontsize=8)
    left.set_title(title, fontsize=9)
    if len(apexes) >= 2:
        x, y = apexes[:-1], apexes[1:]
        kicked = np.isin(np.arange(len(x)), np.asarray(list(excluded), dtype=int))
        right.plot(x[~kicked], y[~kicked], "o", label="measured (x_n, x_n+1)")
        if np.any(kicked):
            right.plot(x[kicked], y[kicked], "x", color="C3", label="kicked hop (not fitted)")
        span = np.array([min(x.min(), y.min()), max(x.max(), y.max())])
        span = span + np.array([-0.01, 0.01])
        right.plot(span, span, color="0.6", lw=0.8, label="x_n+1 = x_n")
        if fit is not None:
            right.plot(span, fit.intercept_m + fit.slope * span, "C0",
                       label=f"fit: lambda {fit.slope:.3f}, x* {fit.fixed_point_m:.4f} m")
        if predicted is not None:
            x_star, slope = predicted["fixed_point_m"], predicted["eigenvalue"]
            right.plot(span, x_star + slope * (span - x_star), "C1--",
                       label=f"shot stand: lambda {slope:.3f}, x* {x_star:.4f} m")
        right.set_xlabel("apex x_n (m)")
        right.set_ylabel("next apex x_n+1 (m)")
        right.legend(fontsize=8)
        right.set_title("return map (apex to apex)", fontsize=9)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def _optimised_plan(monitor: Monitor, processes: ProcessSet, stand_timeout_s: float) -> float:
    """Plan the jump to the apex; wait until the controller has it. Returns its apex (m)."""
    wait_for_stand(monitor, processes, stand_timeout_s)
    obtain_plan(monitor, processes)
    assert monitor.plan is not None
    return float(monitor.plan.h_max_m)


def run(args: argparse.Namespace, observer: Any = None) -> dict[str, Any]:
    """Predict, bring up, hop, record, fit; returns the summary.

    ``observer(stage, processes, summary)``, if given, is called with ``"standing"`` before the
    hop request and ``"hopped"`` once the leg stands again (the soak benchmark reads each
    node's memory there)."""
    out = Path(args.out)
    if args.domain_id is not None:
        os.environ["ROS_DOMAIN_ID"] = str(args.domain_id)
    elif "ROS_DOMAIN_ID" not in os.environ:
        os.environ["ROS_DOMAIN_ID"] = str(random.SystemRandom().randint(1, 100))
    hop, config = controller_settings(args)
    summary: dict[str, Any] = {
        "stand": args.stand,
        "hil_drives": args.hil_drives if args.stand == "hil" else None,
        "strategy": args.strategy,
        "commanded_apex_m": args.apex,
        "hops_commanded": args.hops,
        "timing": args.timing,
        "leg_description": str(config_path(LEG)),
        "ros_domain_id": int(os.environ["ROS_DOMAIN_ID"]),
    }
    predicted: dict[str, Any] | None = None
    if args.strategy == "impedance" and not args.no_predict:
        _progress("shooting the pybullet stand for the return map (same controller, lockstep)")
        try:
            predicted = predict(config, calibrate=args.thrust is None)
        except Exception as error:  # noqa: BLE001 - reported, the hop runs without it
            raise JumpError(f"prediction failed: {type(error).__name__}: {error}") from None
        hop["hop_thrust_n"] = predicted["thrust_n"]
        hop["hop_start_apex_m"] = predicted["start_aim_m"]
        config = replace(config, hop_thrust_n=predicted["thrust_n"])
        _progress(
            f"predicted: thrust {predicted['thrust_n']:.3f} N, fixed point "
            f"{predicted['fixed_point_m']:.4f} m, eigenvalue {predicted['eigenvalue']:.3f} "
            f"({predicted['verdict']}; {predicted['evaluations']} hops shot in "
            f"{predicted['wall_s']:.1f} s)"
        )
    summary["controller_parameters"] = hop
    extra: dict[str, dict[str, Any]] = {
        "force-logger": {"autostart": False, "output_dir": str((out / "bags").resolve())},
        "optimiser": {"tau_max": THESIS_TAU_MAX_NM, "omega_max": THESIS_OMEGA_MAX_RAD_S},
        "controller": dict(hop),
    }
    if args.strategy == "optimised":
        extra["optimiser"]["target_apex_m"] = float(args.apex)
    params_files = ({"hardware-bridge": HIL_DRIVE_CONFIGS[args.hil_drives]}
                    if args.stand == "hil" else None)
    specs = node_set(STAND_SETS.get(args.stand, "sim"), LEG, "impedance", args.timing,
                     extra=extra, params_files=params_files)
    log_path = out / "nodes.log"
    log_path.write_text("")
    summary["nodes_log"] = str(log_path)
    echo = (lambda line: print(line, flush=True)) if args.verbose else None
    start_wall = time.monotonic()
    processes = ProcessSet(specs, echo=echo, log_path=log_path)
    monitor: Monitor | None = None
    bag = None
    try:
        processes.start()
        monitor = Monitor()
        from qddleg_msgs_py import names

        bag = start_session(monitor, processes, args.timing, "qddleg hop")
        if args.strategy == "optimised":
            plan_apex = _optimised_plan(monitor, processes, args.stand_timeout)
            predicted = {"fixed_point_m": plan_apex, "eigenvalue": 0.0, "verdict": "stable",
                         "method": "every hop is the plan's push-off from rest at the stand"}
        wait_for_stand(monitor, processes, args.stand_timeout)
        wait_for_command_readers(monitor, processes, 30.0)
        wait_for_recorder_streams(monitor, processes, 30.0)
        if observer is not None:
            observer("standing", processes, summary)
        with monitor.lock:  # flights before the request (a reset stand settling) are no hops
            hop_from_s = monitor.states[-1][0] if monitor.states else -math.inf
        summary["hop_request_stamp_s"] = hop_from_s
        reply = monitor.call(names.HOP_SERVICE, resend_s=5.0, processes=processes)
        if not reply.success:
            raise JumpError(f"hop refused: {reply.message}")
        _progress(reply.message)
        deadline = time.monotonic() + args.timeout

        def finished() -> bool:
            state = monitor.last_controller()
            return state.get("phase") == "damping" or (
                state.get("phase") == "stand" and int(state.get("hops", 0)) >= args.hops
            )

        mark = OBSERVE_EVERY_HOPS
        while not finished():
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                raise JumpError("the hops, the landing and the stand did not come within "
                                f"{args.timeout:g} s")
            monitor.wait(
                lambda mark=mark: finished()
                or int(monitor.last_controller().get("hops", 0)) >= mark,
                remaining, "the hops, the landing and the stand", processes,
            )
            if int(monitor.last_controller().get("hops", 0)) >= mark and not finished():
                if observer is not None:
                    observer(f"hop {mark}", processes, summary)
                _progress(f"{mark} hops")
                mark += OBSERVE_EVERY_HOPS
        final = monitor.last_controller()
        if final.get("phase") == "damping":
            raise JumpError(f"controller went to damping: {final.get('reason')}")
        time.sleep(0.3)
        if observer is not None:
            observer("hopped", processes, summary)
        if bag:
            stopped = monitor.call(names.RECORD_STOP_SERVICE, timeout_s=30.0, processes=processes)
            summary["bag_close"] = stopped.message
        data = _arrays(monitor)
        summary["monitor_samples"] = {"joint_states": len(data["t"]),
                                      "wrench": len(data["wrench_t"])}
    finally:
        if monitor is not None:
            monitor.close()
        summary["node_exit_codes"] = processes.stop()
    summary["wall_time_s"] = time.monotonic() - start_wall
    streams_from = "monitor"
    if bag:
        # the bag holds every message (the in-process monitor may drop samples under load)
        from qddleg_ros.tools.report import _joint, read_streams

        streams = read_streams(Path(bag))
        rail_z = _joint(streams, "position", "rail")
        rail_v = _joint(streams, "velocity", "rail")
        if rail_z is not None and rail_v is not None and len(streams.wrench_t):
            data = {"wrench_t": np.asarray(streams.wrench_t),
                    "force_z": np.asarray(streams.force)[:, 2], "t": np.asarray(streams.state_t),
                    "position": np.column_stack([rail_z]), "velocity": np.column_stack([rail_v])}
            streams_from = "bag"
    summary["apexes_from"] = streams_from
    apexes, flights = hop_apexes(
        data["wrench_t"], data["force_z"], data["t"], data["position"][:, 0],
        data["velocity"][:, 0],
    )
    hopping = [k for k, flight in enumerate(flights) if flight.takeoff_s >= hop_from_s]
    apexes = apexes[hopping]
    summary["apexes_m"] = apexes.tolist()
    summary["hops_measured"] = len(apexes)
    fit: ReturnMapFit | None = None
    excluded = kicked_pairs(len(apexes), config.hop_kick_every)
    summary["kicked_pairs_excluded"] = excluded
    try:
        fit = fit_return_map(apexes, exclude=excluded)
        summary["measured"] = fit.as_dict()
    except ConfigError as error:
        summary["measured"] = {"error": str(error)}
    summary["predicted"] = predicted
    from_hop = apexes[FROM_HOP - 1:]
    summary["worst_error_from_hop_3_pct"] = (
        float(100.0 * np.max(np.abs(from_hop - args.apex)) / args.apex) if len(from_hop) else None
    )
    leg = load_leg_description(config_path(LEG))
    summary["final_height_m"] = float(data["position"][-1, 0])
    summary["lands_and_stands"] = bool(
        final.get("phase") == "stand" and abs(summary["final_height_m"] - leg.stand_height_m)
        < 0.01
    )
    summary["within_5_percent_from_hop_3"] = bool(
        len(apexes) >= args.hops and len(from_hop)
        and np.all(np.abs(from_hop - args.apex) <= TOLERANCE * args.apex)
    )
    summary["bag"] = bag
    figures = out / "figures"
    figures.mkdir(exist_ok=True)
    write_figure(figures / "hop.png", apexes, args.apex, fit, predicted,
                 f"{args.strategy} hopping, {args.timing}, {len(apexes)} hops", excluded)
    summary["figures"] = [str(figures / "hop.png")]
    if bag:
        try:
            from qddleg_ros.tools.report import report

            bag_summary = report(Path(bag), figures, kick_every=config.hop_kick_every)
            summary["bag_hops"] = len(bag_summary.get("jumps", []))
            listed = bag_summary.get("figures", [])
            summary["figures"] += (
                [str(figures / p) for p in listed] if isinstance(listed, list) else []
            )
        except Exception as error:  # noqa: BLE001 - the figures from the bag are an extra
            summary["report_error"] = f"{type(error).__name__}: {error}"
    return summary


def print_table(summary: dict[str, Any]) -> None:
    """Per-hop apexes and the measured map beside the predicted one."""
    apexes = summary["apexes_m"]
    commanded = summary["commanded_apex_m"]
    print(f"\n{summary['strategy']} hopping to {commanded:g} m, {summary['timing']}: "
          f"{len(apexes)} hops")
    print("hop  apex (m)  error")
    for index, apex in enumerate(apexes, start=1):
        print(f"{index:>3}  {apex:8.4f}  {100 * (apex - commanded) / commanded:+6.2f} %")
    measured, predicted = summary.get("measured") or {}, summary.get("predicted") or {}
    print(f"{'':<22}{'predicted':>12}{'measured':>12}   measured interval (95 %)")
    if "slope" in measured:
        fp, lam = measured["fixed_point_interval_m"], measured["slope_interval"]
        print(f"{'fixed point (m)':<22}{predicted.get('fixed_point_m', math.nan):>12.4f}"
              f"{measured['fixed_point_m']:>12.4f}   [{fp[0]:.4f}, {fp[1]:.4f}]")
        print(f"{'eigenvalue':<22}{predicted.get('eigenvalue', math.nan):>12.3f}"
              f"{measured['slope']:>12.3f}   [{lam[0]:.3f}, {lam[1]:.3f}]")
        print(f"{'verdict':<22}{predicted.get('verdict', '-'):>12}{measured['verdict']:>12}")
    else:
        print(f"measured map: {measured.get('error')}")
    print(f"worst error from hop {FROM_HOP} on: {summary['worst_error_from_hop_3_pct']:.2f} %; "
          f"stands again at {summary['final_height_m']:.3f} m")
    print(f"bag: {summary.get('bag')}")


def build_parser() -> argparse.ArgumentParser:
    """The command-line options."""
    parser = argparse.ArgumentParser(prog="qddleg hop", description=__doc__.split("\n")[0])
    parser.add_argument("--apex", type=_positive, default=0.3,
                        help="commanded apex of the carriage (m)")
    parser.add_argument("--hops", type=_count, default=20, help="hops (take-offs)")
    parser.add_argument("--out", default="out/hop", help="folder for bag, figures, logs")
    parser.add_argument("--json", default=None, help="write the summary JSON here")
    parser.add_argument("--strategy", choices=HOP_STRATEGIES, default="impedance",
                        help="impedance: the chapter 3 impedance-plus-thrust law; optimised: "
                        "the optimiser's jump to --apex, every hop from the stand")
    parser.add_argument("--apex-gain", type=float, default=None, metavar="N_PER_M",
                        help="apex feedback gain (hop_apex_gain_n_per_m; 0: the plain law; "
                        "default config/controller.yaml)")
    parser.add_argument("--start-apex", type=_positive, default=None, metavar="METRES",
                        help="the first hop aims here (a perturbed start; default --apex)")
    parser.add_argument("--thrust", type=_positive, default=None, metavar="N",
                        help="thrust force (N) instead of the one the shot stand calibrates")
    parser.add_argument("--kick-every", type=int, default=0, metavar="HOPS",
                        help="perturb: every this many hops the thrust +-(--kick-thrust), "
                        "alternating (hop_kick_every; 0: none); those pairs are left out of "
                        "the fit")
    parser.add_argument("--kick-thrust", type=_positive, default=10.0, metavar="N",
                        help="the kick's thrust change (N)")
    parser.add_argument("--no-predict", action="store_true",
                        help="skip the shooting (the thrust: --thrust or the energy estimate)")
    parser.add_argument("--stand", choices=("sim", "hil"), default="sim",
                        help="sim: the pybullet stand behind the sim bridge; hil: the hardware "
                        "bridge's device code path (simulated drives, Net F/T, rail encoder) "
                        "against the same pybullet stand (qddleg bringup hil)")
    parser.add_argument("--hil-drives", choices=sorted(HIL_DRIVE_CONFIGS), default="mit",
                        help="the hil stand's drive family (MIT CAN or CiA 402)")
    parser.add_argument("--timing", choices=("lockstep", "realtime"), default="lockstep")
    parser.add_argument("--timeout", type=_positive, default=600.0,
                        help="wall time for the hops (s)")
    parser.add_argument("--stand-timeout", type=_positive, default=60.0,
                        help="wall time to wait for the stand pose (s)")
    parser.add_argument("--domain-id", type=int, default=None,
                        help="ROS_DOMAIN_ID for the nodes (default: $ROS_DOMAIN_ID, else random)")
    parser.add_argument("--verbose", action="store_true", help="show the nodes' output")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Hop; exit 0 when the acceptance was met."""
    args = build_parser().parse_args(list(sys.argv if argv is None else argv)[1:])
    problem = check_output_paths(Path(args.out), args.json)
    if problem:
        print(f"qddleg hop: {problem}", file=sys.stderr)
        return 2
    try:
        summary = run(args)
    except (JumpError, ConfigError) as error:
        print(f"qddleg hop: {error} (node output in {Path(args.out) / 'nodes.log'})",
              file=sys.stderr)
        return 1
    summary = _clean(summary)
    print_table(summary)
    if not write_summary("qddleg hop", summary, args.json):
        return 2
    if not (summary["within_5_percent_from_hop_3"] and summary["lands_and_stands"]):
        print("qddleg hop: missed the 5 % target from hop 3 on, or did not stand again",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
