"""The h_max sweep: grid validation, chain layout, points equal single solves, pool and Dask
runs equal the serial run bit for bit, and a chain through a tiny torque is not poisoned."""

from __future__ import annotations

import csv
import math

import pytest

from qddleg_core.errors import ConfigError
from qddleg_core.optimisation.knee_extensor import KneeExtensorOptimiser
from qddleg_core.studies.sweep import (
    GridTask,
    KneeExtensorFactory,
    SweepGrid,
    chains,
    run_chain,
    run_sweep,
)

GRID = SweepGrid.from_ranges(6.2, 9.7, 3, 23.0, 37.0, 4)


@pytest.fixture(scope="module")
def serial():
    return run_sweep(GRID, KneeExtensorFactory(), workers=1)


def test_grid_from_ranges_matches_the_thesis_default():
    grid = SweepGrid.from_ranges(6.2, 9.7, 10, 23.0, 37.0, 10)
    assert grid.shape == (10, 10)
    assert grid.tau_values_nm[0] == 6.2 and grid.tau_values_nm[-1] == 9.7
    assert grid.omega_values_rad_s[0] == 23.0 and grid.omega_values_rad_s[-1] == 37.0
    steps = [b - a for a, b in zip(grid.omega_values_rad_s, grid.omega_values_rad_s[1:])]
    assert max(steps) - min(steps) < 1e-12


@pytest.mark.parametrize(
    ("args", "field"),
    [
        ((6.2, 9.7, 0, 23, 37, 10), "sweep.tau_count"),
        ((6.2, 9.7, 10, 23, 37, 0), "sweep.omega_count"),
        ((-1.0, 9.7, 10, 23, 37, 10), "sweep.tau_min"),
        ((6.2, 9.7, 10, 0.0, 37, 10), "sweep.omega_min"),
        ((9.7, 6.2, 10, 23, 37, 10), "sweep.tau_min"),
    ],
)
def test_bad_grids_are_rejected_naming_the_field(args, field):
    with pytest.raises(ConfigError) as info:
        SweepGrid.from_ranges(*args)
    assert info.value.field == field


def test_empty_or_non_positive_value_lists_are_rejected():
    with pytest.raises(ConfigError, match="empty grid"):
        SweepGrid((), (30.0,))
    with pytest.raises(ConfigError, match="> 0"):
        SweepGrid((8.0, -1.0), (30.0,))


def test_chains_cover_the_grid_once_in_serpentine_order():
    grid = SweepGrid.from_ranges(6.0, 9.0, 4, 20.0, 35.0, 3)
    work = chains(grid, rows_per_chain=2)
    assert len(work) == 2
    flat = [(t.tau_index, t.omega_index) for chain in work for t in chain]
    assert sorted(flat) == [(i, j) for i in range(4) for j in range(3)]
    assert [t.omega_index for t in work[0]] == [0, 1, 2, 2, 1, 0]
    # consecutive points of a chain are grid neighbours (the warm start's premise)
    for chain in work:
        for a, b in zip(chain, chain[1:]):
            assert abs(a.tau_index - b.tau_index) + abs(a.omega_index - b.omega_index) == 1


def test_sweep_points_equal_single_cold_solves(serial):
    optimiser = KneeExtensorOptimiser()
    assert serial.success_count == GRID.size
    for point in serial.points:
        optimiser.reset()
        single = optimiser.solve(point.tau_max_nm, point.omega_max_rad_s)
        assert single.success
        assert point.h_max_m == pytest.approx(single.h_max_m, rel=1e-6)
        assert point.stance_time_s == pytest.approx(single.stance_time_s, rel=1e-4)
        assert point.h_to_m == pytest.approx(single.h_to_m, rel=1e-5)
        assert point.v_to_m_s == pytest.approx(single.v_to_m_s, rel=1e-5)
    # warm starts were used along each chain, and the surface rises with both limits
    assert sum(p.warm_started for p in serial.points) == GRID.size - GRID.shape[0]
    h = serial.h_max_matrix()
    assert (h[1:, :] >= h[:-1, :] - 1e-6).all() and (h[:, 1:] > h[:, :-1]).all()


def test_pool_run_is_identical_to_the_serial_run(serial):
    pooled = run_sweep(GRID, KneeExtensorFactory(), workers=2)
    assert pooled.mode == "pool" and pooled.workers == 2
    assert all(a.same_result(b) for a, b in zip(serial.points, pooled.points))


def test_limits_that_cannot_lift_the_body_become_a_rejected_point():
    points = run_chain(
        KneeExtensorFactory(), [GridTask(0, 0, 0.05, 30.0), GridTask(0, 1, 8.0, 30.0)]
    )
    assert not points[0].success and points[0].status.startswith("rejected")
    assert math.isnan(points[0].h_max_m)
    assert points[1].success and not points[1].warm_started


def test_dask_run_on_a_local_cluster_equals_the_local_run(serial):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        worker_dashboard_address=None,
    ) as cluster:
        result = run_sweep(GRID, KneeExtensorFactory(), scheduler=cluster.scheduler_address)
    assert result.mode == "dask"
    assert all(a.same_result(b) for a, b in zip(serial.points, result.points))


def test_issue_12_sweep_command_gives_the_cold_optimum(tmp_path):
    """``qddleg design sweep --out X --tau-values 0.06,9.7 --omega-values 37 --rows-per-chain 2
    --workers 1`` gave 0.239 m at 9.7 N m (warm-started from the 0.06 N m point)."""
    from qddleg_ros.tools import study_sweep

    code = study_sweep.main(
        [
            "qddleg design sweep",
            "--out",
            str(tmp_path),
            "--tau-values",
            "0.06,9.7",
            "--omega-values",
            "37",
            "--rows-per-chain",
            "2",
            "--workers",
            "1",
            "--no-progress",
        ]
    )
    assert code == 0
    with open(tmp_path / "sweep.csv", newline="", encoding="utf-8") as stream:
        rows = {float(row["tau_max_nm"]): row for row in csv.DictReader(stream)}
    assert set(rows) == {0.06, 9.7}
    reference = KneeExtensorOptimiser().solve(9.7, 37.0)
    assert rows[9.7]["success"] == "True"
    assert float(rows[9.7]["h_max_m"]) == pytest.approx(reference.h_max_m, abs=1e-6)
    assert float(rows[9.7]["h_max_m"]) > 0.85
    assert rows[9.7]["warm_started"] == "False"  # its neighbour is 160x away: a cold start
    if rows[0.06]["success"] == "True":  # no upward take-off exists at 0.06 N m (infeasible)
        tiny = KneeExtensorOptimiser().solve(0.06, 37.0)
        assert float(rows[0.06]["h_max_m"]) == pytest.approx(tiny.h_max_m, abs=1e-6)


def test_a_chain_through_a_tiny_torque_equals_single_cold_solves():
    tasks = [
        GridTask(0, 0, 0.07, 37.0),
        GridTask(1, 0, 0.08, 37.0),
        GridTask(2, 0, 9.7, 37.0),
        GridTask(3, 0, 1e4, 1e4),
        GridTask(4, 0, 9.7, 37.0),
        GridTask(4, 1, 9.7, 35.0),
    ]
    points = run_chain(KneeExtensorFactory(), tasks)
    for point in points:
        single = KneeExtensorOptimiser().solve(point.tau_max_nm, point.omega_max_rad_s)
        assert point.success and single.success
        assert point.h_max_m == pytest.approx(single.h_max_m, abs=1e-6), point.row()
    # warm-started exactly where the neighbour is near (0.07 -> 0.08, 37 -> 35 rad/s)
    assert [p.warm_started for p in points] == [False, True, False, False, False, True]


def test_the_detailed_leg_sweep_takes_its_solver(tmp_path):
    """``qddleg design sweep --model detailed_leg --solver reduced_ipm``: the detailed leg's
    reduced interior point gives the reference's surface (1e-6 m) on a 2 x 3 grid, in one chain;
    a solver the detailed leg lacks (``sqp``) is refused with a one-line error."""
    from qddleg_core.leg import load_leg_description
    from qddleg_core.optimisation.detailed_leg import DetailedLegOptimiser
    from qddleg_ros.tools import study_sweep

    argv = ["qddleg design sweep", "--model", "detailed_leg", "--tau-values", "8,9.7",
            "--omega-values", "30,33.5,37", "--rows-per-chain", "2", "--workers", "1",
            "--no-progress"]
    assert study_sweep.main([*argv, "--out", str(tmp_path), "--solver", "reduced_ipm"]) == 0
    with open(tmp_path / "sweep.csv", newline="", encoding="utf-8") as stream:
        rows = list(csv.DictReader(stream))
    assert len(rows) == 6 and all(row["success"] == "True" for row in rows)
    assert sum(row["warm_started"] == "True" for row in rows) == 5  # one chain, one cold start
    reference = DetailedLegOptimiser(load_leg_description())  # built once, cold every point
    for row in rows:
        reference.reset()
        expected = reference.solve(
            tau_max_nm=float(row["tau_max_nm"]), omega_max_rad_s=float(row["omega_max_rad_s"])
        )
        assert float(row["h_max_m"]) == pytest.approx(expected.h_max_m, abs=1e-6)
    assert study_sweep.main([*argv, "--out", str(tmp_path / "x"), "--solver", "sqp"]) != 0
