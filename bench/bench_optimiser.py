"""Benchmark of the knee-extensor optimiser over the thesis's 10 x 10 grid of limits.

Side by side, on the same NLP (N = 50 unless --nodes):

* ``solvers`` (issue 13): the reference IPOPT (``solver="ipopt"``, today's built-once warm
  solve), IPOPT with the adaptive barrier (``solver="fast"``), the reduced-NLP SQP
  (``solver="sqp"``) and the reduced-NLP interior point (``solver="reduced_ipm"``), warm along
  the serpentine grid and cold at every point (three deterministic starts each), interleaved
  point by point and repeated (``--repeats``) so all see the same machine load; CPU and wall
  medians / p95; the largest |h_max(solver) - h_max(ipopt)|; the detailed leg warm, reference,
  ``fast`` and ``reduced_ipm``, interleaved over the whole grid (a chain per torque row from a
  cold start), with their largest differences; the 10 x 10 sweep (``run_sweep``, 2
  processes, build included) with the reference (one chain per row, the default) and with
  ``reduced_ipm`` (one chain per row, and 5 rows per chain), and its largest difference;
* ``built-once warm``: one KneeExtensorOptimiser, each solve warm-started from the previous
  (grid visited in serpentine order, so neighbours follow each other; the row-major order,
  which jumps from omega 37 back to 23 at every new torque, is reported too);
* ``rebuild per solve``: a new optimiser (CasADi graph + IPOPT instance) and a cold solve at
  every grid point;
* ``scipy SLSQP``: :class:`~qddleg_core.optimisation.slsqp_reference.SlsqpKneeExtensor`,
  warm-started, same serpentine order;
* the ``/qddleg/optimise`` round trip (Trigger call from this process to a node started as a
  separate process): constant limits, and the full client (set tau/omega + solve + plan
  received) over the grid.

Run: ``.venv/bin/python bench/bench_optimiser.py`` (``--quick`` for a 3 x 3 SLSQP grid,
``--no-ros`` to skip the service part).
"""

from __future__ import annotations

import argparse
import os
import random
import subprocess
import sys
import time
from pathlib import Path

# One BLAS thread (before numpy loads): the problems are small, and on a busy 2-core machine
# OpenBLAS threads made SLSQP 20-40x slower. A value set by the caller is kept.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from qddleg_core.optimisation.knee_extensor import (  # noqa: E402
    KneeExtensorConfig,
    KneeExtensorOptimiser,
)
from qddleg_core.optimisation.slsqp_reference import SlsqpKneeExtensor  # noqa: E402

TAUS = np.linspace(6.2, 9.7, 10)
OMEGAS = np.linspace(23.0, 37.0, 10)


def grid(serpentine: bool, taus=TAUS, omegas=OMEGAS) -> list[tuple[float, float]]:
    points = []
    for i, tau in enumerate(taus):
        row = omegas[::-1] if (serpentine and i % 2) else omegas
        points += [(float(tau), float(omega)) for omega in row]
    return points


def stats_ms(values_s: list[float]) -> str:
    ms = np.array(values_s) * 1e3
    return f"median {np.median(ms):8.2f}  p95 {np.percentile(ms, 95):8.2f}  max {ms.max():8.2f}"


def bench_warm(config: KneeExtensorConfig, serpentine: bool) -> tuple[list[float], dict]:
    optimiser = KneeExtensorOptimiser(config)
    optimiser.solve()  # the first (cold) solve is not part of the sweep
    times, heights, iterations, failures, cpu = [], {}, [], 0, []
    for tau, omega in grid(serpentine):
        start_cpu = time.process_time()
        plan = optimiser.solve(tau, omega)
        cpu.append(time.process_time() - start_cpu)
        times.append(plan.solve_time_s)
        iterations.append(plan.iterations)
        heights[(tau, omega)] = plan.h_max_m
        failures += not plan.success
    return times, {
        "heights": heights,
        "iterations": iterations,
        "failures": failures,
        "build_s": optimiser.build_time_s,
        "cpu": cpu,
    }


def bench_rebuild(config: KneeExtensorConfig) -> tuple[list[float], list[float], dict]:
    totals, solves, heights, cpu = [], [], {}, []
    for tau, omega in grid(False):
        start = time.perf_counter()
        start_cpu = time.process_time()
        optimiser = KneeExtensorOptimiser(config)
        plan = optimiser.solve(tau, omega)
        totals.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
        solves.append(plan.solve_time_s)
        heights[(tau, omega)] = plan.h_max_m
    heights["cpu"] = cpu
    return totals, solves, heights


def bench_slsqp(config: KneeExtensorConfig, quick: bool) -> tuple[list[float], dict]:
    reference = SlsqpKneeExtensor(config)
    reference.solve()
    taus, omegas = (TAUS[::4], OMEGAS[::4]) if quick else (TAUS, OMEGAS)
    times, heights, failures, cpu = [], {}, 0, []
    for tau, omega in grid(True, taus, omegas):
        start_cpu = time.process_time()
        plan = reference.solve(tau, omega)
        cpu.append(time.process_time() - start_cpu)
        times.append(plan.solve_time_s)
        heights[(tau, omega)] = plan.h_max_m
        failures += not plan.success
    return times, {"heights": heights, "failures": failures, "cpu": cpu}


def _percentiles_ms(values_s: list[float]) -> str:
    ms = np.array(values_s) * 1e3
    return f"median {np.median(ms):7.2f}  p95 {np.percentile(ms, 95):7.2f}"


def bench_solvers(config: KneeExtensorConfig, repeats: int) -> None:
    """The reference and the fast solver side by side (interleaved), plus the detailed leg and
    the sweep; prints the table."""
    names = ("ipopt", "fast", "sqp", "reduced_ipm")
    solvers = {name: KneeExtensorOptimiser(config, solver=name) for name in names}
    wall: dict[str, list[float]] = {f"{n} {m}": [] for n in solvers for m in ("warm", "cold")}
    cpu: dict[str, list[float]] = {key: [] for key in wall}
    iterations: dict[str, list[int]] = {key: [] for key in wall}
    heights: dict[str, dict[tuple[float, float], float]] = {key: {} for key in wall}
    fallbacks = {name: 0 for name in solvers}
    for _ in range(repeats):
        for optimiser in solvers.values():
            optimiser.reset()
            optimiser.solve(*grid(True)[0])
        for point in grid(True):
            for mode in ("warm", "cold"):
                for name, optimiser in solvers.items():
                    key = f"{name} {mode}"
                    if mode == "cold":
                        previous = (optimiser._previous, optimiser._reduced_multipliers)
                        optimiser.reset()
                    start_cpu = time.process_time()
                    plan = optimiser.solve(*point)
                    cpu[key].append(time.process_time() - start_cpu)
                    if mode == "cold":  # keep the warm chain going
                        optimiser._previous, optimiser._reduced_multipliers = previous
                    wall[key].append(plan.solve_time_s)
                    iterations[key].append(plan.iterations)
                    heights[key][point] = plan.h_max_m
                    fallbacks[name] += int(plan.extras.get("fallback", 0.0))
    print(
        f"\nsolvers side by side, {repeats} x 100 solves each, interleaved; load average "
        f"{os.getloadavg()[0]:.2f} on {os.cpu_count()} cores"
    )
    print(f"  {'solve':<28}{'wall (ms)':<30}{'CPU (ms)':<30}iterations")
    for key in wall:
        print(
            f"  {key:<28}{_percentiles_ms(wall[key]):<30}{_percentiles_ms(cpu[key]):<30}"
            f"{np.median(iterations[key]):.0f}"
        )
    for name in names[1:]:
        for mode in ("warm", "cold"):
            other, reference = heights[f"{name} {mode}"], heights[f"ipopt {mode}"]
            diff = max(abs(other[p] - reference[p]) for p in grid(True))
            print(f"  max |h_max({name}) - h_max(ipopt)| {mode}: {diff:.2e} m")
        print(f"  {name}-solver fallbacks to IPOPT: {fallbacks[name]}")

    from qddleg_core.leg import load_leg_description
    from qddleg_core.optimisation.detailed_leg import DetailedLegOptimiser

    # The detailed leg over the whole thesis grid (box limits): each torque row is a chain from
    # a cold start (as the sweep's chains), the three solvers interleaved point by point.
    legs = {
        name: DetailedLegOptimiser(load_leg_description(), config, solver=name)
        for name in ("ipopt", "fast", "reduced_ipm")
    }
    leg_wall: dict[str, list[float]] = {name: [] for name in legs}
    leg_cpu: dict[str, list[float]] = {name: [] for name in legs}
    leg_iterations: dict[str, list[int]] = {name: [] for name in legs}
    leg_heights: dict[str, list[float]] = {name: [] for name in legs}
    leg_fallbacks = 0
    for _ in range(repeats):
        for tau in TAUS[::-1]:
            for leg in legs.values():
                leg.reset()
            for omega in OMEGAS[::-1]:
                for name, leg in legs.items():
                    start_cpu = time.process_time()
                    plan = leg.solve(tau_max_nm=float(tau), omega_max_rad_s=float(omega))
                    used_cpu = time.process_time() - start_cpu
                    leg_heights[name].append(plan.h_max_m)
                    if plan.extras.get("warm_started"):
                        leg_cpu[name].append(used_cpu)
                        leg_wall[name].append(plan.solve_time_s)
                        leg_iterations[name].append(plan.iterations)
                    leg_fallbacks += int(plan.extras.get("fallback", 0.0))
    for name in legs:
        print(
            f"  {'detailed leg warm (' + name + ')':<28}{_percentiles_ms(leg_wall[name]):<30}"
            f"{_percentiles_ms(leg_cpu[name]):<30}{np.median(leg_iterations[name]):.0f}"
        )
    for name in ("fast", "reduced_ipm"):
        leg_diff = max(abs(a - b) for a, b in zip(leg_heights[name], leg_heights["ipopt"]))
        print(f"  max |h_max(detailed {name}) - h_max(detailed ipopt)| over the grid: "
              f"{leg_diff:.2e} m")
    print(f"  detailed leg reduced_ipm fallbacks to IPOPT: {leg_fallbacks}")

    from qddleg_core.studies import sweep

    # (solver, rows per chain, processes): one chain of all ten rows runs in this process (no
    # pool to start: on two cores its start-up costs more than the second process gains)
    variants = (("ipopt", 1, 2), ("reduced_ipm", 1, 2), ("reduced_ipm", 5, 2),
                ("reduced_ipm", 10, 1))
    walls: dict[tuple[str, int, int], list[float]] = {variant: [] for variant in variants}
    surfaces: dict[tuple[str, int, int], np.ndarray] = {}
    converged: dict[tuple[str, int, int], int] = {}
    for _ in range(repeats):
        for solver, rows_per_chain, processes in variants:
            sweep._SOLVERS.clear()  # every run pays its own solver build
            started = time.perf_counter()
            result = sweep.run_sweep(
                sweep.SweepGrid.from_ranges(6.2, 9.7, 10, 23.0, 37.0, 10),
                factory=sweep.KneeExtensorFactory(solver=solver),
                workers=processes,
                rows_per_chain=rows_per_chain,
            )
            variant = (solver, rows_per_chain, processes)
            walls[variant].append(time.perf_counter() - started)
            surfaces[variant] = result.h_max_matrix()
            converged[variant] = result.success_count
    for variant in variants:
        solver, rows_per_chain, processes = variant
        diff = float(np.max(np.abs(surfaces[variant] - surfaces[variants[0]])))
        print(
            f"  sweep 10 x 10 {solver:<11} {rows_per_chain:>2} row(s)/chain, {processes} "
            f"process{'es' if processes > 1 else ''}, build "
            f"included: wall median {np.median(walls[variant]):.2f} s (min "
            f"{min(walls[variant]):.2f}, max {max(walls[variant]):.2f}), converged "
            f"{converged[variant]}/100, max |h_max - ipopt sweep| {diff:.2e} m"
        )
    print(f"  load average {os.getloadavg()[0]:.2f}")


def bench_service(config_file: Path, calls: int) -> dict[str, list[float]] | str:
    """Round trips against a node started as a separate process."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("ROS_DOMAIN_ID", str(random.SystemRandom().randint(101, 200)))
    os.environ.update({k: env[k] for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID")})
    try:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from std_srvs.srv import Trigger

        from qddleg_msgs_py.client import optimise
        from qddleg_msgs_py.names import OPTIMISE_SERVICE
    except ImportError as error:
        return f"skipped ({error})"
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "qddleg_ros.cli",
            "optimiser",
            "--ros-args",
            "--params-file",
            str(config_file),
        ],
        cwd=REPO,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node("bench_optimiser_probe", context=context)
    executor = SingleThreadedExecutor(context=context)
    try:
        client = node.create_client(Trigger, OPTIMISE_SERVICE)
        if not client.wait_for_service(timeout_sec=30.0):
            return "skipped (service did not appear)"
        executor.add_node(node)
        trigger: list[float] = []
        for k in range(calls + 3):
            start = time.perf_counter()
            future = client.call_async(Trigger.Request())
            executor.spin_until_future_complete(future, timeout_sec=10.0)
            elapsed = time.perf_counter() - start
            if not (future.done() and future.result().success):
                return "failed (service call)"
            if k >= 3:  # the first calls include discovery and the cold solve
                trigger.append(elapsed)
        executor.remove_node(node)
        full: list[float] = []
        for tau, omega in grid(True):
            start = time.perf_counter()
            optimise(node, timeout_s=10.0, tau_max=tau, omega_max=omega)
            full.append(time.perf_counter() - start)
        return {"trigger": trigger, "client": full}
    finally:
        executor.shutdown(timeout_sec=0.0)
        node.destroy_node()
        rclpy.shutdown(context=context)
        process.terminate()
        try:
            process.wait(10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(5)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--nodes", type=int, default=50)
    parser.add_argument("--quick", action="store_true", help="3 x 3 grid for SLSQP")
    parser.add_argument("--no-ros", action="store_true", help="skip the service round trip")
    parser.add_argument("--calls", type=int, default=50, help="constant-limit Trigger calls")
    parser.add_argument("--repeats", type=int, default=3, help="repeats of the solver table")
    parser.add_argument(
        "--solvers-only", action="store_true", help="only the solver table (issue 13)"
    )
    args = parser.parse_args([] if argv is None else argv)
    config_file = REPO / "config" / "optimiser.yaml"
    config = KneeExtensorConfig.load(config_file).replace(node_count=args.nodes)
    print(
        f"knee-extensor NLP, N = {config.node_count}, {6 + 4 * config.node_count} variables, "
        f"grid tau {TAUS[0]}..{TAUS[-1]} N m x omega {OMEGAS[0]}..{OMEGAS[-1]} rad/s"
    )

    bench_solvers(config, args.repeats)
    if args.solvers_only:
        return 0

    warm, warm_info = bench_warm(config, serpentine=True)
    warm_rowmajor, rowmajor_info = bench_warm(config, serpentine=False)
    totals, rebuild_solves, rebuild_heights = bench_rebuild(config)
    rebuild_cpu = rebuild_heights.pop("cpu")
    slsqp, slsqp_info = bench_slsqp(config, args.quick)

    print(
        f"\nper-solve wall time over the grid (ms); load average {os.getloadavg()[0]:.1f} "
        f"on {os.cpu_count()} cores"
    )
    print(
        f"  built-once warm (serpentine) : {stats_ms(warm)}   "
        f"iterations median {np.median(warm_info['iterations']):.0f}, "
        f"failures {warm_info['failures']}"
    )
    print(
        f"  built-once warm (row-major)  : {stats_ms(warm_rowmajor)}   "
        f"iterations median {np.median(rowmajor_info['iterations']):.0f}, "
        f"failures {rowmajor_info['failures']}"
    )
    print(f"  rebuild per solve (total)    : {stats_ms(totals)}")
    print(
        f"  rebuild per solve (solve)    : {stats_ms(rebuild_solves)}   "
        f"(build alone {np.median(np.array(totals) - np.array(rebuild_solves)) * 1e3:.1f} ms)"
    )
    print(
        f"  scipy SLSQP warm ({len(slsqp)} pts)    : {stats_ms(slsqp)}   "
        f"failures {slsqp_info['failures']}"
    )

    print("\nper-solve CPU time of this process (ms; insensitive to other jobs' load)")
    print(f"  built-once warm (serpentine) : {stats_ms(warm_info['cpu'])}")
    print(f"  built-once warm (row-major)  : {stats_ms(rowmajor_info['cpu'])}")
    print(f"  rebuild per solve (total)    : {stats_ms(rebuild_cpu)}")
    print(f"  scipy SLSQP warm             : {stats_ms(slsqp_info['cpu'])}")

    heights = warm_info["heights"]
    diff_rebuild = max(abs(heights[k] - rebuild_heights[k]) for k in heights)
    diff_slsqp = max(abs(heights[k] - v) for k, v in slsqp_info["heights"].items())
    print(
        "\nagreement of h_max (m): warm vs rebuild "
        f"{diff_rebuild:.2e}, warm vs SLSQP {diff_slsqp:.2e}"
    )

    print("\nh_max (m) over the grid (rows tau_max N m, columns omega_max rad/s)")
    print("  tau\\omega " + " ".join(f"{w:6.2f}" for w in OMEGAS))
    for tau in TAUS:
        print(
            f"  {tau:8.3f} " + " ".join(f"{heights[(float(tau), float(w))]:6.3f}" for w in OMEGAS)
        )

    if not args.no_ros:
        service = bench_service(config_file, args.calls)
        print("\n/qddleg/optimise round trip (ms), node in a separate process")
        if isinstance(service, str):
            print(f"  {service}")
        else:
            trigger = np.array(service["trigger"]) * 1e3
            full = np.array(service["client"]) * 1e3
            print(
                f"  Trigger, constant limits ({len(trigger)} calls): p50 "
                f"{np.percentile(trigger, 50):.2f}  p95 {np.percentile(trigger, 95):.2f}"
            )
            print(
                f"  client.optimise over the grid ({len(full)} calls; set 2 parameters + "
                f"solve + plan): p50 {np.percentile(full, 50):.2f}  "
                f"p95 {np.percentile(full, 95):.2f}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
