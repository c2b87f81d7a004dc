"""``qddleg fake-netft``: a fake ATI Net F/T streaming RDT records on 127.0.0.1.

Example::

    qddleg fake-netft --port 49152 --rate-hz 1000 --weight-n 6.47 --pulse-n 40 --pulse-start-s 2
"""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Sequence

from qddleg_core.devices.fake_netft import FakeNetFt, FakeNetFtConfig


def build_parser() -> argparse.ArgumentParser:
    """The command-line options."""
    parser = argparse.ArgumentParser(prog="qddleg fake-netft",
                                     description="a fake ATI Net F/T streaming RDT records")
    parser.add_argument("--address", default="127.0.0.1",
                        help="address to bind (default %(default)s)")
    parser.add_argument("--port", type=int, default=49152,
                        help="RDT UDP port (default %(default)s)")
    parser.add_argument("--rate-hz", type=float, default=1000.0, help="records per second")
    parser.add_argument("--counts-per-force", type=float, default=1e6,
                        help="cfgcpf: counts per force unit (N)")
    parser.add_argument("--counts-per-torque", type=float, default=1e6,
                        help="cfgcpt: counts per torque unit (--torque-unit)")
    parser.add_argument("--weight-n", type=float, default=6.47,
                        help="steady load pressing on the sensor (N)")
    parser.add_argument("--pulse-n", type=float, default=0.0, help="extra load of the pulse (N)")
    parser.add_argument("--pulse-start-s", type=float, default=1.0,
                        help="pulse start after streaming starts (s)")
    parser.add_argument("--pulse-duration-s", type=float, default=0.2, help="pulse length (s)")
    parser.add_argument("--noise-n", type=float, default=0.0,
                        help="Gaussian force noise (N, 1 sigma)")
    parser.add_argument("--drop-every", type=int, default=0,
                        help="drop every n-th record (0: none)")
    parser.add_argument("--status", type=lambda text: int(text, 0), default=0,
                        help="status word to send (e.g. 0x80000000)")
    parser.add_argument("--stop-after-s", type=float, default=0.0,
                        help="stop sending this long after streaming starts (0: never)")
    parser.add_argument("--garbage-every", type=int, default=0,
                        help="send a malformed packet every n-th record (0: never)")
    parser.add_argument("--http-port", type=int, default=80,
                        help="TCP port of the calibration page /netftapi2.xml (default "
                             "%(default)s as a box; 0: any free port, -1: none)")
    parser.add_argument("--torque-unit", default="Nm",
                        help="the box's torque unit scfgtu, counts per torque are per it "
                             "(default %(default)s)")
    parser.add_argument("--duration-s", type=float, default=0.0,
                        help="exit after this long (0: run until Ctrl-C)")
    return parser


def main(args: Sequence[str] | None = None) -> int:
    """Run the fake sensor. ``args`` is a full argv (program name first)."""
    argv = list(sys.argv if args is None else args)[1:]
    options = build_parser().parse_args(argv)
    if options.rate_hz <= 0.0:
        print("qddleg fake-netft: --rate-hz must be > 0", file=sys.stderr)
        return 2
    config = FakeNetFtConfig(
        address=options.address, port=options.port, rate_hz=options.rate_hz,
        counts_per_force=options.counts_per_force, counts_per_torque=options.counts_per_torque,
        weight_n=options.weight_n, pulse_n=options.pulse_n,
        pulse_start_s=options.pulse_start_s, pulse_duration_s=options.pulse_duration_s,
        noise_n=options.noise_n, drop_every=options.drop_every, status=options.status,
        stop_after_s=options.stop_after_s, garbage_every=options.garbage_every,
        http_port=options.http_port, torque_unit=options.torque_unit,
    )
    try:
        sensor = FakeNetFt(config)
    except OSError as error:
        print(f"qddleg fake-netft: cannot bind {options.address}:{options.port}: {error}",
              file=sys.stderr)
        return 1
    # SIGINT too: a shell's background job starts with SIGINT ignored (no KeyboardInterrupt)
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: sensor.request_stop())
    print(f"fake Net F/T on {options.address}:{sensor.port}, {options.rate_hz:g} Hz", flush=True)
    if sensor.http_port >= 0:
        print(f"calibration page http://{options.address}:{sensor.http_port}/netftapi2.xml",
              flush=True)
    elif sensor.http_error:
        print(f"qddleg fake-netft: {sensor.http_error}", file=sys.stderr, flush=True)
    try:
        sensor.run(options.duration_s)
    except KeyboardInterrupt:
        pass
    finally:
        sensor.close_http()
        sensor.socket.close()
    print(f"fake Net F/T: sent {sensor.records_sent} records", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
