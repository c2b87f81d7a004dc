"""The jump on the wall clock, on a loaded machine, against the lockstep run.

One ``qddleg jump --timing lockstep`` run, then ``--runs`` consecutive ``qddleg jump --timing
realtime`` runs (each a fresh bring-up, as a user runs them) with 0, 1 and 2 CPU-burning
processes beside them (``python -c "while True: pass"``, at normal priority). Printed side by
side: apex, take-off velocity, stance time, peak ground force; the push-off's start delay (how
late the bridge received the jump trajectory after its start stamp: it then starts late but
whole) and the force onset's offset from the planned push-off start against the lockstep run's;
the worst gap between two controller messages at the bridge; whether the leg landed and stood.

Target (issue 11): every run lands and stands, and apex and take-off velocity within 5 % of
the lockstep run in at least 9 of 10 runs at every load level.

Run: ``.venv/bin/python bench/bench_realtime_jump.py [--runs 10] [--loads 0,1,2]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
PYTHON = sys.executable


KEPT = REPO / "out" / "bench_realtime_jump"
"""Where the node logs of failed runs are kept (the runs themselves live in a temporary
folder that is removed at the end)."""


def run_jump(out: Path, timing: str) -> dict:
    summary = out / "summary.json"
    completed = subprocess.run(
        [PYTHON, "-m", "qddleg_ros.cli", "jump", "--timing", timing, "--out", str(out),
         "--json", str(summary)],
        cwd=REPO, capture_output=True, text=True, timeout=400, check=False,
    )
    if not summary.exists() or completed.returncode != 0:
        KEPT.mkdir(parents=True, exist_ok=True)
        kept = KEPT / f"{out.name}.nodes.log"
        log = out / "nodes.log"
        kept.write_text((log.read_text(errors="replace") if log.exists() else "")
                        + completed.stdout + completed.stderr)
        print(f"  ({out.name}: exit code {completed.returncode}, node output kept in {kept})",
              flush=True)
    if not summary.exists():
        return {"error": (completed.stderr or completed.stdout).strip().splitlines()[-1:]}
    data = json.loads(summary.read_text())
    data["returncode"] = completed.returncode
    return data


def row(summary: dict, lockstep: dict | None) -> dict:
    if "error" in summary:
        return {"error": summary["error"]}
    run = summary["runs"][0]
    bridge = run.get("bridge", {})
    onset = run.get("push_start_force_s", float("nan")) - (run.get("push_start_s") or 0.0)
    values = {
        "apex_m": run["apex_m"],
        "take_off_velocity_m_s": run["take_off_velocity_m_s"],
        "stance_time_s": run["stance_time_s"],
        "peak_ground_force_n": run["peak_ground_force_n"],
        "late_ms": bridge.get("max_late_ms", float("nan")),
        "onset_ms": 1e3 * onset,
        "gap_ms": bridge.get("controller_gap_max_ms", float("nan")),
        "stands": bool(summary["lands_and_stands"]),
    }
    if lockstep is not None:
        reference = lockstep["runs"][0]
        reference_onset = reference["push_start_force_s"] - reference["push_start_s"]
        values["onset_ms"] -= 1e3 * reference_onset
        for key in ("apex_m", "take_off_velocity_m_s"):
            values[f"{key}_gap"] = values[key] / reference[key] - 1.0
    return values


def burners(count: int) -> list[subprocess.Popen[bytes]]:
    return [
        subprocess.Popen([PYTHON, "-c", "while True: pass"]) for _ in range(count)
    ]


def print_table(label: str, rows: list[dict]) -> int:
    """The rows of one load level; returns how many are within 5 % on apex and v_to."""
    print(f"\n{label}")
    print(f"{'run':>4} {'apex m':>8} {'gap':>7} {'v_to m/s':>9} {'gap':>7} {'T_st ms':>8} "
          f"{'F_pk N':>7} {'late ms':>8} {'onset ms':>9} {'gap ms':>7} {'stands':>7}")
    within = 0
    for k, values in enumerate(rows, start=1):
        if "error" in values:
            print(f"{k:>4} failed: {values['error']}")
            continue
        apex_gap = values.get("apex_m_gap", 0.0)
        v_gap = values.get("take_off_velocity_m_s_gap", 0.0)
        ok = abs(apex_gap) <= 0.05 and abs(v_gap) <= 0.05 and values["stands"]
        within += int(ok)
        print(f"{k:>4} {values['apex_m']:8.4f} {100 * apex_gap:6.2f}% "
              f"{values['take_off_velocity_m_s']:9.4f} {100 * v_gap:6.2f}% "
              f"{1e3 * values['stance_time_s']:8.1f} {values['peak_ground_force_n']:7.1f} "
              f"{values['late_ms']:8.1f} {values['onset_ms']:9.2f} {values['gap_ms']:7.1f} "
              f"{str(values['stands']):>7}")
    print(f"within 5 % of lockstep (apex and v_to) and standing: {within} of {len(rows)}")
    return within


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--loads", default="0,1,2", help="CPU burners per level")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    loads = [int(v) for v in args.loads.split(",") if v.strip()]
    print(f"bench_realtime_jump: load average {os.getloadavg()[0]:.2f} before starting")
    with tempfile.TemporaryDirectory(prefix="qddleg-bench-rt-") as folder:
        root = Path(folder)
        lockstep = run_jump(root / "lockstep", "lockstep")
        if "error" in lockstep:
            print(f"lockstep run failed: {lockstep['error']}")
            return
        reference = row(lockstep, None)
        print(f"\nlockstep: apex {reference['apex_m']:.4f} m, v_to "
              f"{reference['take_off_velocity_m_s']:.4f} m/s, T_st "
              f"{1e3 * reference['stance_time_s']:.1f} ms, peak "
              f"{reference['peak_ground_force_n']:.1f}"
              f" N (plan h_max {lockstep['predicted']['apex_m']:.4f} m)")
        for load in loads:
            procs = burners(load)
            try:
                rows = [row(run_jump(root / f"rt{load}_{k}", "realtime"), lockstep)
                        for k in range(args.runs)]
            finally:
                for proc in procs:
                    proc.kill()
                    proc.wait()
            print_table(f"realtime, {load} CPU burner(s) beside", rows)


if __name__ == "__main__":
    main()
