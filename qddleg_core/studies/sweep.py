"""The h_max surface of thesis Figure 2.2: a tau_max x omega_max grid of full optimisations.

Layout: the grid's rows are torque limits (index ``i``), its columns speed limits (``j``).
Work is split into *chains*: chain ``c`` holds rows ``[c r, (c + 1) r)`` (``r`` =
``rows_per_chain``) walked serpentine (even rows left to right, odd rows right to left), so each
point is warm-started from its grid neighbour, the previous point of its chain. The first point
of a chain starts cold after ``reset()``. Chains are independent: they run on a process pool (each
worker process builds its solver once, :func:`solver_for`) or on a Dask cluster, and because the
chain layout depends only on the grid and ``rows_per_chain`` -- never on the number of workers --
the results are identical bit for bit in serial, pool and Dask runs.

CasADi is not imported here; the solver factories import their optimiser lazily.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from qddleg_core.errors import ConfigError
from qddleg_core.plan import JumpPlan
from qddleg_core.validation import require_positive

# --- grid ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class SweepGrid:
    """The limits to sweep: every (tau, omega) pair of the two value lists.

    Attributes:
        tau_values_nm: Effective joint torque limits (N m), > 0.
        omega_values_rad_s: Effective joint speed limits (rad/s), > 0.
    """

    tau_values_nm: tuple[float, ...]
    omega_values_rad_s: tuple[float, ...]

    def __post_init__(self) -> None:
        if not self.tau_values_nm:
            raise ConfigError("sweep.tau_values_nm", "empty grid: give at least one torque limit")
        if not self.omega_values_rad_s:
            raise ConfigError(
                "sweep.omega_values_rad_s", "empty grid: give at least one speed limit"
            )
        for k, value in enumerate(self.tau_values_nm):
            require_positive(f"sweep.tau_values_nm[{k}]", value)
        for k, value in enumerate(self.omega_values_rad_s):
            require_positive(f"sweep.omega_values_rad_s[{k}]", value)

    @staticmethod
    def from_ranges(
        tau_min_nm: float,
        tau_max_nm: float,
        tau_count: int,
        omega_min_rad_s: float,
        omega_max_rad_s: float,
        omega_count: int,
    ) -> SweepGrid:
        """Evenly spaced values, both ends included (thesis: 6.2-9.7 N m, 23-37 rad/s, 10 each).

        Raises:
            ConfigError: a count < 1, a non-positive bound, or min > max.
        """
        values = []
        for name, low, high, count in (
            ("tau", tau_min_nm, tau_max_nm, tau_count),
            ("omega", omega_min_rad_s, omega_max_rad_s, omega_count),
        ):
            if isinstance(count, bool) or int(count) != count or count < 1:
                raise ConfigError(
                    f"sweep.{name}_count", f"empty grid: need >= 1 value, got {count!r}"
                )
            lo = require_positive(f"sweep.{name}_min", low)
            hi = require_positive(f"sweep.{name}_max", high)
            if lo > hi:
                raise ConfigError(f"sweep.{name}_min", f"{lo} is above {name}_max {hi}")
            values.append(tuple(float(v) for v in np.linspace(lo, hi, int(count))))
        return SweepGrid(values[0], values[1])

    @property
    def shape(self) -> tuple[int, int]:
        """(number of torque values, number of speed values)."""
        return len(self.tau_values_nm), len(self.omega_values_rad_s)

    @property
    def size(self) -> int:
        """Number of grid points."""
        return self.shape[0] * self.shape[1]


@dataclass(frozen=True)
class GridTask:
    """One point to solve: its grid indices and limits."""

    tau_index: int
    omega_index: int
    tau_max_nm: float
    omega_max_rad_s: float


def chains(grid: SweepGrid, rows_per_chain: int = 1) -> list[list[GridTask]]:
    """Split the grid into serpentine warm-start chains of ``rows_per_chain`` rows each."""
    if (
        isinstance(rows_per_chain, bool)
        or int(rows_per_chain) != rows_per_chain
        or rows_per_chain < 1
    ):
        raise ConfigError(
            "sweep.rows_per_chain", f"must be an integer >= 1, got {rows_per_chain!r}"
        )
    rows, cols = grid.shape
    out: list[list[GridTask]] = []
    for first in range(0, rows, int(rows_per_chain)):
        chain: list[GridTask] = []
        for i in range(first, min(rows, first + int(rows_per_chain))):
            order = range(cols) if (i - first) % 2 == 0 else range(cols - 1, -1, -1)
            chain += [
                GridTask(i, j, grid.tau_values_nm[i], grid.omega_values_rad_s[j]) for j in order
            ]
        out.append(chain)
    return out


# --- results ------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class SweepPoint:
    """The optimum at one grid point.

    Attributes:
        tau_index, omega_index: Grid indices.
        tau_max_nm, omega_max_rad_s: The limits (N m, rad/s).
        h_max_m, h_to_m, v_to_m_s, stance_time_s: The plan's jump figures (NaN if failed).
        success: Whether the solver converged.
        status: Solver status (or the reason a point was rejected).
        iterations: Solver iterations.
        solve_time_s: Wall time of the solve (s).
        warm_started: Whether its optimum came from a warm start from its neighbour's plan (a
            neighbour at limits more than ``warm_start_limit_ratio`` away is not used: the
            point starts cold, see ``docs/optimiser.md``).
        plan: The full plan (trajectories for the AOR), None if the point was rejected.
    """

    tau_index: int
    omega_index: int
    tau_max_nm: float
    omega_max_rad_s: float
    h_max_m: float
    h_to_m: float
    v_to_m_s: float
    stance_time_s: float
    success: bool
    status: str
    iterations: int
    solve_time_s: float
    warm_started: bool
    plan: JumpPlan | None = None

    CSV_FIELDS = (
        "tau_max_nm",
        "omega_max_rad_s",
        "h_max_m",
        "h_to_m",
        "v_to_m_s",
        "stance_time_s",
        "status",
        "success",
        "iterations",
        "solve_time_s",
        "warm_started",
    )

    def row(self) -> dict[str, Any]:
        """The CSV/JSON record of the point."""
        return {name: getattr(self, name) for name in self.CSV_FIELDS}

    def same_result(self, other: SweepPoint) -> bool:
        """True if both points hold bit-identical optima (timing ignored)."""
        scalars = ("h_max_m", "h_to_m", "v_to_m_s", "stance_time_s")
        if (self.tau_index, self.omega_index, self.success, self.status) != (
            other.tau_index,
            other.omega_index,
            other.success,
            other.status,
        ):
            return False
        for name in scalars:
            a, b = getattr(self, name), getattr(other, name)
            if not (a == b or (math.isnan(a) and math.isnan(b))):
                return False
        if (self.plan is None) != (other.plan is None):
            return False
        if self.plan is not None and other.plan is not None:
            return bool(
                np.array_equal(self.plan.knee_torque_nm, other.plan.knee_torque_nm)
                and np.array_equal(self.plan.knee_velocity_rad_s, other.plan.knee_velocity_rad_s)
            )
        return True


@dataclass(frozen=True, eq=False)
class SweepResult:
    """Every point of a sweep, in grid order (row-major), and how it ran."""

    grid: SweepGrid
    points: tuple[SweepPoint, ...]
    wall_time_s: float
    mode: str
    workers: int
    rows_per_chain: int
    model: str = "knee_extensor"
    metadata: dict[str, Any] = field(default_factory=dict)

    def h_max_matrix(self) -> np.ndarray:
        """h_max (m) as a (tau count) x (omega count) array (NaN where a solve failed)."""
        out = np.full(self.grid.shape, np.nan)
        for p in self.points:
            out[p.tau_index, p.omega_index] = p.h_max_m
        return out

    def point(self, tau_index: int, omega_index: int) -> SweepPoint:
        """The point at grid indices (i, j)."""
        return self.points[tau_index * self.grid.shape[1] + omega_index]

    @property
    def success_count(self) -> int:
        """Number of converged points."""
        return sum(1 for p in self.points if p.success)

    def rows(self) -> list[dict[str, Any]]:
        """CSV/JSON records of every point."""
        return [p.row() for p in self.points]


# --- solvers -------------------------------------------------------------------------------


class LimitSolver(Protocol):
    """Anything solving a jump for a (tau_max, omega_max) box, warm-startable."""

    def solve(
        self, tau_max_nm: float, omega_max_rad_s: float, warm_start: JumpPlan | None = None
    ) -> JumpPlan:
        """Return the optimal plan under the limits."""
        ...

    def reset(self) -> None:
        """Forget any remembered previous solution."""
        ...


class SolverFactory(Protocol):
    """A picklable, hashable recipe for a :class:`LimitSolver` (built once per process)."""

    @property
    def name(self) -> str:
        """Model name written into the results."""
        ...

    def build(self) -> LimitSolver:
        """Build the solver (expensive: builds the NLP)."""
        ...


@dataclass(frozen=True)
class KneeExtensorFactory:
    """The knee-extensor optimiser of thesis section 2.1.3 (the default model).

    Attributes:
        config_path: ``optimiser.yaml``-style file; None for :class:`KneeExtensorConfig` defaults.
        overrides: ``(field, value)`` pairs applied on top (e.g. ``(("node_count", 30),)``).
        solver: The optimiser's ``solver`` (``ipopt``, the reference, or one of
            ``knee_extensor.SOLVERS``).
    """

    config_path: str | None = None
    overrides: tuple[tuple[str, Any], ...] = ()
    name: str = "knee_extensor"
    solver: str = "ipopt"

    def config(self) -> Any:
        """The validated :class:`KneeExtensorConfig`."""
        from qddleg_core.optimisation.knee_extensor import KneeExtensorConfig

        config = (
            KneeExtensorConfig.load(self.config_path) if self.config_path else KneeExtensorConfig()
        )
        return config.replace(**dict(self.overrides)) if self.overrides else config

    def check_solver(self) -> None:
        """Raise :class:`ConfigError` if ``solver`` is not one of ``knee_extensor.SOLVERS``."""
        from qddleg_core.optimisation.knee_extensor import SOLVERS

        if self.solver not in SOLVERS:
            raise ConfigError("sweep.solver", f"must be one of {SOLVERS}, got {self.solver!r}")

    def build(self) -> LimitSolver:
        """A :class:`KneeExtensorOptimiser` (its solve signature is the LimitSolver's)."""
        from qddleg_core.optimisation.knee_extensor import KneeExtensorOptimiser

        return KneeExtensorOptimiser(self.config(), solver=self.solver)


class _DetailedBox:
    """Adapter: the detailed leg model under a box of limits (both joints)."""

    def __init__(self, optimiser: Any) -> None:
        self.optimiser = optimiser

    def solve(
        self, tau_max_nm: float, omega_max_rad_s: float, warm_start: JumpPlan | None = None
    ) -> JumpPlan:
        return self.optimiser.solve(
            warm_start=warm_start, tau_max_nm=tau_max_nm, omega_max_rad_s=omega_max_rad_s
        )

    def reset(self) -> None:
        self.optimiser.reset()


@dataclass(frozen=True)
class DetailedLegFactory:
    """The detailed leg model (link masses, rotor inertia, foot offset) under box limits.

    Attributes:
        leg_path: Leg description YAML (default ``config/leg.yaml``).
        gear_ratio: Gear ratio for the reflected rotor inertia (default: the leg's).
        overrides: Knee-extensor config overrides (node count, bounds, solver settings).
        solver: The optimiser's ``solver`` (``ipopt``, the reference, ``fast`` or
            ``reduced_ipm``: ``detailed_leg.DETAILED_LEG_SOLVERS``).
    """

    leg_path: str | None = None
    gear_ratio: float | None = None
    overrides: tuple[tuple[str, Any], ...] = ()
    name: str = "detailed_leg"
    solver: str = "ipopt"

    def build(self) -> LimitSolver:
        """A :class:`DetailedLegOptimiser` behind the LimitSolver interface."""
        import dataclasses

        from qddleg_core.leg import load_leg_description
        from qddleg_core.optimisation.detailed_leg import DetailedLegOptimiser
        from qddleg_core.optimisation.knee_extensor import KneeExtensorConfig

        leg = load_leg_description(self.leg_path)
        if self.gear_ratio is not None:
            leg = dataclasses.replace(
                leg,
                hip_actuator=dataclasses.replace(leg.hip_actuator, gear_ratio=self.gear_ratio),
                knee_actuator=dataclasses.replace(leg.knee_actuator, gear_ratio=self.gear_ratio),
            )
        config = KneeExtensorConfig().replace(**dict(self.overrides))
        return _DetailedBox(DetailedLegOptimiser(leg, config, solver=self.solver))


@dataclass(frozen=True)
class RebuildEachSolveFactory:
    """Benchmark baseline: wraps a factory so every solve builds a fresh NLP and starts cold."""

    inner: Any
    name: str = "rebuild_each_solve"

    def build(self) -> LimitSolver:
        """A solver that rebuilds itself on every call."""
        return _Rebuilding(self.inner)


class _Rebuilding:
    def __init__(self, inner: Any) -> None:
        self.inner = inner

    def solve(
        self, tau_max_nm: float, omega_max_rad_s: float, warm_start: JumpPlan | None = None
    ) -> JumpPlan:
        del warm_start  # a fresh solver every time: no warm start
        solver: LimitSolver = self.inner.build()
        return solver.solve(tau_max_nm, omega_max_rad_s, None)

    def reset(self) -> None:
        pass


_SOLVERS: dict[Any, LimitSolver] = {}
"""Per-process cache: one solver per factory (built on first use in each worker)."""


def solver_for(factory: SolverFactory) -> LimitSolver:
    """The process's solver for ``factory``, built on first use."""
    solver = _SOLVERS.get(factory)
    if solver is None:
        solver = factory.build()
        _SOLVERS[factory] = solver
    return solver


def _init_worker(factory: SolverFactory) -> None:
    solver_for(factory)


# --- running -------------------------------------------------------------------------------


def solve_point(solver: LimitSolver, task: GridTask, warm_start: JumpPlan | None) -> SweepPoint:
    """Solve one grid point; invalid limits become a failed point naming the reason."""
    try:
        plan = solver.solve(task.tau_max_nm, task.omega_max_rad_s, warm_start)
    except ConfigError as error:
        nan = float("nan")
        return SweepPoint(
            task.tau_index,
            task.omega_index,
            task.tau_max_nm,
            task.omega_max_rad_s,
            nan,
            nan,
            nan,
            nan,
            False,
            f"rejected: {error}",
            0,
            0.0,
            False,
            None,
        )
    return SweepPoint(
        tau_index=task.tau_index,
        omega_index=task.omega_index,
        tau_max_nm=task.tau_max_nm,
        omega_max_rad_s=task.omega_max_rad_s,
        h_max_m=float(plan.h_max_m),
        h_to_m=float(plan.h_to_m),
        v_to_m_s=float(plan.v_to_m_s),
        stance_time_s=float(plan.stance_time_s),
        success=bool(plan.success),
        status=str(plan.status),
        iterations=int(plan.iterations),
        solve_time_s=float(plan.solve_time_s),
        warm_started=bool(plan.extras.get("warm_started", 0.0)),
        plan=plan,
    )


def run_chain(factory: SolverFactory, chain: Sequence[GridTask]) -> list[SweepPoint]:
    """Solve a chain in order, each point offered the previous successful one as warm start.

    The solver uses that plan only if its limits are near the point's (else it starts cold), and
    a failed point is never passed on. The solver is reset first, so a chain's results never
    depend on what the process solved before (that is what makes pool and Dask runs equal the
    serial run).
    """
    solver = solver_for(factory)
    solver.reset()
    previous: JumpPlan | None = None
    out = []
    for task in chain:
        point = solve_point(solver, task, previous)
        if point.success and point.plan is not None:
            previous = point.plan
        out.append(point)
    return out


def _progress(total: int, enabled: bool, description: str) -> Any:
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=description, unit="pt", leave=False)


def _collect(
    chunks: Iterable[list[SweepPoint]],
    work: list[list[GridTask]],
    progress: bool,
    description: str,
) -> list[SweepPoint]:
    """Concatenate the points of ``work``'s chains as ``chunks`` yields them (progress bar)."""
    bar = _progress(sum(len(c) for c in work), progress, description)
    points: list[SweepPoint] = []
    for chunk in chunks:
        points += chunk
        if bar is not None:
            bar.update(len(chunk))
    if bar is not None:
        bar.close()
    return points


def run_sweep(
    grid: SweepGrid,
    factory: SolverFactory | None = None,
    workers: int | None = None,
    rows_per_chain: int = 1,
    progress: bool = False,
    scheduler: str | None = None,
) -> SweepResult:
    """Run the sweep: serial (``workers=1``), on a local process pool, or on Dask.

    Args:
        grid: The limits to sweep.
        factory: Solver recipe (default :class:`KneeExtensorFactory`).
        workers: Local worker processes (default: CPU count, at most the chain count);
            1 runs in this process.
        rows_per_chain: Grid rows per warm-start chain (fixes the results; see the module doc).
        progress: Show a tqdm progress bar on stderr.
        scheduler: A Dask scheduler address (``tcp://host:port``): run the chains there.

    Returns:
        A :class:`SweepResult` with the points in row-major grid order.
    """
    recipe: SolverFactory = factory if factory is not None else KneeExtensorFactory()
    work = chains(grid, rows_per_chain)
    started = time.perf_counter()
    if scheduler is not None:
        points, used = _run_dask(recipe, work, scheduler, progress), -1
        mode = "dask"
    else:
        count = workers if workers is not None else (os.cpu_count() or 1)
        if isinstance(count, bool) or int(count) != count or count < 1:
            raise ConfigError("sweep.workers", f"must be an integer >= 1, got {workers!r}")
        used = max(1, min(int(count), len(work)))
        if used == 1:
            points = _run_serial(recipe, work, progress)
            mode = "serial"
        else:
            points = _run_pool(recipe, work, used, progress)
            mode = "pool"
    elapsed = time.perf_counter() - started
    ordered = sorted(points, key=lambda p: (p.tau_index, p.omega_index))
    return SweepResult(
        grid=grid,
        points=tuple(ordered),
        wall_time_s=elapsed,
        mode=mode,
        workers=used,
        rows_per_chain=int(rows_per_chain),
        model=getattr(recipe, "name", type(recipe).__name__),
    )


def _run_serial(
    factory: SolverFactory, work: list[list[GridTask]], progress: bool
) -> list[SweepPoint]:
    return _collect(
        (run_chain(factory, chain) for chain in work),
        work,
        progress,
        "h_max sweep",
    )


def _run_pool(
    factory: SolverFactory, work: list[list[GridTask]], workers: int, progress: bool
) -> list[SweepPoint]:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # fork: workers start in milliseconds and inherit this process's memory. The solver is
    # built here once before forking, so every worker inherits a ready NLP (the initializer
    # finds it in the per-process cache); a worker started later (e.g. after a crash) builds
    # its own in the initializer.
    solver_for(factory)
    context = multiprocessing.get_context("fork")
    with ProcessPoolExecutor(
        workers, mp_context=context, initializer=_init_worker, initargs=(factory,)
    ) as pool:
        futures = [pool.submit(run_chain, factory, chain) for chain in work]
        return _collect(
            (future.result() for future in as_completed(futures)),
            work,
            progress,
            "h_max sweep",
        )


def _run_dask(
    factory: SolverFactory, work: list[list[GridTask]], scheduler: str, progress: bool
) -> list[SweepPoint]:
    try:
        from distributed import Client
    except ImportError as error:  # pragma: no cover - distributed is a pinned requirement
        raise ConfigError("sweep.scheduler", f"dask.distributed unavailable: {error}") from None
    try:
        client = Client(scheduler, timeout="10s", set_as_default=False)
    except (OSError, TimeoutError, ValueError) as error:
        raise ConfigError("sweep.scheduler", f"cannot connect to {scheduler!r}: {error}") from None
    try:
        futures = client.map(run_chain, [factory] * len(work), work, pure=False)
        # in submission order; the cluster runs them concurrently
        return _collect(
            (future.result() for future in futures),
            work,
            progress,
            "h_max sweep (dask)",
        )
    finally:
        client.close()


# --- output --------------------------------------------------------------------------------


def write_csv(result: SweepResult, path: Path | str) -> Path:
    """Write every point's record as CSV."""
    import csv

    path = Path(path)
    with open(path, "w", newline="", encoding="utf-8") as stream:
        writer = csv.DictWriter(stream, fieldnames=list(SweepPoint.CSV_FIELDS))
        writer.writeheader()
        for row in result.rows():
            writer.writerow(row)
    return path


def write_json(result: SweepResult, path: Path | str, extra: dict[str, Any] | None = None) -> Path:
    """Write the sweep (grid, run info, every point) as JSON (NaN written as null)."""
    import json

    def clean(value: Any) -> Any:
        if isinstance(value, float) and not math.isfinite(value):
            return None
        return value

    document = {
        "model": result.model,
        "mode": result.mode,
        "workers": result.workers,
        "rows_per_chain": result.rows_per_chain,
        "wall_time_s": result.wall_time_s,
        "tau_values_nm": list(result.grid.tau_values_nm),
        "omega_values_rad_s": list(result.grid.omega_values_rad_s),
        "success_count": result.success_count,
        "points": [{k: clean(v) for k, v in row.items()} for row in result.rows()],
    }
    if extra:
        document.update(extra)
    path = Path(path)
    path.write_text(json.dumps(document, indent=1), encoding="utf-8")
    return path


def successful_plans(points: Iterable[SweepPoint]) -> list[JumpPlan]:
    """The plans of every converged point."""
    return [p.plan for p in points if p.success and p.plan is not None]
