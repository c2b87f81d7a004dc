"""ATI Net F/T RDT codec and client against the protocol's struct-level definition."""

from __future__ import annotations

import socket
import subprocess
import sys
import time

import pytest

from qddleg_core.devices import netft
from qddleg_core.devices.fake_netft import FakeNetFt, FakeNetFtConfig
from qddleg_core.errors import CalibrationMismatchError, CalibrationReadError, ConfigError
from qddleg_core.records import HealthStatus


class ManualClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def record_bytes(seq: int, status: int, counts: list[int]) -> bytes:
    # independent spec: 9 big-endian 32-bit words, 3 unsigned then 6 signed
    words = [seq, seq + 7, status] + [c & 0xFFFFFFFF for c in counts]
    return b"".join(w.to_bytes(4, "big") for w in words)


@pytest.fixture
def sender():
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    yield sock
    sock.close()


@pytest.fixture
def client(sender):
    clock = ManualClock()
    c = netft.NetFtClient(sensor_address="127.0.0.1", sensor_port=sender.getsockname()[1],
                          counts_per_force=1e6, counts_per_torque=1e3, rate_hz=1000.0,
                          stale_timeout_s=0.05, clock=clock)
    c.test_clock = clock  # type: ignore[attr-defined]
    yield c
    c.close()


def deliver(sender: socket.socket, client: netft.NetFtClient, *packets: bytes) -> int:
    for packet in packets:
        sender.sendto(packet, ("127.0.0.1", client.local_port))
    time.sleep(0.02)  # loopback delivery
    return client.poll()


def test_request_packing_matches_the_spec() -> None:
    assert netft.pack_request(0x0002, 0) == bytes.fromhex("1234 0002 00000000")
    assert netft.pack_request(0x0000) == bytes.fromhex("1234 0000 00000000")
    assert netft.pack_request(0x0042, 1) == bytes.fromhex("1234 0042 00000001")
    assert netft.unpack_request(bytes.fromhex("1234 0002 00000005")) == (2, 5)
    with pytest.raises(netft.RdtError):
        netft.unpack_request(bytes.fromhex("4321 0002 00000000"))
    with pytest.raises(netft.RdtError):
        netft.unpack_request(b"\x12\x34")


def test_record_packing_matches_the_spec() -> None:
    counts = [1, -2, -6_470_000, 300, -400, 2**31 - 1]
    raw = record_bytes(9, 0x80000001, counts)
    assert len(raw) == 36
    record = netft.unpack_record(raw)
    assert record == netft.RdtRecord(9, 16, 0x80000001, tuple(counts))
    assert netft.pack_record(record) == raw
    with pytest.raises(netft.RdtError):
        netft.unpack_record(raw[:35])


def test_newest_sample_wins_and_poll_never_blocks(client, sender) -> None:
    started = time.perf_counter()
    assert client.poll() == 0  # nothing waiting: returns at once
    assert time.perf_counter() - started < 0.01
    taken = deliver(sender, client, *[record_bytes(s, 0, [0, 0, -1_000_000 * s, 0, 0, 500])
                                      for s in (1, 2, 3)])
    assert taken == 3
    assert client.latest is not None and client.latest.rdt_sequence == 3
    assert client.latest.force_n == pytest.approx([0, 0, -3.0])
    assert client.latest.torque_nm == pytest.approx([0, 0, 0.5])  # 1000 counts per N m


def test_lost_and_reordered_records_are_counted(client, sender) -> None:
    deliver(sender, client, *[record_bytes(s, 0, [0] * 6) for s in (1, 2, 5, 6, 4, 10)])
    assert client.lost == 2 + 3  # 3,4 missing before 5; 7,8,9 before 10 (4 came late)
    assert client.reordered == 1
    assert client.health("ft").level == 1


def test_malformed_packets_are_counted(client, sender) -> None:
    two = record_bytes(1, 0, [0] * 6) + record_bytes(2, 0, [0] * 6)
    deliver(sender, client, b"", b"\x00" * 17, two)
    assert client.malformed == 1 or client.malformed == 2  # empty datagrams may be dropped
    assert client.records == 2  # a 72-byte datagram holds two records


def test_stale_stream_is_flagged(client, sender) -> None:
    client.start()
    deliver(sender, client, record_bytes(1, 0, [0] * 6))
    assert not client.is_stale()
    client.test_clock.t += 0.2  # type: ignore[attr-defined]
    client.poll()
    assert client.is_stale() and client.stale_events == 1
    health = client.health("ft")
    assert health.level == health.ERROR and "stale" in health.message


def test_error_status_is_reported(client, sender) -> None:
    deliver(sender, client, record_bytes(1, 0x80020000, [0] * 6))
    health = client.health("ft")
    assert client.status_errors == 1
    assert health.level == health.ERROR and "0x80020000" in health.message


def test_software_bias(client, sender) -> None:
    assert not client.tare()  # no sample yet
    deliver(sender, client, record_bytes(1, 0, [100, 0, -6_470_000, 0, 0, 0]))
    assert client.tare()
    deliver(sender, client, record_bytes(2, 0, [100, 0, -7_470_000, 0, 0, 0]))
    assert client.latest.force_n == pytest.approx([0.0, 0.0, -1.0])


def test_fake_sensor_streams_profile_honours_requests() -> None:
    fake = FakeNetFt(FakeNetFtConfig(port=0, http_port=-1, rate_hz=500.0, weight_n=6.0,
                                     pulse_n=10.0,
                                     pulse_start_s=0.1, pulse_duration_s=0.1, drop_every=10))
    fake.start()
    client = netft.NetFtClient(sensor_port=fake.port, rate_hz=500.0)
    try:
        client.start()
        time.sleep(0.05)
        client.poll()
        assert client.latest is not None
        assert client.latest.force_n[2] == pytest.approx(-6.0, abs=1e-5)
        time.sleep(0.1)
        client.poll()
        assert client.latest.force_n[2] == pytest.approx(-16.0, abs=1e-5)  # in the pulse
        time.sleep(0.15)
        client.poll()
        assert client.latest.force_n[2] == pytest.approx(-6.0, abs=1e-5)
        assert client.lost >= 5  # every 10th of ~150 records dropped
        assert 250.0 < client.measured_rate_hz() < 700.0
        # hardware bias request: the fake zeroes its counts
        client.hardware_bias = True
        client.tare()
        time.sleep(0.05)
        client.poll()
        assert client.latest.force_n[2] == pytest.approx(0.0, abs=1e-5)
        client.stop()
        time.sleep(0.05)
        client.poll()
        before = fake.records_sent
        time.sleep(0.05)
        assert fake.records_sent == before
        assert fake.requests[:1] == [netft.CMD_START_REALTIME_STREAMING]
        assert netft.CMD_SET_SOFTWARE_BIAS in fake.requests
        assert fake.requests[-1] == netft.CMD_STOP_STREAMING
    finally:
        client.close()
        fake.stop()


def test_fake_netft_cli_runs_and_exits() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    proc = subprocess.run(
        [sys.executable, "-m", "qddleg_ros.cli", "fake-netft", "--port", str(port),
         "--rate-hz", "200", "--duration-s", "0.3", "--http-port", "0"],
        capture_output=True, text=True, timeout=30,
    )
    assert proc.returncode == 0, proc.stderr
    assert f"127.0.0.1:{port}" in proc.stdout
    assert "sent 0 records" in proc.stdout  # nobody asked it to stream
    assert "/netftapi2.xml" in proc.stdout


# --- the fake behaves like a box; the client survives its faults ---------------------------

def make_fake(**overrides) -> FakeNetFt:
    config = FakeNetFtConfig(**{"port": 0, "http_port": 0, "rate_hz": 1000.0, **overrides})
    return FakeNetFt(config).start()


def wait_for(condition, timeout_s: float = 2.0, client: netft.NetFtClient | None = None) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if client is not None:
            client.poll()
        if condition():
            return True
        time.sleep(0.002)
    return False


@pytest.fixture
def box():
    made: list = []

    def _make(client_options: dict | None = None, **fake_options):
        fake = make_fake(**fake_options)
        options = {"rate_hz": fake.config.rate_hz, **(client_options or {})}
        client = netft.NetFtClient(sensor_port=fake.port, **options)
        made.append((client, fake))
        return client, fake

    yield _make
    for client, fake in made:
        client.close()
        fake.stop()


def raw_socket(fake: FakeNetFt, command: int, count: int) -> list[netft.RdtRecord]:
    """Send one request from a plain socket; the records that come back within 0.2 s."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(0.2)
        sock.sendto(netft.pack_request(command, count), ("127.0.0.1", fake.port))
        records = []
        deadline = time.monotonic() + 0.3
        try:
            while time.monotonic() < deadline:
                data, sender = sock.recvfrom(4096)
                assert sender == ("127.0.0.1", fake.port)  # answers from the box's port
                records += [netft.unpack_record(data[i:i + 36]) for i in range(0, len(data), 36)]
        except TimeoutError:
            pass
        if count == 0:
            sock.sendto(netft.pack_request(netft.CMD_STOP_STREAMING), ("127.0.0.1", fake.port))
        return records


def test_fake_honours_sample_count_restarts_and_steps_ft_sequence() -> None:
    with make_fake(rate_hz=500.0) as fake:
        one = raw_socket(fake, netft.CMD_START_REALTIME_STREAMING, 1)
        assert [r.rdt_sequence for r in one] == [1]  # a one-record request gets one record
        five = raw_socket(fake, netft.CMD_START_REALTIME_STREAMING, 5)
        assert [r.rdt_sequence for r in five] == [1, 2, 3, 4, 5]  # restarts at 1
        steps = {b.ft_sequence - a.ft_sequence for a, b in zip(five, five[1:], strict=False)}
        assert steps == {14}  # 7000 Hz / 500 Hz per record
        assert five[0].ft_sequence > one[0].ft_sequence  # the internal counter runs on
        endless = raw_socket(fake, netft.CMD_START_REALTIME_STREAMING, 0)
        assert len(endless) > 50  # 0 = until stopped
        multi = raw_socket(fake, netft.CMD_START_MULTI_UNIT_STREAMING, 3)
        assert [r.rdt_sequence for r in multi] == [1, 2, 3]


def test_fake_buffered_mode_sends_records_in_datagrams() -> None:
    with make_fake(buffer_size=4) as fake:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.bind(("127.0.0.1", 0))
            sock.settimeout(0.5)
            sock.sendto(netft.pack_request(netft.CMD_START_BUFFERED_STREAMING, 8),
                        ("127.0.0.1", fake.port))
            sizes = [len(sock.recvfrom(4096)[0]) for _ in range(2)]
        assert sizes == [4 * 36, 4 * 36]


def test_buffered_client_reads_every_record(box) -> None:
    client, fake = box({"buffered": True}, buffer_size=5)
    client.start()
    assert wait_for(lambda: client.records >= 50, client=client)
    assert fake.requests[0] == netft.CMD_START_BUFFERED_STREAMING
    assert client.lost == 0 and client.malformed == 0
    assert client.latest.force_n[2] == pytest.approx(-6.47, abs=1e-5)


def test_torques_and_units_on_a_box_set_to_newton_millimetres(box) -> None:
    # a Mini40-like box: N and N mm, cfgcpt 1000 counts per N mm = 1e6 counts per N m
    client, fake = box({"counts_per_torque": 1e6}, torque_unit="Nmm", counts_per_torque=1000.0,
                       torque_nm=(0.1, -0.2, 0.05))
    calibration = client.verify_calibration(http_port=fake.http_port)
    assert calibration.torque_unit == "Nmm" and calibration.counts_per_torque_nm == 1e6
    client.start()
    assert wait_for(lambda: client.latest is not None, client=client)
    assert client.latest.torque_nm == pytest.approx([0.1, -0.2, 0.05], abs=1e-3)
    # copying cfgcpt as counts per N m (the old advice) is refused with the reason
    wrong = netft.NetFtClient(sensor_port=fake.port, counts_per_torque=1000.0)
    try:
        with pytest.raises(CalibrationMismatchError, match="counts_per_torque") as refused:
            wrong.verify_calibration(http_port=fake.http_port)
        assert "1e+06 counts per N m" in str(refused.value) and "Nmm" in str(refused.value)
    finally:
        wrong.close()


def test_calibration_mismatch_is_refused_with_a_reason(box) -> None:
    client, fake = box({"rate_hz": 500.0}, counts_per_force=2e6, calibration_index=1)
    with pytest.raises(CalibrationMismatchError) as refused:
        client.verify_calibration(http_port=fake.http_port, calibration_index=0,
                                  field_prefix="netft_")
    error = refused.value
    assert isinstance(error, ConfigError) and error.field == "netft_counts_per_force"
    assert "2e+06" in error.reason and "comrdtrate" in error.reason
    assert "cfgcalsel" in error.reason
    with pytest.raises(CalibrationReadError, match="no calibration page"):
        netft.read_calibration("127.0.0.1", fake.port, timeout_s=0.3)  # nothing on TCP there
    with pytest.raises(CalibrationReadError, match="unknown torque unit"):
        netft.parse_calibration_xml("<netft><cfgcpf>1</cfgcpf><cfgcpt>1</cfgcpt>"
                                    "<scfgfu>N</scfgfu><scfgtu>furlong</scfgtu></netft>")


def test_units_convert_to_newtons_and_newton_metres() -> None:
    page = ("<netft><cfgcpf>{}</cfgcpf><cfgcpt>{}</cfgcpt><scfgfu>{}</scfgfu>"
            "<scfgtu>{}</scfgtu><comrdtrate>1000</comrdtrate><cfgcalsel>2</cfgcalsel></netft>")
    cal = netft.parse_calibration_xml(page.format(1e6, 1000, "N", "N-mm"))
    assert (cal.counts_per_force_n, cal.counts_per_torque_nm) == (1e6, 1e6)
    assert cal.rdt_rate_hz == 1000.0 and cal.calibration_index == 2
    cal = netft.parse_calibration_xml(page.format(4448.2216152605, 112.9848290276167,
                                                  "lbf", "lbf-in"))
    assert cal.counts_per_force_n == pytest.approx(1000.0)
    assert cal.counts_per_torque_nm == pytest.approx(1000.0)


def test_restart_after_stop_and_start_resynchronises(box) -> None:
    client, fake = box()
    client.start()
    assert wait_for(lambda: client.records > 300, client=client)
    client.stop()
    time.sleep(0.05)
    client.poll()
    before = client.records
    client.start()  # the box starts again at rdt_sequence 1
    assert wait_for(lambda: client.records > before + 5, timeout_s=0.5, client=client)
    assert client.latest.rdt_sequence < 100  # the new stream, not the old one


def test_reboot_sequence_restart_resynchronises_within_a_few_records(box) -> None:
    client, fake = box()
    client.start()
    assert wait_for(lambda: client.records > 300, client=client)
    fake.reboot()  # rdt_sequence and ft_sequence restart while streaming on
    assert wait_for(lambda: client.latest.rdt_sequence < 50, timeout_s=0.5, client=client)
    assert client.latest.rdt_sequence <= client.RESYNC_RECORDS + 3
    assert client.sequence_resyncs == 1
    count = client.records
    assert wait_for(lambda: client.records > count + 20, client=client)


def test_stray_far_ahead_datagram_is_ignored_and_the_stream_continues(box) -> None:
    client, fake = box()
    client.start()
    assert wait_for(lambda: client.records > 50, client=client)
    stray = netft.RdtRecord(client.latest.rdt_sequence + 1_000_000, 0, 0,
                            (0, 0, -999_000_000, 0, 0, 0))
    fake.inject(netft.pack_record(stray))  # from the box's own address and port
    count = client.records
    assert wait_for(lambda: client.records > count + 50, client=client)
    assert client.out_of_window == 1 and client.sequence_resyncs == 0
    assert client.latest.force_n[2] == pytest.approx(-6.47, abs=1e-5)


def test_datagrams_from_another_sender_are_ignored(box) -> None:
    client, fake = box()
    client.start()
    assert wait_for(lambda: client.records > 20, client=client)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as other:
        other.bind(("127.0.0.1", 0))
        for k in range(5):
            seq = client.latest.rdt_sequence + 1 + k
            other.sendto(record_bytes(seq, 0, [0, 0, -999_000_000, 0, 0, 0]),
                         ("127.0.0.1", client.local_port))
    count = client.records
    assert wait_for(lambda: client.foreign_datagrams == 5 and client.records > count + 20,
                    client=client)
    assert client.latest.force_n[2] == pytest.approx(-6.47, abs=1e-5)
    assert client.health("ft").level == HealthStatus.WARN


def test_lost_start_request_is_retried_until_the_stream_comes(box) -> None:
    client, fake = box({"stale_timeout_s": 0.02}, lose_start_requests=2)
    client.start()
    assert wait_for(lambda: client.latest is not None, client=client)
    assert fake.lost_requests == 2 and client.start_retries >= 2
    # a box that forgot its client (stream stopped) is asked again
    fake.stop_streaming()
    time.sleep(0.05)
    count = client.records
    assert wait_for(lambda: client.records > count + 20, client=client)
    assert client.start_retries >= 3


def test_retry_backoff_doubles_up_to_the_maximum(client) -> None:
    clock = client.test_clock  # type: ignore[attr-defined]
    client.start_retry_max_s = 0.2
    client.start()
    times = []
    for _ in range(400):
        clock.t += 0.005
        before = client.start_requests
        client.poll()
        if client.start_requests > before:
            times.append(clock.t)
    gaps = [round(b - a, 3) for a, b in zip(times, times[1:], strict=False)]
    assert gaps[:3] == [pytest.approx(0.1, abs=0.006), pytest.approx(0.2, abs=0.006),
                        pytest.approx(0.2, abs=0.006)]


def test_error_status_records_are_not_published_but_counted(box) -> None:
    client, fake = box()
    client.start()
    assert wait_for(lambda: client.records > 20, client=client)
    good = client.latest
    fake.set_status(0x80020000)  # saturation
    assert wait_for(lambda: client.status_errors > 20, client=client)
    assert client.latest.rdt_sequence <= good.rdt_sequence + 2  # nothing new published
    health = client.health("ft")
    assert health.level == HealthStatus.ERROR and "0x80020000" in health.message
    assert dict(health.values)["status_errors"] == str(client.status_errors)
    fake.set_status(0)
    count = client.records
    assert wait_for(lambda: client.records > count + 10 and client.last_status == 0,
                    client=client)
    assert client.latest.status == 0


def test_tare_averages_n_samples(box) -> None:
    client, fake = box({"tare_samples": 50}, noise_n=0.5)
    client.start()
    assert wait_for(lambda: client.records > 10, client=client)
    assert client.tare() and client.tare_pending
    assert wait_for(lambda: not client.tare_pending, client=client)
    count = client.records
    assert wait_for(lambda: client.records > count + 200, client=client)
    # the mean of 50 noisy records is within 4 sigma / sqrt(50) of the true load
    assert client.bias_counts[2] / 1e6 == pytest.approx(-6.47, abs=4 * 0.5 / 50**0.5)
