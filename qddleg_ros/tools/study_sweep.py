"""``qddleg design sweep``: the h_max surface over a tau_max x omega_max grid (thesis Fig. 2.2).

Writes into ``--out DIR``: ``sweep.csv`` and ``sweep.json`` (every point: limits, h_max, h_to,
v_to, T_st, status), ``h_max_surface.png`` (3-D surface) and ``h_max_contour.png`` (filled
contours with labelled level curves). ``--scheduler tcp://host:port`` runs the chains on a Dask
cluster instead of the local process pool.

Also holds the sweep options and run shared with ``qddleg design aor``
(:func:`add_sweep_options`, :func:`sweep_from_args`); the plumbing every study tool shares is in
:mod:`qddleg_ros.tools._study_common`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from qddleg_core.errors import ConfigError
from qddleg_ros.tools._study_common import (
    design_defaults,
    float_list,
    prepare_out,
    program,
    pyplot,
    run_tool,
    save_figure,
)

# --- sweep options shared with ``aor`` -----------------------------------------------------


def add_sweep_options(parser: argparse.ArgumentParser) -> None:
    """The grid and run options (shared by ``sweep`` and ``aor``)."""
    group = parser.add_argument_group("grid (defaults: config/design.yaml design.sweep)")
    group.add_argument("--tau-min", type=float, help="lowest torque limit (N m)")
    group.add_argument("--tau-max", type=float, help="highest torque limit (N m)")
    group.add_argument("--tau-count", type=int, help="number of torque limits")
    group.add_argument("--omega-min", type=float, help="lowest speed limit (rad/s)")
    group.add_argument("--omega-max", type=float, help="highest speed limit (rad/s)")
    group.add_argument("--omega-count", type=int, help="number of speed limits")
    group.add_argument(
        "--tau-values", type=float_list, help="explicit torque limits, e.g. 6.2,8,9.7"
    )
    group.add_argument("--omega-values", type=float_list, help="explicit speed limits (rad/s)")
    run = parser.add_argument_group("run")
    run.add_argument("--workers", type=int, help="local worker processes (default: every core)")
    run.add_argument("--rows-per-chain", type=int, help="grid rows per warm-start chain")
    run.add_argument(
        "--scheduler", help="Dask scheduler address tcp://host:port (distributed run)"
    )
    run.add_argument("--model", choices=("knee_extensor", "detailed_leg"), help="optimiser model")
    run.add_argument("--leg", help="leg YAML for --model detailed_leg (default config/leg.yaml)")
    run.add_argument("--optimiser-config", help="optimiser.yaml for the knee extensor")
    run.add_argument(
        "--solver",
        help="warm solver: ipopt (reference, default), fast, sqp (knee extensor only), "
        "reduced_ipm (docs/optimiser.md)",
    )
    run.add_argument("--node-count", type=int, help="optimiser nodes N (override)")
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--design-config", help="design.yaml (default config/design.yaml)")


def sweep_from_args(args: argparse.Namespace) -> Any:
    """Build the grid and factory from parsed options and run the sweep."""
    from qddleg_core.studies.sweep import (
        DetailedLegFactory,
        KneeExtensorFactory,
        SweepGrid,
        run_sweep,
    )

    d = design_defaults("sweep", args.design_config)

    def pick(name: str, key: str, default: Any) -> Any:
        value = getattr(args, name)
        return value if value is not None else d.get(key, default)

    grid = SweepGrid.from_ranges(
        pick("tau_min", "tau_min_nm", 6.2),
        pick("tau_max", "tau_max_nm", 9.7),
        pick("tau_count", "tau_count", 10),
        pick("omega_min", "omega_min_rad_s", 23.0),
        pick("omega_max", "omega_max_rad_s", 37.0),
        pick("omega_count", "omega_count", 10),
    )
    if args.tau_values is not None or args.omega_values is not None:
        grid = SweepGrid(
            tuple(args.tau_values) if args.tau_values is not None else grid.tau_values_nm,
            tuple(args.omega_values) if args.omega_values is not None else grid.omega_values_rad_s,
        )
    overrides: tuple[tuple[str, Any], ...] = ()
    if args.node_count is not None:
        overrides = (("node_count", args.node_count),)
    model = pick("model", "model", "knee_extensor")
    factory: Any
    if model == "knee_extensor":
        factory = KneeExtensorFactory(
            args.optimiser_config, overrides, solver=str(pick("solver", "solver", "ipopt"))
        )
        factory.config()  # validate now: a bad config is a one-line error, not a worker crash
        factory.check_solver()
    elif model == "detailed_leg":
        factory = DetailedLegFactory(
            args.leg, None, overrides, solver=str(pick("solver", "solver", "ipopt"))
        )
        factory.build()
    else:
        raise ConfigError(
            "design.sweep.model", f"must be knee_extensor or detailed_leg, got {model!r}"
        )
    workers = pick("workers", "workers", 0)
    workers = None if not workers else int(workers)
    return run_sweep(
        grid,
        factory,
        workers=workers,
        rows_per_chain=int(pick("rows_per_chain", "rows_per_chain", 1)),
        progress=not args.no_progress,
        scheduler=args.scheduler,
    )


# --- figures -------------------------------------------------------------------------------


def draw_surface(result: Any, path: Path) -> Path:
    """3-D surface of h_max over (omega_max, tau_max), as the thesis's Figure 2.2."""
    import numpy as np

    plt = pyplot()
    h = result.h_max_matrix()
    omega, tau = np.meshgrid(result.grid.omega_values_rad_s, result.grid.tau_values_nm)
    fig = plt.figure(figsize=(7.5, 5.5))
    ax = fig.add_subplot(projection="3d")
    surface = ax.plot_surface(omega, tau, h, cmap="viridis", edgecolor="k", linewidth=0.2)
    if h.shape[0] > 1 and h.shape[1] > 1 and np.isfinite(h).sum() > 3:
        ax.contour(omega, tau, h, levels=8, zdir="z", offset=float(np.nanmin(h)), cmap="viridis")
    ax.set_xlabel(r"$\omega_{max}$ (rad/s)")
    ax.set_ylabel(r"$\tau_{max}$ (N m)")
    ax.set_zlabel(r"$h_{max}$ (m)")
    ax.set_title(f"Maximal achievable height ({result.model})")
    fig.colorbar(surface, ax=ax, shrink=0.6, label=r"$h_{max}$ (m)")
    return save_figure(fig, path, dpi=120)


def draw_contour(result: Any, path: Path) -> Path:
    """Filled contours with labelled level curves of h_max."""
    import numpy as np

    plt = pyplot()
    h = result.h_max_matrix()
    fig, ax = plt.subplots(figsize=(6.5, 5))
    omega = np.asarray(result.grid.omega_values_rad_s)
    tau = np.asarray(result.grid.tau_values_nm)
    if h.shape[0] > 1 and h.shape[1] > 1:
        filled = ax.contourf(omega, tau, h, levels=12, cmap="viridis")
        lines = ax.contour(omega, tau, h, levels=8, colors="k", linewidths=0.8)
        ax.clabel(lines, fmt="%.2f m", fontsize=8)
        fig.colorbar(filled, ax=ax, label=r"$h_{max}$ (m)")
    else:
        scatter = ax.scatter(*np.meshgrid(omega, tau), c=h, cmap="viridis")
        fig.colorbar(scatter, ax=ax, label=r"$h_{max}$ (m)")
    ax.set_xlabel(r"maximal joint speed $\omega_{max}$ (rad/s)")
    ax.set_ylabel(r"maximal joint torque $\tau_{max}$ (N m)")
    ax.set_title(r"$h_{max}$ level curves")
    return save_figure(fig, path, dpi=120)


# --- main ----------------------------------------------------------------------------------


def build_parser(prog: str) -> argparse.ArgumentParser:
    """Options of ``qddleg design sweep``."""
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="output directory")
    add_sweep_options(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the sweep; argv[0] is the program name."""
    prog, rest = program(argv, "qddleg design sweep")
    args = build_parser(prog).parse_args(rest)

    def body() -> int:
        from qddleg_core.studies.sweep import write_csv, write_json

        out = prepare_out(args.out)
        result = sweep_from_args(args)
        write_csv(result, out / "sweep.csv")
        write_json(result, out / "sweep.json")
        draw_surface(result, out / "h_max_surface.png")
        draw_contour(result, out / "h_max_contour.png")
        h = result.h_max_matrix()
        import numpy as np

        best = float(np.nanmax(h)) if np.isfinite(h).any() else float("nan")
        print(
            f"{prog}: {result.success_count}/{result.grid.size} points converged in "
            f"{result.wall_time_s:.2f} s ({result.mode}, {result.workers} workers); "
            f"h_max up to {best:.3f} m; wrote {out}/sweep.csv, sweep.json, h_max_surface.png, "
            f"h_max_contour.png"
        )
        return 0

    return run_tool(prog, body)


if __name__ == "__main__":
    sys.exit(main())
