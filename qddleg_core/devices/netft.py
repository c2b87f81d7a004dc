"""ATI Net F/T over UDP RDT (Raw Data Transfer): protocol codec and non-blocking client.

Protocol (ATI Net F/T Installation and Operation Manual, section "UDP interface using RDT";
the same constants appear in the Willow Garage netft_rdt_driver, in ATI's own Java demo
``NetFTRDTCommand.java`` (``m_fusHeader = 0x1234``) and e.g. in the NetBox RDT server enum
``HEADER 0x1234, STOP_STREAM 0x0000, START_HIGH_SPEED_REALTIME_STREAM 0x0002,
START_HIGH_SPEED_BUFFERED_STREAM 0x0003, START_MULTI_UNIT_STREAMING 0x0004,
RESET_THRESHOLD_LATCH 0x0041, SET_SOFTWARE_BIAS 0x0042``):

* requests go to UDP port 49152, 8 bytes big-endian: ``uint16 header = 0x1234``,
  ``uint16 command``, ``uint32 sample_count`` (0 = stream until stopped);
* the sensor answers with RDT records to the requester's address and port, 36 bytes
  big-endian each: ``uint32 rdt_sequence, uint32 ft_sequence, uint32 status,
  int32 Fx, Fy, Fz, Tx, Ty, Tz`` (counts). Force = counts / counts_per_force (counts per N),
  torque = counts / counts_per_torque (counts per N m). The box's calibration page
  ``http://<box>/netftapi2.xml`` gives ``cfgcpf``/``cfgcpt`` in counts per *its* units
  ``scfgfu``/``scfgtu`` (e.g. ``N`` and ``Nmm``): :class:`NetFtCalibration` converts them
  (``cfgcpt = 1000`` per N mm is 1e6 counts per N m; copying ``cfgcpt`` into
  ``counts_per_torque`` on such a box made every torque 1000 times too large).
  :func:`read_calibration` reads the page (fields as pynetft's netft-cpp core reads them:
  ``cfgcpf``, ``cfgcpt``, ``scfgfu``, ``scfgtu``; also ``comrdtrate``, ``comrdtbsiz``,
  ``setcfgsel``, ``cfgcalsel``), :func:`check_calibration` refuses a configuration that
  differs.
* a box restarts ``rdt_sequence`` at 1 on every start request; ``ft_sequence`` counts the
  box's internal 7 kHz samples (it steps by 7000 / RDT rate per record).

The RDT output rate is a sensor setting (the web page "Communication", ``comrdtrate`` on the
calibration page), not part of the RDT request. The client therefore
takes the configured rate (``rate_hz``) as the expected one, measures the actual rate from the
records and reports both; loss detection uses ``rdt_sequence`` gaps (the counter increments by
one per record sent).

Status word: 0 means healthy; any set bit is an error or warning condition reported by the
sensor (bit 31 "error" summary; see the manual's status table). The client never publishes a
record with a non-zero status: it counts it and reports the raw word in hex.
"""

from __future__ import annotations

import math
import socket
import struct
import time
import urllib.error
import urllib.request
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from xml.etree import ElementTree

import numpy as np

from qddleg_core.errors import CalibrationMismatchError, CalibrationReadError
from qddleg_core.records import HealthStatus

RDT_PORT = 49152
RDT_HEADER = 0x1234
CMD_STOP_STREAMING = 0x0000
CMD_START_REALTIME_STREAMING = 0x0002
CMD_START_BUFFERED_STREAMING = 0x0003
CMD_START_MULTI_UNIT_STREAMING = 0x0004
CMD_RESET_THRESHOLD_LATCH = 0x0041
CMD_SET_SOFTWARE_BIAS = 0x0042
DEFAULT_COUNTS_PER_UNIT = 1_000_000.0

REQUEST_FORMAT = ">HHI"
RECORD_FORMAT = ">3I6i"
REQUEST_SIZE = struct.calcsize(REQUEST_FORMAT)  # 8
RECORD_SIZE = struct.calcsize(RECORD_FORMAT)  # 36
STATUS_ERROR_BIT = 1 << 31


class RdtError(ValueError):
    """A packet is not a valid RDT request or record."""


def pack_request(command: int, sample_count: int = 0) -> bytes:
    """An 8-byte RDT request."""
    return struct.pack(REQUEST_FORMAT, RDT_HEADER, command, sample_count)


def unpack_request(data: bytes) -> tuple[int, int]:
    """``(command, sample_count)`` of a request.

    Raises:
        RdtError: on a wrong length or header.
    """
    if len(data) != REQUEST_SIZE:
        raise RdtError(f"request must be {REQUEST_SIZE} bytes, got {len(data)}")
    header, command, count = struct.unpack(REQUEST_FORMAT, data)
    if header != RDT_HEADER:
        raise RdtError(f"bad request header 0x{header:04x}")
    return command, count


@dataclass(frozen=True)
class RdtRecord:
    """One RDT record: sequence numbers, status word and the six raw counts."""

    rdt_sequence: int
    ft_sequence: int
    status: int
    counts: tuple[int, int, int, int, int, int]


def pack_record(record: RdtRecord) -> bytes:
    """The 36-byte big-endian record."""
    return struct.pack(RECORD_FORMAT, record.rdt_sequence & 0xFFFFFFFF,
                       record.ft_sequence & 0xFFFFFFFF, record.status & 0xFFFFFFFF,
                       *record.counts)


def unpack_record(data: bytes) -> RdtRecord:
    """Decode one record.

    Raises:
        RdtError: on a wrong length.
    """
    if len(data) != RECORD_SIZE:
        raise RdtError(f"RDT record must be {RECORD_SIZE} bytes, got {len(data)}")
    fields = struct.unpack(RECORD_FORMAT, data)
    return RdtRecord(fields[0], fields[1], fields[2], tuple(fields[3:]))


FORCE_UNITS_N: dict[str, float] = {
    "N": 1.0,
    "kN": 1000.0,
    "lbf": 4.4482216152605,
    "klbf": 4448.2216152605,
    "kgf": 9.80665,
}
"""Newtons per force unit, by the spelling of ``scfgfu`` (as pynetft/netft-cpp know them)."""

TORQUE_UNITS_NM: dict[str, float] = {
    "Nm": 1.0,
    "Nmm": 1e-3,
    "kNm": 1000.0,
    "lbfin": 0.1129848290276167,
    "lbfft": 1.3558179483314004,
    "kgfcm": 0.0980665,
    "kgcm": 0.0980665,
}
"""Newton metres per torque unit, by the spelling of ``scfgtu`` with ``-``, ``·``, ``.`` and
spaces removed (``N-m`` and ``Nm``, ``N-mm`` and ``Nmm``, ``lbf-in``, ``kgf-cm`` ...)."""

CALIBRATION_PAGE = "/netftapi2.xml"


def force_unit_n(unit: str) -> float:
    """Newtons per ``unit`` (``scfgfu``).

    Raises:
        KeyError: for a unit not in :data:`FORCE_UNITS_N`.
    """
    return FORCE_UNITS_N[unit.strip()]


def torque_unit_nm(unit: str) -> float:
    """Newton metres per ``unit`` (``scfgtu``).

    Raises:
        KeyError: for a unit not in :data:`TORQUE_UNITS_NM`.
    """
    key = unit.strip()
    for mark in ("-", "\u00b7", ".", " "):
        key = key.replace(mark, "")
    return TORQUE_UNITS_NM[key]


@dataclass(frozen=True)
class NetFtCalibration:
    """The active calibration a Net F/T box reports on its ``/netftapi2.xml`` page.

    Attributes:
        counts_per_force_unit: ``cfgcpf``, counts per ``force_unit``.
        counts_per_torque_unit: ``cfgcpt``, counts per ``torque_unit``.
        force_unit: ``scfgfu`` (e.g. ``"N"``, ``"lbf"``).
        torque_unit: ``scfgtu`` (e.g. ``"Nm"``, ``"Nmm"``, ``"lbf-in"``).
        rdt_rate_hz: ``comrdtrate``, the configured RDT output rate (records/s), or None.
        rdt_buffer_size: ``comrdtbsiz``, records per datagram in buffered mode, or None.
        configuration_index: ``setcfgsel``, the active configuration (0-based), or None.
        calibration_index: ``cfgcalsel``, the calibration that configuration uses (0-based),
            or None.
        calibration_serial: ``cfgcalsn`` (e.g. ``"FT12345"``), or "".
        product_name: ``prodname``, or "".
    """

    counts_per_force_unit: float
    counts_per_torque_unit: float
    force_unit: str
    torque_unit: str
    rdt_rate_hz: float | None = None
    rdt_buffer_size: int | None = None
    configuration_index: int | None = None
    calibration_index: int | None = None
    calibration_serial: str = ""
    product_name: str = ""

    @property
    def counts_per_force_n(self) -> float:
        """Counts per newton (what ``counts_per_force`` of the client takes)."""
        return self.counts_per_force_unit / force_unit_n(self.force_unit)

    @property
    def counts_per_torque_nm(self) -> float:
        """Counts per newton metre (what ``counts_per_torque`` of the client takes).

        With ``scfgtu = N-mm`` this is ``1000 * cfgcpt``: copying ``cfgcpt`` as counts per
        N m would make every torque 1000 times too large.
        """
        return self.counts_per_torque_unit / torque_unit_nm(self.torque_unit)


def parse_calibration_xml(text: str | bytes, source: str = CALIBRATION_PAGE) -> NetFtCalibration:
    """The calibration fields of a ``/netftapi2.xml`` page.

    ``cfgcpf``, ``cfgcpt``, ``scfgfu`` and ``scfgtu`` are required (as pynetft requires them,
    with ``prodname``); ``comrdtrate``, ``comrdtbsiz``, ``setcfgsel``, ``cfgcalsel``,
    ``cfgcalsn`` and ``prodname`` are read when present.

    Raises:
        CalibrationReadError: not XML, a required field missing, a count not a finite
            positive number, or a unit this module cannot convert.
    """
    try:
        root = ElementTree.fromstring(text)
    except ElementTree.ParseError as error:
        raise CalibrationReadError(source, f"not an XML page: {error}") from None
    fields: dict[str, str] = {}
    for element in root.iter():
        tag = str(element.tag).rsplit("}", 1)[-1].lower()
        if element.text is not None and tag not in fields:
            fields[tag] = element.text.strip()
    missing = [tag for tag in ("cfgcpf", "cfgcpt", "scfgfu", "scfgtu") if not fields.get(tag)]
    if missing:
        raise CalibrationReadError(source, f"calibration fields missing: {', '.join(missing)}")

    def count(tag: str) -> float:
        try:
            value = float(fields[tag])
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and value > 0.0):
            raise CalibrationReadError(source, f"{tag} {fields[tag]!r} is not a positive count")
        return value

    def optional_int(tag: str) -> int | None:
        try:
            return int(fields[tag]) if fields.get(tag) else None
        except ValueError:
            reason = f"{tag} {fields[tag]!r} is not an integer"
            raise CalibrationReadError(source, reason) from None

    calibration = NetFtCalibration(
        counts_per_force_unit=count("cfgcpf"),
        counts_per_torque_unit=count("cfgcpt"),
        force_unit=fields["scfgfu"],
        torque_unit=fields["scfgtu"],
        rdt_rate_hz=count("comrdtrate") if fields.get("comrdtrate") else None,
        rdt_buffer_size=optional_int("comrdtbsiz"),
        configuration_index=optional_int("setcfgsel"),
        calibration_index=optional_int("cfgcalsel"),
        calibration_serial=fields.get("cfgcalsn", ""),
        product_name=fields.get("prodname", ""),
    )
    if calibration.force_unit not in FORCE_UNITS_N:
        raise CalibrationReadError(
            source, f"unknown force unit {calibration.force_unit!r} (known: "
            f"{', '.join(FORCE_UNITS_N)})")
    try:
        torque_unit_nm(calibration.torque_unit)
    except KeyError:
        raise CalibrationReadError(
            source, f"unknown torque unit {calibration.torque_unit!r} (known: N-m, N-mm, "
            "kN-m, lbf-in, lbf-ft, kgf-cm)") from None
    return calibration


def calibration_url(address: str, http_port: int = 80) -> str:
    """``http://address:port/netftapi2.xml``."""
    return f"http://{address}:{int(http_port)}{CALIBRATION_PAGE}"


def read_calibration(address: str, http_port: int = 80, timeout_s: float = 1.0
                     ) -> NetFtCalibration:
    """Read the box's calibration page over HTTP (no proxy: the box is on a local network).

    Raises:
        CalibrationReadError: no answer within ``timeout_s``, an HTTP error, an unreadable page.
    """
    url = calibration_url(address, http_port)
    opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))
    try:
        with opener.open(url, timeout=timeout_s) as response:
            body = response.read(1 << 20)
    except urllib.error.HTTPError as error:
        raise CalibrationReadError(url, f"HTTP {error.code} {error.reason}") from None
    except (urllib.error.URLError, OSError) as error:
        reason = getattr(error, "reason", error)
        raise CalibrationReadError(url, f"no calibration page: {reason}") from None
    return parse_calibration_xml(body, url)


def check_calibration(
    calibration: NetFtCalibration,
    counts_per_force_n: float,
    counts_per_torque_nm: float,
    rate_hz: float | None = None,
    calibration_index: int | None = None,
    field_prefix: str = "",
    rtol: float = 1e-6,
) -> None:
    """Refuse configured values that differ from the box's calibration.

    ``rate_hz`` is compared with ``comrdtrate`` and ``calibration_index`` with ``cfgcalsel``
    when both sides are known (None: not checked).

    Raises:
        CalibrationMismatchError: naming the first differing field; the reason lists all.
    """
    problems: list[tuple[str, str]] = []
    for name, configured, actual, unit_text in (
        ("counts_per_force", counts_per_force_n, calibration.counts_per_force_n,
         f"cfgcpf {calibration.counts_per_force_unit:g} per {calibration.force_unit}"),
        ("counts_per_torque", counts_per_torque_nm, calibration.counts_per_torque_nm,
         f"cfgcpt {calibration.counts_per_torque_unit:g} per {calibration.torque_unit}"),
    ):
        if not math.isclose(configured, actual, rel_tol=rtol):
            unit = "N" if name == "counts_per_force" else "N m"
            problems.append((name, f"configured {configured:g} counts per {unit}, the sensor's "
                                   f"calibration is {actual:g} counts per {unit} ({unit_text})"))
    if (rate_hz is not None and calibration.rdt_rate_hz is not None
            and not math.isclose(rate_hz, calibration.rdt_rate_hz, rel_tol=rtol, abs_tol=1e-3)):
        problems.append(("rate_hz", f"configured {rate_hz:g} Hz, the sensor's RDT rate "
                                    f"(comrdtrate) is {calibration.rdt_rate_hz:g} Hz"))
    if (calibration_index is not None and calibration_index >= 0
            and calibration.calibration_index is not None
            and calibration_index != calibration.calibration_index):
        problems.append(("calibration_index",
                         f"configured calibration {calibration_index}, the sensor's active "
                         f"configuration uses calibration {calibration.calibration_index} "
                         "(cfgcalsel)"))
    if problems:
        raise CalibrationMismatchError(field_prefix + problems[0][0],
                                       "; ".join(f"{field_prefix}{n}: {r}" for n, r in problems))


@dataclass(frozen=True)
class FtSample:
    """A converted sample in the sensor frame.

    Attributes:
        received_s: Host clock at reception (s, the client's clock).
        rdt_sequence: Record counter.
        status: Sensor status word (always 0: records with an error status are not published).
        force_n: Fx, Fy, Fz (N), bias removed.
        torque_nm: Tx, Ty, Tz (N m), bias removed.
    """

    received_s: float
    rdt_sequence: int
    status: int
    force_n: np.ndarray
    torque_nm: np.ndarray


class NetFtClient:
    """Non-blocking Net F/T RDT client keeping only the newest sample.

    :meth:`poll` drains every datagram waiting on the socket (never blocks) and converts the
    newest valid record. What it does with each datagram and record:

    * **Sender.** Only datagrams from the sensor's address and RDT port are read; others are
      counted (``foreign_datagrams``) and dropped.
    * **Sequence.** A record whose ``rdt_sequence`` is 1..``sequence_window`` ahead of the last
      accepted one is accepted (the gap minus one counted as lost). Anything else is rejected:
      a duplicate or late record (``reordered``), or a jump outside the window
      (``out_of_window``: a stray datagram, a box that restarted its sequence). A box restarts
      ``rdt_sequence`` at 1 on every start request and on a reboot: after
      :attr:`RESYNC_RECORDS` consecutive rejected records that follow each other (each
      1..``sequence_window`` after the previous one, ``ft_sequence`` advancing) the client
      takes the new sequence (``sequence_resyncs``). One stray datagram is never followed by
      its successors, so it is dropped and the stream goes on. :meth:`start` (and every
      re-request) forgets the old sequence: the first record after it is taken as it is.
    * **Status.** A record with a non-zero status word is never published; it is counted
      (``status_errors``), its word kept (``last_status``), and diagnostics are ERROR until a
      record with status 0 arrives.
    * **Start retries.** While streaming, when nothing came from the sensor for the retry delay
      (first ``start_retry_initial_s``, default ``stale_timeout_s``, doubling up to
      ``start_retry_max_s``) the start request is sent again (``start_retries``): a lost
      request, a box that rebooted and forgot its client. The delay returns to the first
      value when records come.
    * **Stale.** :meth:`is_stale` is true when no record was published for
      ``stale_timeout_s`` while streaming.

    Diagnostics are ERROR while the stream is stale or the status word is non-zero, WARN for
    :attr:`PROBLEM_HOLD_S` after a lost, reordered, out-of-window, malformed or foreign
    datagram, a resynchronisation or a start retry; else OK. The counters accumulate.

    Bias (tare): :meth:`tare` takes the mean counts of the next ``tare_samples`` valid records
    (1: the newest record, at once) and subtracts them from then on (software bias); with
    ``hardware_bias=True`` it sends the sensor's own ``0x0042`` request instead.

    Buffered mode (``buffered=True``): the start request is ``0x0003``; the box then sends
    ``comrdtbsiz`` records per datagram (fewer datagrams, more latency). Every record of a
    datagram is accounted and averaged by a tare; the newest is published.

    Calibration: ``counts_per_force`` is counts per N and ``counts_per_torque`` counts per N m.
    :meth:`verify_calibration` reads the box's page and refuses values that differ;
    :meth:`use_calibration` takes the box's (converted to N and N m).
    """

    PROBLEM_HOLD_S = 2.0
    RESYNC_RECORDS = 3

    def __init__(
        self,
        sensor_address: str = "127.0.0.1",
        sensor_port: int = RDT_PORT,
        local_address: str = "127.0.0.1",
        local_port: int = 0,
        counts_per_force: float = DEFAULT_COUNTS_PER_UNIT,
        counts_per_torque: float = DEFAULT_COUNTS_PER_UNIT,
        rate_hz: float = 1000.0,
        stale_timeout_s: float = 0.05,
        hardware_bias: bool = False,
        clock: Callable[[], float] = time.monotonic,
        *,
        buffered: bool = False,
        sequence_window: int = 1000,
        start_retry_initial_s: float | None = None,
        start_retry_max_s: float = 1.0,
        tare_samples: int = 1,
    ) -> None:
        if counts_per_force <= 0.0 or counts_per_torque <= 0.0:
            raise ValueError("counts per force/torque must be > 0")
        if sequence_window < 1 or tare_samples < 1:
            raise ValueError("sequence_window and tare_samples must be >= 1")
        self.sensor_address = str(sensor_address)
        self.sensor = (socket.gethostbyname(self.sensor_address), int(sensor_port))
        self.counts_per_force = float(counts_per_force)
        self.counts_per_torque = float(counts_per_torque)
        self.rate_hz = float(rate_hz)
        self.stale_timeout_s = float(stale_timeout_s)
        self.hardware_bias = bool(hardware_bias)
        self.buffered = bool(buffered)
        self.sequence_window = int(sequence_window)
        self.start_retry_initial_s = float(
            self.stale_timeout_s if start_retry_initial_s is None else start_retry_initial_s)
        self.start_retry_max_s = max(float(start_retry_max_s), self.start_retry_initial_s)
        self.tare_samples = int(tare_samples)
        self.clock = clock
        self.calibration: NetFtCalibration | None = None
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 18)
            self.socket.bind((local_address, int(local_port)))
            self.socket.setblocking(False)
        except OSError:
            self.socket.close()
            raise
        self.bias_counts = np.zeros(6)
        self.latest: FtSample | None = None
        self.latest_raw: RdtRecord | None = None
        """The newest published record (status 0), before bias."""
        self.streaming = False
        self.started_s = math.nan
        self.records = 0
        self.malformed = 0
        self.lost = 0
        self.reordered = 0
        self.out_of_window = 0
        self.sequence_resyncs = 0
        self.foreign_datagrams = 0
        self.status_errors = 0
        self.last_status = 0
        self.stale_events = 0
        self.start_requests = 0
        self.start_retries = 0
        self.request_errors = 0
        self._last_record: RdtRecord | None = None
        self._candidate: RdtRecord | None = None
        self._candidate_run = 0
        self._was_stale = False
        self._rate_window: deque[float] = deque()
        self._last_problem_s = -math.inf
        self._problem_count = 0
        self._last_heard_s = -math.inf
        self._last_request_s = -math.inf
        self._retry_delay_s = self.start_retry_initial_s
        self._tare_sum = np.zeros(6)
        self._tare_taken = 0
        self._tare_needed = 0

    def __enter__(self) -> NetFtClient:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    @property
    def local_port(self) -> int:
        """The client's bound UDP port."""
        return int(self.socket.getsockname()[1])

    @property
    def tare_pending(self) -> bool:
        """A software tare is averaging records and not applied yet."""
        return self._tare_needed > 0

    def _request(self, command: int, count: int = 0) -> None:
        try:
            self.socket.sendto(pack_request(command, count), self.sensor)
        except OSError:
            self.request_errors += 1

    def _send_start(self, sample_count: int = 0) -> None:
        command = CMD_START_BUFFERED_STREAMING if self.buffered else CMD_START_REALTIME_STREAMING
        self._request(command, sample_count)
        self.start_requests += 1
        self._last_request_s = self.clock()
        self._last_record = None  # the box restarts rdt_sequence at 1 on a start request
        self._candidate = None
        self._candidate_run = 0

    def _drain(self) -> None:
        while True:
            try:
                self.socket.recvfrom(2048)
            except OSError:  # BlockingIOError included: nothing left
                return

    def start(self, sample_count: int = 0) -> None:
        """Request streaming: ``0x0002`` (``0x0003`` when buffered).

        Args:
            sample_count: Records to send, 0 = until stopped. With a count the client does not
                re-request (the stream ends by itself) and is not flagged stale.
        """
        self._drain()  # records of a previous stream still queued
        self._send_start(int(sample_count))
        self.streaming = int(sample_count) == 0
        self.started_s = self.clock()
        self._retry_delay_s = self.start_retry_initial_s

    def stop(self) -> None:
        """Request the stream to stop (0x0000)."""
        self._request(CMD_STOP_STREAMING, 0)
        self.streaming = False

    def tare(self, samples: int | None = None) -> bool:
        """Bias the sensor: software (mean of records) or hardware (0x0042).

        Args:
            samples: Records to average (default ``tare_samples``); 1 takes the newest record
                at once, more average the next ``samples`` valid records as :meth:`poll`
                reads them (:attr:`tare_pending` until then; the old bias stays meanwhile).

        Returns:
            False when a software tare has no sample to take the bias from.
        """
        if self.hardware_bias:
            self._request(CMD_SET_SOFTWARE_BIAS, 0)
            self.bias_counts = np.zeros(6)
            return True
        count = self.tare_samples if samples is None else int(samples)
        if self.latest_raw is None:
            return False
        if count <= 1:
            self.bias_counts = np.asarray(self.latest_raw.counts, dtype=float)
            self._tare_needed = 0
            return True
        self._tare_sum = np.zeros(6)
        self._tare_taken = 0
        self._tare_needed = count
        return True

    def close(self) -> None:
        """Stop streaming and close the socket."""
        if self.socket.fileno() < 0:
            return
        if self.streaming:
            self.stop()
        self.socket.close()

    def poll(self) -> int:
        """Drain the socket; returns the number of valid records read."""
        newest: RdtRecord | None = None
        taken = 0
        heard = False
        while True:
            try:
                data, sender = self.socket.recvfrom(2048)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ICMP port unreachable surfaced as ECONNREFUSED
                break
            if (sender[0], int(sender[1])) != self.sensor:
                self.foreign_datagrams += 1
                continue
            heard = True
            if len(data) == 0 or len(data) % RECORD_SIZE:
                self.malformed += 1
                continue
            for offset in range(0, len(data), RECORD_SIZE):
                record = unpack_record(data[offset:offset + RECORD_SIZE])
                if not self._account(record):
                    continue
                if record.status:
                    self.status_errors += 1
                    self.last_status = record.status
                    continue
                self.last_status = 0
                newest = record
                taken += 1
                if self._tare_needed:
                    self._tare_sum += np.asarray(record.counts, dtype=float)
                    self._tare_taken += 1
                    if self._tare_taken >= self._tare_needed:
                        self.bias_counts = self._tare_sum / self._tare_taken
                        self._tare_needed = 0
        now = self.clock()
        if heard:
            self._last_heard_s = now
            self._retry_delay_s = self.start_retry_initial_s
        if newest is not None:
            self.latest_raw = newest
            counts = np.asarray(newest.counts, dtype=float) - self.bias_counts
            self.latest = FtSample(now, newest.rdt_sequence, newest.status,
                                   counts[:3] / self.counts_per_force,
                                   counts[3:] / self.counts_per_torque)
            self._rate_window.append(now)
            self._rate_window.extend([now] * (taken - 1))
            cutoff = now - 1.0
            while self._rate_window and self._rate_window[0] < cutoff:
                self._rate_window.popleft()
        if self.streaming:
            silent_s = now - max(self._last_heard_s, self._last_request_s)
            if silent_s > self._retry_delay_s:
                self._send_start()
                self.start_retries += 1
                self._retry_delay_s = min(2.0 * self._retry_delay_s, self.start_retry_max_s)
        problems = (self.lost + self.malformed + self.reordered + self.out_of_window
                    + self.foreign_datagrams + self.sequence_resyncs + self.start_retries
                    + self.status_errors)
        if problems != self._problem_count:
            self._problem_count = problems
            self._last_problem_s = now
        stale = self.is_stale()
        if stale and not self._was_stale:
            self.stale_events += 1
        self._was_stale = stale
        return taken

    def _account(self, record: RdtRecord) -> bool:
        """Sequence bookkeeping; True when ``record`` continues (or restarts) the stream."""
        last = self._last_record
        if last is not None:
            gap = (record.rdt_sequence - last.rdt_sequence) & 0xFFFFFFFF
            if gap == 0 or gap >= 0x1_0000_0000 - self.sequence_window:
                self.reordered += 1  # a duplicate or a late record
            elif gap > self.sequence_window:
                self.out_of_window += 1
            else:
                self.lost += gap - 1
                return self._take(record)
            if gap and self._follows(self._candidate, record):
                self._candidate_run += 1
            else:
                self._candidate_run = 1
            self._candidate = record
            if self._candidate_run < self.RESYNC_RECORDS:
                return False
            self.sequence_resyncs += 1
        return self._take(record)

    def _follows(self, previous: RdtRecord | None, record: RdtRecord) -> bool:
        if previous is None:
            return False
        gap = (record.rdt_sequence - previous.rdt_sequence) & 0xFFFFFFFF
        ft_gap = (record.ft_sequence - previous.ft_sequence) & 0xFFFFFFFF
        return 1 <= gap <= self.sequence_window and 1 <= ft_gap < 0x80000000

    def _take(self, record: RdtRecord) -> bool:
        self._last_record = record
        self._candidate = None
        self._candidate_run = 0
        self.records += 1
        return True

    def use_calibration(self, calibration: NetFtCalibration) -> None:
        """Convert with the box's calibration from now on (counts per N and per N m)."""
        self.counts_per_force = calibration.counts_per_force_n
        self.counts_per_torque = calibration.counts_per_torque_nm
        self.calibration = calibration

    def verify_calibration(
        self,
        http_port: int = 80,
        calibration_index: int | None = None,
        timeout_s: float = 1.0,
        field_prefix: str = "",
    ) -> NetFtCalibration:
        """Read the box's calibration page and refuse a configuration that differs from it.

        Checks ``counts_per_force`` (counts per N), ``counts_per_torque`` (counts per N m,
        from ``cfgcpt`` and ``scfgtu``), ``rate_hz`` against ``comrdtrate``, and
        ``calibration_index`` against ``cfgcalsel`` when given.

        Raises:
            CalibrationReadError: the page could not be read.
            CalibrationMismatchError: a configured value differs (the reason says which).
        """
        calibration = read_calibration(self.sensor_address, http_port, timeout_s)
        check_calibration(calibration, self.counts_per_force, self.counts_per_torque,
                          self.rate_hz, calibration_index, field_prefix)
        self.calibration = calibration
        return calibration

    def is_stale(self) -> bool:
        """No record published for ``stale_timeout_s`` while streaming (or never any)."""
        if not self.streaming:
            return False
        last = self.latest.received_s if self.latest is not None else self.started_s
        if self.latest is not None and self.latest.received_s < self.started_s:
            last = self.started_s
        return self.clock() - last > self.stale_timeout_s

    def measured_rate_hz(self) -> float:
        """Records per second over the last second."""
        if len(self._rate_window) < 2:
            return 0.0
        span = self._rate_window[-1] - self._rate_window[0]
        return (len(self._rate_window) - 1) / span if span > 0 else 0.0

    def health(self, name: str) -> HealthStatus:
        """Diagnostics of the sensor stream."""
        now = self.clock()
        age = now - self.latest.received_s if self.latest is not None else math.inf
        calibration = self.calibration
        values = (
            ("sensor", f"{self.sensor[0]}:{self.sensor[1]}"),
            ("mode", "buffered" if self.buffered else "realtime"),
            ("records", str(self.records)),
            ("lost_records", str(self.lost)),
            ("reordered_records", str(self.reordered)),
            ("out_of_window_records", str(self.out_of_window)),
            ("sequence_resyncs", str(self.sequence_resyncs)),
            ("malformed_packets", str(self.malformed)),
            ("foreign_datagrams", str(self.foreign_datagrams)),
            ("status_errors", str(self.status_errors)),
            ("status", f"0x{self.last_status:08x}"),
            ("stale_events", str(self.stale_events)),
            ("start_requests", str(self.start_requests)),
            ("start_retries", str(self.start_retries)),
            ("sample_age_s", f"{age:.4f}"),
            ("configured_rate_hz", f"{self.rate_hz:.1f}"),
            ("measured_rate_hz", f"{self.measured_rate_hz():.1f}"),
            ("counts_per_force_n", f"{self.counts_per_force:g}"),
            ("counts_per_torque_nm", f"{self.counts_per_torque:g}"),
            ("calibration", "not read" if calibration is None else
             f"{calibration.counts_per_force_unit:g}/{calibration.force_unit}, "
             f"{calibration.counts_per_torque_unit:g}/{calibration.torque_unit}, "
             f"cfgcalsel {calibration.calibration_index}"),
            ("bias_counts", " ".join(str(int(c)) for c in self.bias_counts)),
        )
        if self.last_status:
            return HealthStatus(name, HealthStatus.ERROR,
                                f"F/T sensor status 0x{self.last_status:08x}: records not "
                                f"published ({self.status_errors} in all)", values, "netft")
        if self.is_stale():
            return HealthStatus(name, HealthStatus.ERROR,
                                f"F/T stream stale: no record for {age:.3f} s", values, "netft")
        if now - self._last_problem_s < self.PROBLEM_HOLD_S:
            return HealthStatus(name, HealthStatus.WARN,
                                f"records lost, rejected or malformed in the last "
                                f"{self.PROBLEM_HOLD_S:g} s ({self.lost} lost, "
                                f"{self.out_of_window} out of window, {self.malformed} "
                                f"malformed, {self.foreign_datagrams} foreign, "
                                f"{self.status_errors} with error status in all)",
                                values, "netft")
        return HealthStatus(name, HealthStatus.OK, "F/T streaming", values, "netft")
