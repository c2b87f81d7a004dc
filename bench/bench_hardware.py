"""Hardware bridge timing: two MIT drives at 1 kHz on the virtual CAN bus; F/T sample latency.

Runs in one process like ``qddleg hardware-bridge`` with ``simulate_motors: true``: the
control loop sends one command per drive per millisecond (deadline-scheduled sleep) on
python-can's ``virtual`` bus and takes the replies. Two ways of serving the simulated drives
are compared side by side: ``pumped`` (the bridge's default: served synchronously right after
the commands are sent, ``sim_motor_thread: false``) and ``threaded`` (their own thread, as
asynchronous as a real bus, ``sim_motor_thread: true``).

Figures:

* missed cycles: cycles in which a drive's reply had not arrived 0.9 ms after the command,
  and loop overruns (a cycle starting more than one period late);
* command -> reply latency per drive (send of the command frame to the reply taken by the
  host, waiting with a blocking receive for up to 0.9 ms after sending: a busy poll would
  hold the GIL and starve the simulated drives' thread for the 5 ms switch interval);
* F/T latest-sample latency: at each 1 kHz poll, the age of the newest record the client holds
  (host receive vs. fake-sensor send times), and the sensor-to-client transit time.
* Net F/T recovery (fake box at 1 kHz, client polled every millisecond, ``trials`` each):
  time from the fault to the first published record of the stream again -- ``restart``
  (client stop, 50 ms, start: the box restarts ``rdt_sequence`` at 1), ``reboot`` (both
  sequences restart while streaming: resynchronised after 3 records), ``stray`` (a 36-byte
  datagram far ahead in sequence from the box's port: the next genuine record), ``lost
  start`` (the first start request lost: retried after ``stale_timeout_s``), ``box forgot
  client`` (the box stops streaming: re-requested with backoff); median and max in ms, and
  whether any injected value was ever published.

* HIL jump (the hardware-in-the-loop stand, docs/hardware.md "HIL"): ``qddleg jump --stand
  hil`` beside ``qddleg jump`` (sim stand), same plan, lockstep: the apex of each and the gap;
  and the HIL device loop (hardware backend + pybullet plant, in-process, holding the stand):
  lockstep cycles per wall second (1 ms of plant time each, 4 physics steps, both drives over
  the virtual bus, one F/T record over UDP), and at 1 kHz on the wall clock (realtime) the
  overruns and the plant time skipped after stalls.
* CiA 402 loop (two simulated CiA 402 drives, canopen on the virtual bus, cyclic synchronous
  torque, as ``config/hardware_bridge_cia402_sim.yaml``): per cycle the host sends both RPDOs
  and one SYNC, then waits (at most 0.9 periods) for the four TPDOs that answer it; the drives
  pumped (served in the loop's thread, the bridge's default) or threaded. Achieved
  SYNC rate, SYNC -> last TPDO latency p50 / p99 per drive, missed cycles (a SYNC sent before
  every TPDO of the previous one had arrived), the loop's work per cycle (and how much of it is
  the simulated drives, pumped) at 1 kHz; then the same at 2, 3, 4, 6 and 8 kHz, and the
  highest rate sustained (achieved >= 95 % of the rate and <= 1 % missed cycles).

Run: ``.venv/bin/python bench/bench_hardware.py [seconds]``.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterator

import numpy as np

from qddleg_core.devices import can_driver as cd
from qddleg_core.devices import mit_protocol as mit
from qddleg_core.devices.fake_netft import FakeNetFt, FakeNetFtConfig
from qddleg_core.devices.netft import NetFtClient, RdtRecord, pack_record


def paced_cycles(duration_s: float, period_s: float, resync: bool = False) -> Iterator[bool]:
    """Yield once per ``period_s`` for ``duration_s`` (deadline-scheduled sleep).

    Yields True for a cycle that starts more than one period late (an overrun); with
    ``resync`` the schedule then restarts from now instead of catching up.
    """
    start = time.perf_counter()
    deadline = start
    while time.perf_counter() - start < duration_s:
        deadline += period_s
        delay = deadline - time.perf_counter()
        late = False
        if delay > 0:
            time.sleep(delay)
        elif delay < -period_s:
            late = True
            if resync:
                deadline = time.perf_counter()
        yield late


def bench_motors(duration_s: float, threaded: bool, period_s: float = 0.001) -> dict[str, float]:
    ranges = mit.load_mit_presets()["thesis_bldc"]
    channel = f"bench_{time.monotonic_ns()}"
    drives = [cd.SimulatedMitDrive(i, ranges, inertia_kg_m2=3.3e-6) for i in (1, 2)]
    sim = cd.SimulatedMotorBus(cd.open_bus("virtual", channel), drives)
    if threaded:
        sim.start()
    joints = [cd.JointMotorConfig(name, i, ranges, 1.0, 0.0, 23.3594)
              for name, i in (("hip", 1), ("knee", 2))]
    host = cd.MotorBus(cd.open_bus("virtual", channel), joints, reply_timeout_s=0.05)
    host.enable()
    time.sleep(0.01)
    if not threaded:
        sim.pump()
    host.poll()
    latencies: list[float] = []
    missed = overruns = cycles = 0
    try:
        for late in paced_cycles(duration_s, period_s, resync=True):
            if late:  # more than one period late: count (the schedule re-synchronised)
                overruns += 1
            host.poll()  # late replies of the previous cycle, if any
            host.command([0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.01, -0.01])
            # wait (blocking receive, GIL released) for this cycle's replies, at most 0.9 ms
            counts = [s.replies for s in host.status]
            if not threaded:
                sim.pump()
            host.poll(wait_s=0.0009)
            waiting = {k for k in (0, 1) if host.status[k].replies == counts[k]}
            latencies += [host.status[k].last_latency_s for k in (0, 1) if k not in waiting]
            if waiting:
                missed += 1
            cycles += 1
    finally:
        host.shutdown()
        host.bus.shutdown()
        sim.stop()
    lat = np.array(latencies) * 1e6
    return {
        "cycles": cycles,
        "rate_hz": cycles / duration_s,
        "missed_cycles": missed,
        "overruns": overruns,
        "latency_p50_us": float(np.percentile(lat, 50)),
        "latency_p99_us": float(np.percentile(lat, 99)),
        "latency_max_us": float(lat.max()),
        "faults": 0.0 if host.fault is None else 1.0,
    }


def bench_cia402(duration_s: float, rate_hz: float = 1000.0,
                 threaded: bool = False) -> dict[str, float]:
    """Two simulated CiA 402 drives and the host loop at ``rate_hz`` (see the docstring)."""
    from qddleg_core.devices import cia402
    from qddleg_core.devices.cia402_units import Cia402JointUnits

    period_s = 1.0 / rate_hz
    channel = f"bench_cia402_{time.monotonic_ns()}"
    drives = [cia402.SimulatedCia402Drive(i, 4096, inertia_kg_m2=3.3e-6) for i in (1, 2)]
    sim = cia402.SimulatedCia402Bus(cd.open_bus("virtual", channel), drives,
                                    threaded=threaded).start()
    joints = [Cia402JointUnits(name, i, 4096, 23.3594, 0.5)
              for name, i in (("hip", 1), ("knee", 2))]
    host = cia402.Cia402Bus(cia402.open_network(cd.open_bus("virtual", channel)), joints,
                            cycle_period_s=period_s, heartbeat_timeout_s=10.0,
                            pdo_timeout_s=10.0, max_missed_cycles=0)
    overruns = cycles = 0
    work_s = pump_s = 0.0
    zeros = np.zeros(2)
    torque = np.array([0.01, -0.01])
    try:
        host.configure()
        host.enable()
        for _ in range(int(0.2 * rate_hz)):  # walk to operation enabled
            host.poll()
            host.command(zeros, zeros, zeros, zeros, zeros, host_torque_nm=zeros)
            sim.pump()
            host.poll(wait_s=0.9 * period_s)
        host.latencies_s.clear()
        missed_before, syncs_before = host.missed_cycles, host.syncs_sent
        started = time.perf_counter()
        for late in paced_cycles(duration_s, period_s, resync=True):
            if late:
                overruns += 1
            work_started = time.perf_counter()
            host.poll()
            host.command(zeros, zeros, zeros, zeros, zeros, host_torque_nm=torque)
            pump_started = time.perf_counter()
            sim.pump()  # pumped: the drives answer now (threaded: nothing to do)
            pump_s += time.perf_counter() - pump_started
            host.poll(wait_s=0.9 * period_s)
            work_s += time.perf_counter() - work_started
            cycles += 1
        elapsed = time.perf_counter() - started
        p50, p99, p_max = host.latency_percentiles_s(50, 99, 100)
        syncs = host.syncs_sent - syncs_before
        missed = host.missed_cycles - missed_before
    finally:
        host.shutdown()
        host.close()
        sim.stop()
    return {
        "rate_hz": rate_hz,
        "sync_rate_hz": syncs / elapsed,
        "missed_cycles": float(missed),
        "missed_percent": 100.0 * missed / max(syncs, 1),
        "overruns": float(overruns),
        "latency_p50_us": p50 * 1e6,
        "latency_p99_us": p99 * 1e6,
        "latency_max_us": p_max * 1e6,
        "cycle_work_us": 1e6 * work_s / max(cycles, 1),
        "of_which_sim_drives_us": 1e6 * pump_s / max(cycles, 1),
        "faults": 0.0 if host.fault is None else 1.0,
        "drives_enabled": float(sum(st.state == cia402.OPERATION_ENABLED
                                    for st in host.status)),
    }


def bench_netft(duration_s: float, period_s: float = 0.001) -> dict[str, float]:
    fake = FakeNetFt(FakeNetFtConfig(port=0, http_port=-1, rate_hz=1000.0)).start()
    client = NetFtClient(sensor_port=fake.port, rate_hz=1000.0)
    client.start()
    ages: list[float] = []
    transits: list[float] = []
    try:
        for _ in paced_cycles(duration_s, period_s):
            client.poll()
            sample = client.latest
            if sample is None:
                continue
            sent = fake.sent_times.get(sample.rdt_sequence)
            if sent is not None:
                ages.append(time.monotonic() - sent)
                transits.append(sample.received_s - sent)
    finally:
        client.close()
        fake.stop()
    age = np.array(ages) * 1e6
    transit = np.array(transits) * 1e6
    return {
        "records": client.records,
        "measured_rate_hz": client.measured_rate_hz(),
        "lost": client.lost,
        "age_p50_us": float(np.percentile(age, 50)),
        "age_p99_us": float(np.percentile(age, 99)),
        "age_max_us": float(age.max()),
        "transit_p50_us": float(np.percentile(transit, 50)),
        "transit_p99_us": float(np.percentile(transit, 99)),
    }


def _poll_until(client: NetFtClient, condition, timeout_s: float = 3.0) -> float:
    """Poll every millisecond until ``condition()``; the time it took (s), or NaN."""
    started = time.monotonic()
    while time.monotonic() - started < timeout_s:
        client.poll()
        if condition():
            return time.monotonic() - started
        time.sleep(0.001)
    return float("nan")


def bench_netft_recovery(trials: int = 10) -> dict[str, tuple[float, float]]:
    """Recovery times (median, max in ms) of the Net F/T client from the fake box's faults."""
    times: dict[str, list[float]] = {"restart": [], "reboot": [], "stray": [],
                                     "lost start": [], "box forgot client": []}
    wrong_values = 0
    with FakeNetFt(FakeNetFtConfig(port=0, http_port=-1, rate_hz=1000.0)).start() as fake:
        with NetFtClient(sensor_port=fake.port, rate_hz=1000.0) as client:
            client.start()
            _poll_until(client, lambda: client.records > 100)
            for _ in range(trials):
                client.stop()
                time.sleep(0.05)
                client.poll()
                client.start()
                marker = client.latest
                times["restart"].append(_poll_until(
                    client, lambda m=marker: client.latest is not m
                    and client.latest.rdt_sequence < 50))
                _poll_until(client, lambda: client.latest.rdt_sequence > 100)
                fake.reboot()
                times["reboot"].append(_poll_until(
                    client, lambda: client.latest.rdt_sequence < 50))
                _poll_until(client, lambda: client.latest.rdt_sequence > 100)
                client.poll()
                marker = client.latest
                stray = RdtRecord(marker.rdt_sequence + 1_000_000, 0, 0,
                                  (0, 0, -999_000_000, 0, 0, 0))
                fake.inject(pack_record(stray))
                times["stray"].append(_poll_until(client, lambda m=marker: client.latest is not m))
                wrong_values += int(abs(client.latest.force_n[2] + 6.47) > 1e-3)
                after = marker.rdt_sequence + 20
                _poll_until(client, lambda a=after: client.latest.rdt_sequence > a)
                wrong_values += int(abs(client.latest.force_n[2] + 6.47) > 1e-3)
                client.poll()
                fake.stop_streaming()
                marker = client.latest
                times["box forgot client"].append(_poll_until(
                    client, lambda m=marker: client.latest is not m
                    and client.latest.rdt_sequence < 50))
            resyncs = client.sequence_resyncs
    for _ in range(trials):
        config = FakeNetFtConfig(port=0, http_port=-1, rate_hz=1000.0, lose_start_requests=1)
        with FakeNetFt(config).start() as fake, NetFtClient(sensor_port=fake.port) as client:
            client.start()
            times["lost start"].append(_poll_until(client, lambda: client.latest is not None))
    figures = {key: (float(np.median(v)) * 1e3, float(np.max(v)) * 1e3)
               for key, v in times.items()}
    figures["published stray values, sequence resyncs"] = (float(wrong_values), float(resyncs))
    return figures


def bench_hil_jump() -> dict[str, float]:
    """Apex of ``qddleg jump --stand hil`` and of the sim stand's ``qddleg jump`` (lockstep)."""
    import json
    import subprocess
    import tempfile
    from pathlib import Path

    apex = {}
    with tempfile.TemporaryDirectory() as folder:
        for name, options in (("hil", ["--stand", "hil"]), ("sim", [])):
            out = Path(folder) / name
            started = time.perf_counter()
            subprocess.run([sys.executable, "-m", "qddleg_ros.cli", "jump", "--out", str(out),
                            "--json", str(out / "summary.json"), *options], check=True,
                           capture_output=True, timeout=300)
            summary = json.loads((out / "summary.json").read_text())
            apex[f"apex {name} (m)"] = float(summary["achieved"]["apex_m"])
            apex[f"wall time {name} jump (s)"] = time.perf_counter() - started
    apex["apex HIL vs sim (%)"] = 100.0 * (apex["apex hil (m)"] / apex["apex sim (m)"] - 1.0)
    return apex


def bench_hil_loop(duration_s: float) -> dict[str, float]:
    """HIL device loop rates (see the module docstring)."""
    from qddleg_core.backend import ActuatorSetpoint
    from qddleg_core.devices.hardware_backend import standing_pose
    from qddleg_core.leg import config_path, load_leg_description
    from qddleg_core.simulation.hil import create_backend

    leg = load_leg_description(config_path("leg_knee_extensor.yaml"))
    hold = ActuatorSetpoint(np.array(standing_pose(leg)), np.zeros(2), np.full(2, 30.0),
                            np.full(2, 0.5), np.zeros(2))
    figures = {}
    for timing in ("lockstep", "realtime"):
        backend = create_backend({"can_interface": "virtual", "simulate_motors": True,
                                  "can_channel": f"bench_hil_{timing}", "timing": timing}, leg)
        try:
            cycles = overruns = 0
            started = time.perf_counter()
            if timing == "lockstep":
                while time.perf_counter() - started < duration_s:
                    backend.advance(0.001, hold)
                    cycles += 1
                figures["lockstep cycles per wall second"] = cycles / (
                    time.perf_counter() - started)
            else:
                for late in paced_cycles(duration_s, 0.001, resync=True):
                    backend.advance(0.001, hold)
                    overruns += int(late)
                    cycles += 1
                assert backend.plant is not None
                figures["realtime 1 kHz cycles per second"] = cycles / (
                    time.perf_counter() - started)
                figures["realtime overruns"] = float(overruns)
                figures["realtime plant time skipped (ms)"] = backend.plant.skipped_s * 1e3
        finally:
            backend.close()
    return figures


def main() -> None:
    duration = float(sys.argv[1]) if len(sys.argv) > 1 and sys.argv[1][0].isdigit() else 5.0
    pumped = bench_motors(duration, threaded=False)
    threaded = bench_motors(duration, threaded=True)
    ft = bench_netft(duration)
    recovery = bench_netft_recovery()
    hil_loop = bench_hil_loop(duration)
    hil_jump = bench_hil_jump()
    cia = bench_cia402(duration, 1000.0)
    cia_threaded = bench_cia402(duration, 1000.0, threaded=True)
    rates = (2000.0, 3000.0, 4000.0, 6000.0, 8000.0)
    sweep = [bench_cia402(min(duration, 3.0), rate) for rate in rates]
    print(f"{'two MIT drives, virtual bus, 1 kHz':<44}{'pumped':>12}{'threaded':>12}")
    for key, value in pumped.items():
        print(f"  {key:<42}{value:>12.1f}{threaded[key]:>12.1f}")
    print(f"{'Net F/T (fake, loopback UDP), 1 kHz poll':<44}{'value':>12}")
    for key, value in ft.items():
        print(f"  {key:<42}{value:>12.1f}")
    print(f"{'Net F/T recovery (fake box, 1 kHz), ms':<44}{'median':>12}{'max':>12}")
    for key, (median, worst) in recovery.items():
        if key.startswith("published"):
            print(f"  {key:<42}{median:>12.0f}{worst:>12.0f}  (counts, all trials)")
        else:
            print(f"  {key:<42}{median:>12.1f}{worst:>12.1f}")
    print(f"{'HIL stand (knee-extensor plan, lockstep jump)':<44}{'value':>12}")
    for key, value in {**hil_jump, **hil_loop}.items():
        print(f"  {key:<42}{value:>12.4g}")
    print(f"{'two CiA 402 drives (canopen, virtual bus), 1 kHz':<44}{'pumped':>12}"
          f"{'threaded':>12}")
    for key, value in cia.items():
        print(f"  {key:<42}{value:>12.1f}{cia_threaded[key]:>12.1f}")
    print(f"{'CiA 402 rate sweep (pumped)':<30}{'rate Hz':>10}{'SYNC Hz':>10}{'missed %':>10}"
          f"{'p50 us':>10}{'p99 us':>10}")
    sustained = 1000.0 if cia["sync_rate_hz"] >= 950.0 and cia["missed_percent"] <= 1.0 else 0.0
    for figures in sweep:
        print(f"{'':<30}{figures['rate_hz']:>10.0f}{figures['sync_rate_hz']:>10.0f}"
              f"{figures['missed_percent']:>10.1f}{figures['latency_p50_us']:>10.0f}"
              f"{figures['latency_p99_us']:>10.0f}")
        if (figures["sync_rate_hz"] >= 0.95 * figures["rate_hz"]
                and figures["missed_percent"] <= 1.0):
            sustained = max(sustained, figures["rate_hz"])
    print(f"  {'highest rate sustained (Hz; thesis: 4000)':<42}{sustained:>12.0f}")


if __name__ == "__main__":
    main()
