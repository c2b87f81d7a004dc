"""The measured return map: apex extraction and the fitted linearisation (qddleg_core.hopping).

Reference: synthetic hops from a known linear map (its slope and fixed point), and streams
built from ballistic flights whose apexes are known in closed form.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from qddleg_core import GRAVITY_M_S2
from qddleg_core.errors import ConfigError
from qddleg_core.hopping import HopRun, apex_pairs, fit_return_map, hop_apexes, kicked_pairs


def linear_hops(slope: float, fixed_m: float, start_m: float, hops: int, noise_m: float,
                seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = [start_m]
    for _ in range(hops - 1):
        x.append(fixed_m + slope * (x[-1] - fixed_m) + rng.normal(0.0, noise_m))
    return np.array(x)


@pytest.mark.parametrize("slope", [0.6, -0.4, 0.2])
def test_fit_recovers_a_known_linear_map(slope: float) -> None:
    apexes = linear_hops(slope, 0.3, 0.24, 40, noise_m=2e-4)
    fit = fit_return_map(apexes)
    low, high = fit.slope_interval
    assert low < slope < high
    assert abs(fit.slope - slope) < 0.05
    assert abs(fit.fixed_point_m - 0.3) < 1e-3
    assert fit.fixed_point_interval_m[0] < 0.3 < fit.fixed_point_interval_m[1]
    assert fit.verdict == "stable" and fit.pairs == 39


def test_noise_free_map_is_exact_and_intervals_collapse() -> None:
    apexes = linear_hops(0.5, 0.28, 0.2, 12, noise_m=0.0)
    fit = fit_return_map(apexes)
    assert fit.slope == pytest.approx(0.5, abs=1e-9)
    assert fit.fixed_point_m == pytest.approx(0.28, abs=1e-9)
    assert fit.slope_standard_error < 1e-6


def test_intervals_cover_the_true_slope_at_their_level() -> None:
    covered = 0
    trials = 200
    for seed in range(trials):
        fit = fit_return_map(linear_hops(0.5, 0.3, 0.22, 15, noise_m=1e-3, seed=seed))
        covered += fit.slope_interval[0] < 0.5 < fit.slope_interval[1]
    # 95 % intervals: about 190 of 200; the binomial's 3-sigma band is 181..199
    assert 181 <= covered <= 200


def test_detects_instability() -> None:
    apexes = linear_hops(-1.6, 0.3, 0.299, 9, noise_m=1e-5)
    fit = fit_return_map(apexes)
    assert fit.slope == pytest.approx(-1.6, abs=0.05)
    assert not fit.stable and fit.verdict == "unstable"
    growing = linear_hops(1.3, 0.3, 0.301, 9, noise_m=1e-5)
    assert fit_return_map(growing).verdict == "unstable"


def test_refuses_what_it_cannot_fit() -> None:
    with pytest.raises(ConfigError):
        fit_return_map([0.3, 0.3])
    with pytest.raises(ConfigError):
        fit_return_map([0.3] * 10)  # no perturbation
    x, y = apex_pairs([0.1, float("nan"), 0.3, 0.4, 0.5], skip=0)
    assert list(x) == [0.3, 0.4] and list(y) == [0.4, 0.5]


def ballistic_streams(apexes: list[float], lift_off_m: float = 0.2, rate_hz: float = 1000.0):
    """Stance (0.2 s at 12 N) then a ballistic flight from ``lift_off_m`` to each apex."""
    g = GRAVITY_M_S2
    t, force, z, v = [], [], [], []
    now = 0.0
    dt = 1.0 / rate_hz
    for apex in apexes:
        for _ in range(int(0.2 * rate_hz)):
            t.append(now)
            force.append(12.0)
            z.append(lift_off_m)
            v.append(0.0)
            now += dt
        speed = np.sqrt(2.0 * g * (apex - lift_off_m))
        duration = 2.0 * speed / g
        start = now
        while now - start < duration:
            s = now - start
            t.append(now)
            force.append(0.0)
            z.append(lift_off_m + speed * s - 0.5 * g * s * s)
            v.append(speed - g * s)
            now += dt
    for _ in range(200):
        t.append(now)
        force.append(12.0)
        z.append(lift_off_m)
        v.append(0.0)
        now += dt
    return np.array(t), np.array(force), np.array(z), np.array(v)


def test_hop_apexes_from_streams_match_the_ballistic_apexes() -> None:
    truth = [0.26, 0.29, 0.3, 0.305]
    t, force, z, v = ballistic_streams(truth)
    apexes, flights = hop_apexes(t, force, t, z, v)
    assert len(flights) == 4
    # the largest 1 kHz sample of a parabola lies within g dt^2 / 8 of its top
    np.testing.assert_allclose(apexes, truth, atol=2e-6)


def test_kicked_pairs_are_left_out_of_the_fit() -> None:
    apexes = list(linear_hops(0.5, 0.3, 0.3, 25, noise_m=0.0))
    # kicks after apexes 8 and 16 (1-based): an input moves the next apex off the map
    for kicked in (8, 16):
        apexes[kicked] += 0.02 if kicked == 8 else -0.02
        for n in range(kicked + 1, len(apexes)):
            apexes[n] = 0.3 + 0.5 * (apexes[n - 1] - 0.3)
    assert kicked_pairs(len(apexes), 8) == [7, 15, 23]
    clean = fit_return_map(apexes, exclude=kicked_pairs(len(apexes), 8))
    assert clean.slope == pytest.approx(0.5, abs=1e-9)
    assert clean.fixed_point_m == pytest.approx(0.3, abs=1e-9)
    assert clean.residual_rms_m < 1e-9
    assert fit_return_map(apexes).residual_rms_m > 1e-3  # with them: off the line


def test_live_run_fits_the_hops_of_one_run_only() -> None:
    truth = list(linear_hops(0.5, 0.3, 0.24, 6, noise_m=0.0))
    t, force, z, v = ballistic_streams(truth)
    _, flights = hop_apexes(t, force, t, z, v)
    run = HopRun(max_stance_s=0.5)
    fits = [run.add(flight) for flight in flights]
    assert fits[:3] == [None, None, None]
    assert fits[-1] is not None
    assert fits[-1].slope == pytest.approx(0.5, abs=1e-3)
    assert fits[-1].fixed_point_m == pytest.approx(0.3, abs=1e-4)
    later = replace(flights[0], takeoff_s=flights[-1].touchdown_s + 2.0,
                    touchdown_s=flights[-1].touchdown_s + 2.3)
    assert run.add(later) is None and run.apexes == [later.apex_m]  # a new run
