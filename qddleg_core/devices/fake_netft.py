"""A fake ATI Net F/T on loopback UDP, written from the RDT protocol (:mod:`.netft`).

It behaves like a box:

* it listens on ``address:port`` (default 127.0.0.1:49152) for RDT requests and answers
  from that address and port to the requester's address and port;
* a start request (``0x0002`` realtime, ``0x0003`` buffered, ``0x0004`` multi-unit) restarts
  ``rdt_sequence`` at 1 and sends ``sample_count`` records (0 = until stopped); the
  profile's time restarts when no stream was running. Buffered: ``buffer_size`` records per
  datagram (``comrdtbsiz``), same record rate. Multi-unit: answered like realtime streaming to
  the requester (the synchronisation of several boxes is not modelled);
* ``ft_sequence`` counts the internal 7 kHz samples: it steps by ``round(7000 / rate_hz)``
  per record and keeps counting across start requests (a reboot resets it);
* ``0x0000`` stops, ``0x0042`` biases (the counts at that instant become the zero), other
  commands are recorded and ignored;
* the calibration page ``/netftapi2.xml`` is served over HTTP on ``address:http_port``
  (default 80 as a box; tests use 0 = an ephemeral port, -1 = none; a port that cannot be
  bound leaves the fake without a page, :attr:`FakeNetFt.http_error` says why) with
  ``cfgcpf``, ``cfgcpt`` (counts per ``force_unit``/``torque_unit``), ``scfgfu``,
  ``scfgtu``, ``comrdtrate``, ``comrdtbsiz``, ``setcfgsel``, ``cfgcalsel``, ``cfgcalsn``,
  ``prodname``, ``runrate``.

Profile, in the sensor frame (z up, the foot pressing down on the plate gives a negative Fz):
``Fz = -(weight_n + pulse_n while pulse_start_s <= t < pulse_start_s + pulse_duration_s)``
with ``t`` from the start of streaming, plus optional Gaussian noise; constant torques
``torque_nm`` (N m). Or, with a ``wrench_source`` (:attr:`FakeNetFt.wrench_source`, e.g. the
hardware-in-the-loop stand's ground force in sensor axes, :mod:`qddleg_core.simulation.hil`),
whatever that source says at the record's instant (noise still added).

Fault injection: ``drop_every`` (skip every n-th record, the sequence still advances, so the
client sees a gap), ``status`` (status word sent; :meth:`FakeNetFt.set_status`),
``stop_after_s`` (go silent), ``garbage_every`` (send a malformed packet every n records),
``lose_start_requests`` (ignore the first n start requests); :meth:`FakeNetFt.reboot` (both
sequences restart, streaming resumes or not), :meth:`FakeNetFt.stop_streaming` (forget the
client, as a box that lost it), :meth:`FakeNetFt.inject` (send any datagram from the box's
port).
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np

from qddleg_core.devices import netft

INTERNAL_RATE_HZ = 7000.0
"""The box's internal sample rate that ``ft_sequence`` counts."""

_STREAM_COMMANDS = (netft.CMD_START_REALTIME_STREAMING, netft.CMD_START_BUFFERED_STREAMING,
                    netft.CMD_START_MULTI_UNIT_STREAMING)


@dataclass
class FakeNetFtConfig:
    """Settings of the fake sensor (see the module docstring).

    ``counts_per_force``/``counts_per_torque`` are the box's ``cfgcpf``/``cfgcpt``: counts per
    ``force_unit``/``torque_unit`` (with the defaults N and N m they are counts per N and N m).
    """

    address: str = "127.0.0.1"
    port: int = netft.RDT_PORT
    rate_hz: float = 1000.0
    counts_per_force: float = netft.DEFAULT_COUNTS_PER_UNIT
    counts_per_torque: float = netft.DEFAULT_COUNTS_PER_UNIT
    force_unit: str = "N"
    torque_unit: str = "Nm"
    weight_n: float = 6.47
    pulse_n: float = 0.0
    pulse_start_s: float = 1.0
    pulse_duration_s: float = 0.2
    noise_n: float = 0.0
    torque_nm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    drop_every: int = 0
    status: int = 0
    stop_after_s: float = 0.0
    garbage_every: int = 0
    lose_start_requests: int = 0
    buffer_size: int = 10
    http_port: int = 80
    configuration_index: int = 0
    calibration_index: int = 0
    calibration_serial: str = "FT00000"
    product_name: str = "qddleg fake Net F/T"
    extra_page_fields: dict[str, str] = field(default_factory=dict)
    """More ``<tag>text</tag>`` fields on the calibration page (e.g. a wrong ``comrdtrate``)."""


WrenchSource = Callable[[], tuple[np.ndarray, np.ndarray]]
"""``() -> (force_n, torque_nm)``: the load on the sensor now, sensor axes, N and N m."""


class FakeNetFt:
    """The fake sensor; :meth:`start` runs it in a thread, :meth:`run` in the caller.

    A context manager: ``with FakeNetFt(config).start() as fake:`` stops it on exit.

    Args:
        config: Settings.
        wrench_source: The load to report instead of the configured profile (None: profile).
            Without a thread, the owner of the source calls :meth:`handle_requests` and
            :meth:`send_record` itself at the box's rate (the HIL stand does, on its clock).
    """

    def __init__(
        self, config: FakeNetFtConfig | None = None, wrench_source: WrenchSource | None = None
    ) -> None:
        self.config = config or FakeNetFtConfig()
        self.wrench_source = wrench_source
        if self.config.rate_hz <= 0.0 or self.config.buffer_size < 1:
            raise ValueError("rate_hz must be > 0 and buffer_size >= 1")
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.socket.bind((self.config.address, int(self.config.port)))
        self.socket.settimeout(0.0)
        self.client: tuple[str, int] | None = None
        self.command = netft.CMD_START_REALTIME_STREAMING
        self.remaining: int | None = None
        """Records still to send for the running request (None: until stopped)."""
        self.rdt_sequence = 0
        self.ft_sequence = 0
        self.ft_step = max(1, round(INTERNAL_RATE_HZ / self.config.rate_hz))
        self.records_sent = 0
        self.datagrams_sent = 0
        self.sent_times: dict[int, float] = {}
        """rdt_sequence -> monotonic send time of the last 4096 records (latency benches)."""
        self.requests: list[int] = []
        self.request_counts: list[int] = []
        self.lost_requests = 0
        self.bad_requests = 0
        self.page_requests = 0
        self.bias_counts = np.zeros(6, dtype=np.int64)
        self.stream_started_s = 0.0
        self._buffer: list[bytes] = []
        self._rng = np.random.default_rng(0)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.lock = threading.Lock()
        self.http_error = ""
        self._http: ThreadingHTTPServer | None = None
        self._http_thread: threading.Thread | None = None
        if self.config.http_port >= 0:
            self._start_http()

    # --- calibration page -------------------------------------------------------------------
    def calibration_xml(self) -> str:
        """The ``/netftapi2.xml`` page of this box."""
        c = self.config
        fields = {
            "prodname": c.product_name,
            "setcfgsel": str(c.configuration_index),
            "cfgcalsel": str(c.calibration_index),
            "cfgcalsn": c.calibration_serial,
            "scfgfu": c.force_unit,
            "scfgtu": c.torque_unit,
            "cfgcpf": f"{c.counts_per_force:g}",
            "cfgcpt": f"{c.counts_per_torque:g}",
            "comrdte": "Enabled",
            "comrdtrate": f"{c.rate_hz:g}",
            "comrdtbsiz": str(c.buffer_size),
            "runrate": f"{INTERNAL_RATE_HZ:g}",
            **c.extra_page_fields,
        }
        body = "".join(f"<{tag}>{text}</{tag}>\n" for tag, text in fields.items())
        return f'<?xml version="1.0" encoding="utf-8"?>\n<netft>\n{body}</netft>\n'

    def _start_http(self) -> None:
        fake = self

        class Handler(BaseHTTPRequestHandler):
            def do_GET(self) -> None:  # noqa: N802 (http.server's name)
                path = self.path.split("?", 1)[0]
                if path != netft.CALIBRATION_PAGE:
                    self.send_error(404)
                    return
                fake.page_requests += 1
                body = fake.calibration_xml().encode()
                self.send_response(200)
                self.send_header("Content-Type", "application/xml")
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, format: str, *args: object) -> None:  # noqa: A002
                pass

        try:
            self._http = ThreadingHTTPServer((self.config.address, self.config.http_port),
                                             Handler)
        except OSError as error:
            self.http_error = f"cannot serve the calibration page on " \
                              f"{self.config.address}:{self.config.http_port}: {error}"
            return
        self._http.daemon_threads = True
        self._http_thread = threading.Thread(target=self._http.serve_forever,
                                             kwargs={"poll_interval": 0.05},
                                             name="fake-netft-http", daemon=True)
        self._http_thread.start()

    @property
    def http_port(self) -> int:
        """The calibration page's TCP port (-1 when there is none)."""
        return int(self._http.server_address[1]) if self._http is not None else -1

    @property
    def port(self) -> int:
        """The bound UDP port (useful with port 0)."""
        return int(self.socket.getsockname()[1])

    # --- profile ----------------------------------------------------------------------------
    def force_n(self, t_s: float) -> np.ndarray:
        """Force the sensor reads (sensor frame) ``t_s`` after streaming started."""
        c = self.config
        if self.wrench_source is not None:
            force = np.asarray(self.wrench_source()[0], dtype=float)
        else:
            load = c.weight_n
            if c.pulse_start_s <= t_s < c.pulse_start_s + c.pulse_duration_s:
                load += c.pulse_n
            force = np.array([0.0, 0.0, -load])
        if c.noise_n > 0.0:
            force = force + self._rng.normal(0.0, c.noise_n, 3)
        return force

    def raw_counts(self, t_s: float) -> np.ndarray:
        """Counts before bias (in the box's units: force / N per unit * cfgcpf)."""
        c = self.config
        counts = np.zeros(6, dtype=np.int64)
        force_units = self.force_n(t_s) / netft.force_unit_n(c.force_unit)
        torque = c.torque_nm if self.wrench_source is None else self.wrench_source()[1]
        torque_units = np.asarray(torque, dtype=float) / netft.torque_unit_nm(c.torque_unit)
        counts[:3] = np.round(force_units * c.counts_per_force).astype(np.int64)
        counts[3:] = np.round(torque_units * c.counts_per_torque).astype(np.int64)
        return counts

    # --- fault injection --------------------------------------------------------------------
    def set_status(self, status: int) -> None:
        """Send ``status`` in every record from now on (0: healthy)."""
        with self.lock:
            self.config.status = int(status)

    def reboot(self, resume: bool = True) -> None:
        """Restart both sequences at 0 (the next record is 1) and clear the bias.

        Args:
            resume: Keep streaming to the client (a sequence restart the client did not ask
                for); False forgets the client, as a real reboot does.
        """
        with self.lock:
            self.rdt_sequence = 0
            self.ft_sequence = 0
            self.bias_counts = np.zeros(6, dtype=np.int64)
            self._buffer.clear()
            if not resume:
                self.client = None

    def stop_streaming(self) -> None:
        """Stop sending (the client is forgotten until it asks again)."""
        with self.lock:
            self.client = None
            self._buffer.clear()

    def inject(self, payload: bytes, to: tuple[str, int] | None = None) -> None:
        """Send ``payload`` from the box's address and port (to the client by default)."""
        with self.lock:
            target = to if to is not None else self.client
        if target is not None:
            self.socket.sendto(payload, target)

    # --- protocol ---------------------------------------------------------------------------
    def handle_requests(self, now_s: float) -> None:
        """Act on every waiting request."""
        while True:
            try:
                data, sender = self.socket.recvfrom(64)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            try:
                command, count = netft.unpack_request(data)
            except netft.RdtError:
                self.bad_requests += 1
                continue
            with self.lock:
                self.requests.append(command)
                self.request_counts.append(count)
                if command in _STREAM_COMMANDS:
                    if self.lost_requests < self.config.lose_start_requests:
                        self.lost_requests += 1
                        continue
                    if self.client is None:
                        self.stream_started_s = now_s
                    self.client = (sender[0], int(sender[1]))
                    self.command = command
                    self.remaining = count if count > 0 else None
                    self.rdt_sequence = 0
                    self._buffer.clear()
                elif command == netft.CMD_STOP_STREAMING:
                    self.client = None
                    self._buffer.clear()
                elif command == netft.CMD_SET_SOFTWARE_BIAS:
                    self.bias_counts = self.raw_counts(now_s - self.stream_started_s)

    def send_record(self, now_s: float) -> None:
        """Make the next record and send it (or the buffer, when full) to the client."""
        c = self.config
        with self.lock:
            client = self.client
            if client is None:
                return
            t = now_s - self.stream_started_s
            if c.stop_after_s > 0.0 and t >= c.stop_after_s:
                return
            self.rdt_sequence = (self.rdt_sequence + 1) & 0xFFFFFFFF
            self.ft_sequence = (self.ft_sequence + self.ft_step) & 0xFFFFFFFF
            if self.remaining is not None:
                self.remaining -= 1
                if self.remaining <= 0:
                    self.client = None  # the requested records are sent: the stream ends
            sequence = self.rdt_sequence
            if c.drop_every > 0 and sequence % c.drop_every == 0:
                return
            counts = self.raw_counts(t) - self.bias_counts
            record = netft.RdtRecord(sequence, self.ft_sequence, c.status,
                                     tuple(int(x) for x in counts))  # type: ignore[arg-type]
            payload = netft.pack_record(record)
            if c.garbage_every > 0 and sequence % c.garbage_every == 0:
                payload = payload[:17]
            if self.command == netft.CMD_START_BUFFERED_STREAMING:
                self._buffer.append(payload)
                if len(self._buffer) < c.buffer_size and self.client is not None:
                    return
                payload = b"".join(self._buffer)
                self._buffer.clear()
        try:
            self.socket.sendto(payload, client)
        except OSError:
            return
        sent = time.monotonic()
        self.datagrams_sent += 1
        self.records_sent += max(1, len(payload) // netft.RECORD_SIZE)
        self.sent_times[sequence] = sent
        self.sent_times.pop(sequence - 4096, None)

    def run(self, duration_s: float = 0.0) -> None:
        """Serve until :meth:`stop` (or for ``duration_s`` when > 0)."""
        period = 1.0 / self.config.rate_hz
        started = time.monotonic()
        next_s = started
        while not self._stop.is_set():
            now = time.monotonic()
            if duration_s > 0.0 and now - started >= duration_s:
                break
            self.handle_requests(now)
            if now >= next_s:
                self.send_record(now)
                next_s += period
                if next_s < now - 10 * period:  # fell far behind: resynchronise
                    next_s = now + period
            time.sleep(max(0.0, min(next_s - time.monotonic(), 0.002)))

    def start(self) -> FakeNetFt:
        """Run in a daemon thread."""
        self._thread = threading.Thread(target=self.run, name="fake-netft", daemon=True)
        self._thread.start()
        return self

    def __enter__(self) -> FakeNetFt:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    def request_stop(self) -> None:
        """Make :meth:`run` return (safe from a signal handler)."""
        self._stop.set()

    def close_http(self) -> None:
        """Stop serving the calibration page."""
        if self._http is not None:
            self._http.shutdown()
            self._http.server_close()
            self._http = None

    def stop(self) -> None:
        """Stop the thread (if any), the page server, and close the socket."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.close_http()
        self.socket.close()
