"""The foot-contact detector: hysteresis, confirmation, interpolated event times."""

from __future__ import annotations

import math

import numpy as np
import pytest

from qddleg_core.contact import (
    ContactConfig,
    ContactDetector,
    ContactEvent,
    crossing_time,
    foot_on_ground,
)
from qddleg_core.errors import ConfigError


def feed(detector: ContactDetector, samples) -> list[ContactEvent]:
    events = []
    for t, f in samples:
        event = detector.update(t, f)
        if event is not None:
            events.append(event)
    return events


def test_crossing_time_is_the_linear_interpolation():
    assert crossing_time(1.0, 0.0, 2.0, 4.0, 1.0) == pytest.approx(1.25, abs=1e-15)
    assert crossing_time(0.010, 0.5, 0.011, 2.9, 2.0) == pytest.approx(0.010625, abs=1e-15)
    assert crossing_time(0.0, 3.0, 0.5, 1.0, 1.5) == pytest.approx(0.375, abs=1e-15)  # falling
    assert crossing_time(0.0, 1.0, 1.0, 1.0, 1.0) == 1.0  # flat: the later sample
    # a level outside the segment is clamped to its ends
    assert crossing_time(2.0, 0.0, 3.0, 1.0, 5.0) == 3.0
    assert crossing_time(2.0, 0.0, 3.0, 1.0, -5.0) == 2.0


def test_the_first_sample_decides_the_state_without_an_event():
    for force, contact in ((0.0, False), (1.0, False), (1.0001, True), (1.5, True), (50, True)):
        detector = ContactDetector()
        assert detector.in_contact is None
        assert detector.update(0.0, force) is None
        assert detector.in_contact is contact
        assert detector.last_event is None


def test_hysteresis_touch_down_above_on_and_take_off_below_off():
    detector = ContactDetector(ContactConfig(contact_on_n=2.0, contact_off_n=1.0,
                                             contact_samples=1))
    detector.update(0.0, 0.0)
    # between the thresholds: no change either way
    assert feed(detector, [(0.001, 1.5), (0.002, 1.99), (0.003, 2.0), (0.004, 1.2)]) == []
    assert detector.in_contact is False
    [down] = feed(detector, [(0.005, 2.5)])
    assert down.kind == "touch_down" and detector.in_contact is True
    assert down.time_s == pytest.approx(0.004 + (2.0 - 1.2) / (2.5 - 1.2) * 0.001, abs=1e-15)
    assert detector.last_event is down
    # noise around the on threshold does not chatter once in contact
    assert feed(detector, [(0.006, 1.9), (0.007, 2.1), (0.008, 1.1), (0.009, 1.0)]) == []
    [up] = feed(detector, [(0.010, 0.2)])
    assert up.kind == "take_off" and detector.in_contact is False
    assert up.time_s == pytest.approx(0.009, abs=1e-15)  # 1.0 -> 0.2 crosses 1.0 at its start
    assert detector.last_event is up


def test_a_single_spike_is_not_a_change_consecutive_samples_are():
    config = ContactConfig(contact_on_n=2.0, contact_off_n=1.0, contact_samples=3)
    detector = ContactDetector(config)
    detector.update(0.0, 0.0)
    # spikes of one and of two samples beyond the threshold
    assert feed(detector, [(0.001, 5.0), (0.002, 0.0), (0.003, 5.0), (0.004, 5.0),
                           (0.005, 1.5)]) == []
    assert detector.in_contact is False
    # three consecutive: the change, timed at the first crossing of this run
    assert feed(detector, [(0.006, 3.5)]) == []
    assert feed(detector, [(0.007, 4.0)]) == []
    [event] = feed(detector, [(0.008, 4.0)])
    assert event == ContactEvent("touch_down", pytest.approx(0.005 + (0.5 / 2.0) * 0.001))
    # the same for take-off; a single dip is not one
    assert feed(detector, [(0.009, 0.0), (0.010, 3.0), (0.011, 0.5), (0.012, 0.5)]) == []
    [event] = feed(detector, [(0.013, 0.5)])
    assert event.kind == "take_off"
    assert event.time_s == pytest.approx(0.010 + (2.0 / 2.5) * 0.001, abs=1e-15)


@pytest.mark.parametrize("samples", [1, 2, 3, 5, 8])
def test_event_times_do_not_depend_on_the_sample_count(samples):
    # F = 100 t - 3 rises through 2 N at t = 0.05 and (falling 300 N/s from 0.2 s) through
    # 1 N at 0.2 + (17 - 1) / 300; linear, so the interpolated crossings are exact.
    rng = np.random.default_rng(samples)
    stamps = np.sort(rng.uniform(0.0, 0.4, 400))

    def force(t: float) -> float:
        return 100.0 * t - 3.0 if t < 0.2 else 17.0 - 300.0 * (t - 0.2)

    detector = ContactDetector(ContactConfig(contact_samples=samples))
    events = feed(detector, [(float(t), force(float(t))) for t in stamps])
    assert [e.kind for e in events] == ["touch_down", "take_off"]
    assert events[0].time_s == pytest.approx(0.05, abs=1e-12)
    assert events[1].time_s == pytest.approx(0.2 + 16.0 / 300.0, abs=1e-12)


def test_out_of_order_repeated_and_non_finite_samples_are_ignored():
    detector = ContactDetector(ContactConfig(contact_samples=2))
    detector.update(1.0, 0.0)
    assert detector.update(1.001, 3.0) is None  # first beyond
    # none of these resets the count or counts as the second sample
    for t, f in ((1.001, 0.0), (1.001, 3.0), (0.5, 0.0), (0.5, 3.0), (math.nan, 3.0),
                 (1.0015, math.nan), (math.inf, 3.0), (1.0015, math.inf), (1.0015, -math.inf)):
        assert detector.update(t, f) is None
    assert detector.in_contact is False
    event = detector.update(1.002, 3.0)
    assert event is not None and event.kind == "touch_down"
    assert event.time_s == pytest.approx(1.0 + 2.0 / 3.0 * 0.001, abs=1e-15)
    # ignored samples before the first one do not decide the state
    fresh = ContactDetector()
    assert fresh.update(math.nan, 10.0) is None and fresh.update(0.0, math.nan) is None
    assert fresh.in_contact is None
    fresh.update(0.0, 0.0)
    assert fresh.in_contact is False


def test_reset_forgets_the_state():
    detector = ContactDetector(ContactConfig(contact_samples=1))
    feed(detector, [(0.0, 0.0), (0.1, 5.0)])
    assert detector.in_contact is True and detector.last_event is not None
    detector.update(0.2, 0.0)  # in contact, one sample beyond off: take-off
    detector.reset()
    assert detector.in_contact is None and detector.last_event is None
    # an older stamp is accepted again after the reset and decides the state afresh
    assert detector.update(0.05, 5.0) is None
    assert detector.in_contact is True
    two = ContactDetector(ContactConfig(contact_samples=2))
    feed(two, [(0.0, 0.0), (0.1, 5.0)])  # one of two samples
    two.reset()
    two.update(0.0, 0.0)
    assert two.update(0.1, 5.0) is None  # the count was forgotten too


def test_default_config_and_contact_samples_from_float():
    config = ContactConfig()
    assert (config.contact_on_n, config.contact_off_n, config.push_on_n, config.min_flight_s,
            config.contact_samples) == (2.0, 1.0, 10.0, 0.01, 2)
    assert ContactDetector().config == config
    ContactConfig(contact_samples=3.0)  # an integral float is an integer
    ContactConfig(contact_on_n=-1.0, contact_off_n=-2.0, push_on_n=-1.0, min_flight_s=0.0)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"contact_off_n": 2.0},
        {"contact_off_n": 3.0},
        {"push_on_n": 1.9},
        {"min_flight_s": -0.001},
        {"contact_on_n": math.nan},
        {"contact_off_n": math.nan},
        {"contact_on_n": math.inf},
        {"contact_off_n": -math.inf},
        {"push_on_n": math.inf},
        {"min_flight_s": math.inf},
        {"contact_samples": 0},
        {"contact_samples": -1},
        {"contact_samples": 1.5},
    ],
)
def test_config_is_validated(kwargs):
    with pytest.raises(ConfigError):
        ContactConfig(**kwargs)


@pytest.mark.parametrize("samples", [math.nan, math.inf])
def test_non_finite_contact_samples_is_a_config_error(samples):
    with pytest.raises(ConfigError):
        ContactConfig(contact_samples=samples)


def test_foot_on_ground_within_the_clearance():
    assert foot_on_ground(0.004, 0.005)
    assert foot_on_ground(-0.01, 0.005)
    assert not foot_on_ground(0.005, 0.005)
    assert not foot_on_ground(0.2, 0.005)
