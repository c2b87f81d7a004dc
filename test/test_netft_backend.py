"""The hardware backend's Net F/T wiring: calibration check/adoption at start, new parameters."""

from __future__ import annotations

import itertools
import time

import pytest

from qddleg_core.devices.fake_netft import FakeNetFt, FakeNetFtConfig
from qddleg_core.devices.hardware_backend import create_backend
from qddleg_core.errors import CalibrationMismatchError, CalibrationReadError
from qddleg_core.leg import load_leg_description

LEG = load_leg_description()
_channels = itertools.count()


def parameters(fake: FakeNetFt, **extra) -> dict:
    return {"can_interface": "virtual", "can_channel": f"ftcal_{next(_channels)}_"
            f"{time.monotonic_ns()}", "simulate_motors": True, "netft_port": fake.port,
            "netft_http_port": max(fake.http_port, 1), **extra}


@pytest.fixture
def newton_millimetre_box():
    config = FakeNetFtConfig(port=0, http_port=0, torque_unit="Nmm", counts_per_torque=1000.0,
                             torque_nm=(0.0, 0.0, 0.2))
    with FakeNetFt(config).start() as fake:
        yield fake


def test_check_refuses_counts_copied_from_cfgcpt(newton_millimetre_box) -> None:
    fake = newton_millimetre_box
    with pytest.raises(CalibrationMismatchError) as refused:
        create_backend(parameters(fake, netft_calibration="check",
                                  netft_counts_per_torque=1000.0), LEG)
    assert refused.value.field == "netft_counts_per_torque"
    assert "1e+06 counts per N m" in refused.value.reason


def test_check_passes_and_sensor_mode_converts_the_units(newton_millimetre_box) -> None:
    fake = newton_millimetre_box
    backend = create_backend(parameters(fake, netft_calibration="check",
                                        netft_counts_per_torque=1e6, netft_tare_samples=5), LEG)
    try:
        assert backend.ft.calibration is not None and backend.ft.tare_samples == 5
    finally:
        backend.close()
    backend = create_backend(parameters(fake, netft_calibration="sensor",
                                        netft_counts_per_torque=1.0), LEG)
    try:
        assert backend.ft.counts_per_torque == 1e6
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline and backend.ft.latest is None:
            backend.ft.poll()
            time.sleep(0.005)
        assert backend.ft.latest.torque_nm[2] == pytest.approx(0.2, abs=1e-3)
    finally:
        backend.close()


def test_rate_and_calibration_index_are_checked(newton_millimetre_box) -> None:
    fake = newton_millimetre_box
    with pytest.raises(CalibrationMismatchError, match="cfgcalsel"):
        create_backend(parameters(fake, netft_calibration="sensor",
                                  netft_calibration_index=3), LEG)
    with pytest.raises(CalibrationMismatchError, match="comrdtrate"):
        create_backend(parameters(fake, netft_calibration="sensor", netft_rate_hz=500.0), LEG)


def test_unreadable_calibration_page_is_a_device_error(newton_millimetre_box) -> None:
    fake = newton_millimetre_box
    fake.close_http()
    with pytest.raises(CalibrationReadError, match="netftapi2.xml"):
        create_backend(parameters(fake, netft_calibration="check", netft_http_timeout_s=0.3,
                                  netft_http_port=fake.port), LEG)
