"""Independent Net F/T clients from PyPI against the fake sensor (test dependencies only).

* ``pynetft`` (netft-cpp core): reads ``/netftapi2.xml`` (``cfgcpf``, ``cfgcpt``, ``scfgfu``,
  ``scfgtu``, ``prodname``), streams realtime records, checks ``rdt_sequence`` and
  ``ft_sequence`` (a stalled or backward ``ft_sequence`` is a fault), biases with ``0x0042``
  followed by a new start request, and reports values in the box's units.
* ``NetFT`` (``NetFT.Sensor``): raw counts, one-record and n-record requests, a software tare
  over n records, streaming and stop.

If the fake did not behave like a box in these respects, these clients would fail here.
"""

from __future__ import annotations

import socket
import time
import warnings

import pytest
from NetFT import Sensor
from pynetft import Client, Config, ForceUnit, TorqueUnit

from qddleg_core.devices import netft
from qddleg_core.devices.fake_netft import FakeNetFt, FakeNetFtConfig

TORQUE_NM = (0.1, -0.2, 0.05)


@pytest.fixture
def fake():
    config = FakeNetFtConfig(port=0, http_port=0, rate_hz=1000.0, weight_n=6.47,
                             torque_unit="Nmm", counts_per_torque=1000.0, torque_nm=TORQUE_NM)
    with FakeNetFt(config).start() as sensor:
        yield sensor


def test_pynetft_streams_values_biases_and_stops(fake) -> None:
    config = Config(sensor_host="127.0.0.1", rdt_port=fake.port, http_port=fake.http_port,
                    receive_timeout=0.5)
    with Client(config) as client:
        samples = client.samples(timeout=2.0)
        sample = next(samples)
        assert sample.force_unit is ForceUnit.NEWTON
        assert sample.torque_unit is TorqueUnit.NEWTON_MILLIMETER
        assert sample.force == pytest.approx((0.0, 0.0, -6.47), abs=1e-5)
        assert sample.torque == pytest.approx(tuple(1000 * t for t in TORQUE_NM), abs=1e-2)
        first = [next(samples) for _ in range(200)]
        steps = {b.ft_sequence - a.ft_sequence for a, b in zip(first, first[1:], strict=False)
                 if b.rdt_sequence == a.rdt_sequence + 1}
        assert steps == {7}  # 7 kHz internal rate at 1 kHz RDT
        client.bias()  # 0x0042 then a new start request: rdt_sequence starts at 1 again
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            sample = next(samples)
            if abs(sample.force[2]) < 1e-6 and sample.rdt_sequence < 100:
                break
        assert sample.force == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)
        assert sample.torque == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)
        health = client.health()
        assert health.sensor_configuration is not None
        assert health.sensor_configuration.calibration.counts_per_torque_unit == 1000.0
        assert health.device_error_count == 0 and health.ft_stall_count == 0
        assert health.ft_backward_count == 0 and health.malformed_count == 0
    time.sleep(0.05)
    assert fake.requests[-1] == netft.CMD_STOP_STREAMING
    sent = fake.records_sent
    time.sleep(0.05)
    assert fake.records_sent == sent  # stopped


def make_netft_sensor(fake: FakeNetFt) -> Sensor:
    """``NetFT.Sensor`` talks to port 49152 only: point its connected socket at the fake."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sensor = Sensor("127.0.0.1")
    sensor.sock.connect(("127.0.0.1", fake.port))
    sensor.port = fake.port
    sensor.sock.settimeout(2.0)
    return sensor


def test_netft_one_record_request_values_tare_and_stream(fake) -> None:
    sensor = make_netft_sensor(fake)
    try:
        counts = sensor.getMeasurement()  # request of one record, one record comes
        assert counts[2] == -6_470_000  # raw counts: cfgcpf 1e6 per N
        assert counts[3:] == [100_000, -200_000, 50_000]  # 100 N mm at 1000 counts per N mm
        sensor.sock.settimeout(0.1)
        with pytest.raises(socket.timeout):
            sensor.receive()  # and nothing more
        sensor.sock.settimeout(2.0)
        mean = sensor.tare(n=20)  # requests 20 records, averages them
        assert mean[2] == pytest.approx(-6_470_000)
        assert netft.CMD_START_REALTIME_STREAMING in fake.requests
        assert 20 in fake.request_counts
        sensor.startStreaming(handler=False)
        values = [sensor.receive() for _ in range(50)]
        assert all(v[2] == pytest.approx(0.0) for v in values)  # tared
        sensor.stopStreaming()
        time.sleep(0.05)
        sent = fake.records_sent
        time.sleep(0.05)
        assert fake.records_sent == sent and fake.requests[-1] == netft.CMD_STOP_STREAMING
    finally:
        sensor.sock.close()
