"""Hopping soak: 200 hops in lockstep through the whole stack (``qddleg hop``'s run).

Prints, side by side: every node's resident memory (VmRSS from /proc) when the leg stands
before the first hop and when it stands again after the last, the recorded messages against
the samples the run produced (lockstep publishes one joint state and one wrench per 1 ms
period: the bag must hold every period between its first and last stamp), and the hop figures
(apexes within 5 %, the fitted map).

    .venv/bin/python bench/bench_hop_soak.py [--hops 200] [--out out/bench_hop_soak]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np


def rss_kib(pid: int) -> int | None:
    """Resident set size of ``pid`` (KiB), None when it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def bag_counts(bag: Path) -> dict[str, Any]:
    """Messages per topic in the bag and, for the streams, the stamps' coverage of the 1 ms
    lockstep periods."""
    from qddleg_ros.tools.report import read_streams

    streams = read_streams(bag)
    state_t = np.asarray(streams.state_t)
    wrench_t = np.asarray(streams.wrench_t)
    periods = int(round((state_t[-1] - state_t[0]) * 1000.0)) + 1 if len(state_t) else 0
    return {
        "counts": dict(streams.counts),
        "joint_states": len(state_t),
        "wrench": len(wrench_t),
        "periods": periods,
        "distinct_state_stamps": len(np.unique(np.round(state_t * 1e6))),
    }


def main(argv: list[str] | None = None) -> int:
    """Run the soak and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--hops", type=int, default=200)
    parser.add_argument("--apex", type=float, default=0.3)
    parser.add_argument("--out", default="out/bench_hop_soak")
    options = parser.parse_args(sys.argv[1:] if argv is None else argv)
    from qddleg_ros.tools import hop

    args = hop.build_parser().parse_args(
        ["--apex", str(options.apex), "--hops", str(options.hops), "--out", options.out,
         "--timeout", str(30.0 * options.hops)]
    )
    Path(options.out).mkdir(parents=True, exist_ok=True)
    memory: dict[str, dict[str, int | None]] = {}

    def observe(stage: str, processes: Any, summary: dict[str, Any]) -> None:
        del summary
        for name, process in processes.processes.items():
            memory.setdefault(name, {})[stage] = rss_kib(process.pid)

    summary = hop.run(args, observer=observe)
    apexes = np.array(summary["apexes_m"])
    print(f"\nhopping soak: {len(apexes)} hops at {options.apex} m (apexes from the "
          f"{summary['apexes_from']}), lockstep, {summary['wall_time_s']:.0f} s wall")
    stages = list(next(iter(memory.values())).keys()) if memory else []
    print("RSS (MiB): standing before the first hop, every 50 hops, standing after the last")
    print(f"{'node':<16}" + "".join(f"{stage:>10}" for stage in stages) + f"{'change':>9}")
    for name, values in memory.items():
        cells = "".join(
            f"{values[stage] / 1024:>10.1f}" if values.get(stage) else f"{'-':>10}"
            for stage in stages
        )
        start, end = values.get("standing"), values.get("hopped")
        change = f"{100.0 * (end - start) / start:>8.1f}%" if start and end else ""
        print(f"{name:<16}{cells}{change}")
    if summary.get("bag"):
        counts = bag_counts(Path(summary["bag"]))
        print(f"bag: {counts['joint_states']} joint states ({counts['distinct_state_stamps']} "
              f"distinct stamps) and {counts['wrench']} wrenches over {counts['periods']} "
              f"periods of 1 ms; monitor saw {summary['monitor_samples']}")
        print(f"bag topics: {counts['counts']}")
    worst = summary["worst_error_from_hop_3_pct"]
    measured = summary.get("measured") or {}
    print(f"apex from hop 3 on: worst {worst:.2f} % of {options.apex} m; fitted map: fixed "
          f"point {measured.get('fixed_point_m', float('nan')):.4f} m, eigenvalue "
          f"{measured.get('slope', float('nan')):.3f}; predicted "
          f"{summary['predicted']['fixed_point_m']:.4f} m, "
          f"{summary['predicted']['eigenvalue']:.3f}; node exit codes "
          f"{summary['node_exit_codes']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
