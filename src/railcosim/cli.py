"""Command line: ``railcosim run | check | plot | compare | stability | reproduce``.

Exit codes: 0 success, 2 invalid case or arguments (one message per problem, no traceback),
3 numerical divergence (the partial result stays on disk), 130 interrupted.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

from .errors import CaseError, SubsystemDiverged
from .io.case import Case, load_case, resolve_case
from .runs import simulate

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Co-simulation of railway vehicle / track / soil dynamics.")
console = Console(soft_wrap=True)
err_console = Console(stderr=True, soft_wrap=True)

def _load(case: Optional[str], overrides: list[str]) -> Case:
    try:
        return load_case(resolve_case(case), overrides)
    except CaseError as exc:
        for line in exc.errors:
            err_console.print(f"[red]error[/red] {escape(line)}", highlight=False)
        raise typer.Exit(2) from None


def describe(case: Case) -> str:
    v = case.vehicle
    s = case.solver
    what = f"{v.type} at {case.motion.speed:.2f} m/s on {case.track.n_sleepers} sleepers"
    how = s.method
    if s.method == "cosim":
        c = case.cosim
        how += f" ({c.scheme}, split {c.split}, {c.coupling}, H = {c.macro_step:g} s)"
    return f"{what}; {how}; dt = {s.dt:g} s{' adaptive' if s.adaptive else ''}; t_end = {s.t_end:g} s"


@app.command()
def run(
    case: Optional[str] = typer.Argument(None, help="case file (default: the built-in paper case)"),
    out: Path = typer.Option(Path("railcosim_result.nc"), "-o", "--out", help="result file"),
    set_: list[str] = typer.Option([], "--set", help="override a case field: KEY=VALUE"),
    plot: bool = typer.Option(True, help="also write OUT.png"),
):
    """Run a case and write the netCDF result (and a PNG plot)."""
    c = _load(case, set_)
    if out.is_dir() or not out.parent.is_dir():
        err_console.print(f"[red]error[/red] --out: {escape(str(out))} must be a file in an "
                          "existing folder")
        raise typer.Exit(2)
    console.print(f"[bold]railcosim[/bold] {escape(describe(c))}")
    t0 = time.perf_counter()
    with Progress(TextColumn("simulated"), BarColumn(), TextColumn("{task.fields[t]:.4f} s"),
                  TimeRemainingColumn(), console=console, transient=True) as bar:
        task = bar.add_task("run", total=c.solver.t_end, t=0.0)

        def progress(t: float) -> None:
            bar.update(task, completed=t, t=t)

        try:
            simulate(c, out, progress)
        except SubsystemDiverged as exc:
            err_console.print(f"[red]diverged[/red] {escape(str(exc))}; partial result in {out}")
            raise typer.Exit(3) from None
        except KeyboardInterrupt:
            err_console.print(f"interrupted; partial result in {out}")
            raise typer.Exit(130) from None
    wall = time.perf_counter() - t0
    from .io.results import open_result
    with open_result(out) as ds:
        f = ds["contact_force"].values
        msg = ds.attrs.get("status_message", "")
        warning = ds.attrs.get("warning")
    console.print(f"wrote {out} in {wall:.2f} s wall; contact force {f.min() / 1e3:.2f} .. "
                  f"{f.max() / 1e3:.2f} kN; {escape(msg)}", highlight=False)
    if warning:
        err_console.print("warning: " + escape(warning), highlight=False)
    if plot:
        from .io.plots import plot_result
        png = plot_result(out, out.with_suffix(".png"))
        console.print(f"plot {png}")


@app.command()
def check(case: str = typer.Argument(..., help="case file"),
          set_: list[str] = typer.Option([], "--set", help="override: KEY=VALUE")):
    """Validate a case file without running it."""
    c = _load(case, set_)
    soil = ""
    if c.foundation.type == "soil":
        n, gb = c.soil_size()
        soil = f"; soil about {n:,} DOFs, {gb:.1f} GB (estimates)"
    console.print(f"ok: {escape(describe(c))}{soil}", highlight=False)


@app.command()
def plot(result: Path = typer.Argument(..., exists=True, help="result file (.nc)"),
         out: Optional[Path] = typer.Option(None, "-o", "--out", help="PNG (default RESULT.png)")):
    """Plot contact force, wheel motion and rail deflection snapshots to PNG."""
    from .io.plots import plot_result, plot_soil_probes
    _readable(result)
    png = plot_result(result, out or result.with_suffix(".png"))
    console.print(f"plot {png}")
    soil = plot_soil_probes(result, png.with_name(png.stem + "_soil.png"))
    if soil:
        console.print(f"plot {soil}")


def _readable(path: Path) -> None:
    """Exit 2 with a message when ``path`` is no railcosim result file."""
    from .io.results import open_result
    try:
        with open_result(path) as ds:
            ds.attrs["status"]
    except (OSError, ValueError, KeyError) as exc:
        err_console.print(f"[red]error[/red] {escape(str(path))}: not a railcosim result file "
                          f"({escape(type(exc).__name__)})")
        raise typer.Exit(2) from None


@app.command()
def compare(reference: Path = typer.Argument(..., exists=True, help="reference result (A)"),
            other: Path = typer.Argument(..., exists=True, help="result to judge (B)"),
            plot: Optional[Path] = typer.Option(None, "--plot", help="write an error plot PNG")):
    """Error metrics of B against A (rail deflection, sleepers, contact force)."""
    from .io.compare import compare_results, format_comparison, plot_comparison
    from .io.results import open_result
    for p in (reference, other):
        _readable(p)
        with open_result(p) as ds:
            status, until = ds.attrs.get("status", "?"), ds.attrs.get("completed_until")
        note = "" if status == "completed" else "  (partial: compared up to there)"
        console.print(escape(f"{p}: status {status}, completed until {until} s{note}"),
                      highlight=False)
    console.print(escape(format_comparison(compare_results(reference, other))), highlight=False)
    if plot:
        console.print(f"plot {plot_comparison(reference, other, plot)}")


@app.command()
def stability(
    case: Optional[str] = typer.Argument(None, help="case file (default: the built-in paper case)"),
    H: str = typer.Option("1e-6:1e-3:30", "--H", help="macro steps: LO:HI:N (log) or a list"),
    out: Path = typer.Option(Path("stability.nc"), "-o", "--out", help="netCDF (+ .png)"),
    set_: list[str] = typer.Option([], "--set", help="override a case field: KEY=VALUE"),
    positions: int = typer.Option(4, min=1, max=64, help="contact positions over a sleeper bay"),
    extrapolation: str = typer.Option("", help="orders to map, e.g. 0,1,2 (default: the case's)"),
    jobs: int = typer.Option(1, min=1, max=64, help="processes sharing the configurations"),
):
    """Spectral radius of the one-macro-step map over H for the paper's eight configurations."""
    from .runs.stability import parse_sweep, stability_map, summary, write_map
    c = _load(case, set_)
    try:
        Hs = parse_sweep(H)
        orders = [int(p) for p in extrapolation.split(",")] if extrapolation else None
        if orders and not set(orders) <= {0, 1, 2}:
            raise ValueError(f"--extrapolation: {extrapolation!r}; orders among 0, 1, 2")
    except ValueError as exc:
        err_console.print(f"[red]error[/red] {escape(str(exc))}")
        raise typer.Exit(2) from None
    if c.foundation.type != "rigid":
        err_console.print("[red]error[/red] foundation.type: the stability map needs the rigid "
                          "foundation ('rigid')")
        raise typer.Exit(2)
    result = stability_map(c, Hs, positions, orders, log=console.print, jobs=jobs)
    for line in summary(result):
        console.print(escape(line), highlight=False)
    nc, png = write_map(result, out)
    console.print(f"wrote {nc} and {png} in {result.wall:.1f} s wall")


@app.command()
def reproduce(figure: str = typer.Argument(..., help="fig8 | fig9 | fig10 | fig11 | ..."),
              out: Path = typer.Option(Path("reproduce"), "--out", help="output folder"),
              quick: bool = typer.Option(False, "--quick", help="coarser, faster version"),
              fine: bool = typer.Option(False, "--fine", help="soil figures: the paper's size")):
    """Regenerate a figure of the paper (PNG + the netCDF data behind it)."""
    from .reproduce import FIGURES, reproduce_figure
    if figure not in FIGURES:
        err_console.print(f"[red]error[/red] figure: unknown {figure!r}; one of {sorted(FIGURES)}")
        raise typer.Exit(2)
    for line in reproduce_figure(figure, out, quick=quick, log=console.print, fine=fine):
        console.print(line, highlight=False)


if __name__ == "__main__":  # pragma: no cover
    app()
