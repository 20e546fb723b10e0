"""Command line: ``railcosim run | check | plot | compare | stability | reproduce | cases | new |
serve | keygen | fmu``.

Exit codes: 0 success, 2 invalid case, arguments or output path (one message per problem, no
traceback, nothing computed), 3 numerical divergence, 4 an I/O error while writing (e.g. disk
full), 5 a remote side or worker process failed or fell silent (the message names the side,
the address and the simulated time; status ``failed``), 130 interrupted (Ctrl-C, SIGTERM,
SIGHUP).  A run that stops early keeps the rows
computed, with its status (``diverged``, ``failed``, ``interrupted``) in the file.

Output files are never overwritten without ``--overwrite``; a result must end in ``.nc``, a
plot in ``.png``, and no output may be an input.  Every output path is checked before any
computation.  Files are written under a temporary name ``STEM.partial-PID.SUFFIX`` in the
target folder and renamed into place at the end; a run that does not complete is renamed too
if the target does not exist, otherwise the existing file is kept and the partial result stays
under its temporary name (the message names it).
"""
from __future__ import annotations

import contextlib
import time
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

from . import __version__
from .errors import CaseError, SubsystemDiverged
from .io.case import Case, load_case, resolve_case, shipped_cases
from .io.progress import ProgressReport
from .io.results import RESULT_SUFFIX, OutputError, check_folder, check_output, written
from .reproduce import FIGURES
from .runs import check_outputs, check_runnable, simulate
from .runs.interrupt import Terminated, terminate_as_interrupt
from .transport.client import TransportError

EXIT_TRANSPORT = 5  # a remote side or worker process failed or fell silent

app = typer.Typer(add_completion=False, no_args_is_help=True, rich_markup_mode=None,
                  help="Co-simulation of railway vehicle / track / soil dynamics.")
console = Console(soft_wrap=True, markup=False, highlight=False)  # plain text: paths, [..]
err_console = Console(stderr=True, soft_wrap=True)
OVERWRITE = typer.Option(False, "--overwrite", help="replace existing output files")
SET = typer.Option([], "--set", metavar="KEY=VALUE", help="override a case field (repeatable)")
EXIT_IO = 4


def _fail(message: str | list[str], code: int = 2):
    """Print ``message`` (one line, or one line per item) as an error and exit ``code``."""
    for line in [message] if isinstance(message, str) else message:
        err_console.print(f"[red]error[/red] {escape(line)}", highlight=False)
    raise typer.Exit(code)


def _load(case: Optional[str], overrides: list[str]) -> Case:
    try:
        c = load_case(resolve_case(case), overrides)
        check_runnable(c)
        return c
    except CaseError as exc:
        _fail(exc.errors)


def _output(path: Path, suffix: str, overwrite: bool, protect=()) -> Path:
    """``path`` checked by :func:`check_output`, else exit 2 with its message."""
    try:
        return check_output(path, suffix, overwrite, protect)
    except OutputError as exc:
        _fail(str(exc))


def _where(exc: BaseException) -> str:
    path = getattr(exc, "result_path", None)
    return f"partial result in {path}" if path else "no result written"


def describe(case: Case) -> str:
    v = case.vehicle
    s = case.solver
    what = f"{v.type} at {case.motion.speed:.2f} m/s on {case.track.n_sleepers} sleepers"
    how = s.method
    if s.method == "cosim":
        c = case.cosim
        H = (f"adaptive H in [{c.H_min:g}, {c.H_max:g}] s" if c.adaptive
             else f"H = {c.macro_step:g} s")
        how += f" ({c.scheme}, split {c.split}, {c.coupling}, {H})"
    adaptive = " adaptive" if s.adaptive else ""
    return f"{what}; {how}; {_micro_steps(case)}{adaptive}; t_end = {s.t_end:g} s"


def _micro_steps(case: Case) -> str:
    """``dt = ...``: the micro-steps the subsystems use (a side's ``dt_max`` overrides
    ``solver.dt``: said, so that a ``--set solver.dt`` without effect is seen)."""
    s, c = case.solver, case.cosim
    if s.method != "cosim":
        return f"dt = {s.dt:g} s"
    up, low = (sub.dt_max or s.dt for sub in (c.upper, c.lower))
    text = f"dt = {up:g} s" if up == low else f"dt = upper {up:g} s, lower {low:g} s"
    if c.upper.dt_max and c.lower.dt_max and s.dt not in (up, low):
        text += f" (cosim.upper/lower.dt_max; solver.dt = {s.dt:g} s unused)"
    return text


@app.command()
def run(
    case: Optional[str] = typer.Argument(None, help="case file (default: the built-in paper case)"),
    out: Optional[Path] = typer.Option(None, "-o", "--out", metavar="FILE.nc",
                                       help="result file [default: railcosim_result.nc]"),
    set_: list[str] = SET,
    plot: bool = typer.Option(True, help="also write OUT.png"),
    overwrite: bool = OVERWRITE,
    processes: bool = typer.Option(False, "--processes", help="both sides in local worker "
                                   "processes (= --set cosim.processes=true)"),
    resume: Optional[Path] = typer.Option(
        None, "--resume", metavar="RESULT.nc", help="continue the interrupted or failed "
        "co-simulation RESULT.nc from its last checkpoint (into RESULT.nc unless -o)"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="print only errors and warnings"),
):
    """Run a case and write the netCDF result (and a PNG plot)."""
    state = None
    if resume is not None:
        c, state = _resumed(resume, case, set_)
        if out is None:  # the interrupted run's own target (a killed run's partial file: its
            out = resume.parent / (state.target or resume.name)  # target, not the partial)
        overwrite = overwrite or out.resolve() == resume.resolve()
    else:
        c = _load(case, set_ + (["cosim.processes=true"] if processes else []))
    out = out or Path("railcosim_result.nc")
    case_file = resolve_case(case) if case is not None else None
    try:
        check_outputs(c, out, overwrite, (case_file,), png=plot, resumed=resume is not None)
    except OutputError as exc:
        _fail(str(exc))
    say = _say(quiet)
    say(f"railcosim {describe(c)}")
    t0 = time.perf_counter()
    bar = (Progress(TextColumn("simulated"), BarColumn(), TextColumn("{task.fields[t]:.4f} s"),
                    TimeRemainingColumn(), console=console, transient=True)
           if console.is_terminal and not quiet else None)
    with bar or contextlib.nullcontext(), terminate_as_interrupt():
        progress = None if quiet else ProgressReport(
            lambda line: say(line), c.solver.t_end,
            _bar_updater(bar, c.solver.t_end) if bar else None)
        try:
            _case_warnings(c)
            if state is None:
                _stability_warning(c, progress)
            result = simulate(c, out, progress, overwrite, state)
        except SubsystemDiverged as exc:
            err_console.print(f"[red]diverged[/red] {escape(str(exc))}; {escape(_where(exc))}")
            raise typer.Exit(3) from None
        except TransportError as exc:
            # a server of another case or side, of another protocol version, or refusing the
            # credentials: a configuration error (2), found at the handshake; else a link fault
            setup = getattr(exc, "code", None) in ("case", "version", "auth")
            err_console.print(f"[red]{'error' if setup else 'failed'}[/red] {escape(str(exc))}; "
                              f"{escape(_where(exc))}", highlight=False)
            raise typer.Exit(2 if setup else EXIT_TRANSPORT) from None
        except KeyboardInterrupt as exc:
            _interrupted(exc, _where(exc))
        except OutputError as exc:
            _fail(str(exc))
        except OSError as exc:  # disk full, I/O error: the writer set status "failed"
            _fail(f"writing the result failed: {exc}; {_where(exc)}", EXIT_IO)
    wall = time.perf_counter() - t0
    if resume is not None and ".partial-" in resume.name and result.resolve() != resume.resolve():
        resume.unlink(missing_ok=True)  # a killed run's partial file: its rows are in result
        console.print(f"removed {resume} (resumed into {result})")
    from .io.results import result_summary
    f, attrs = result_summary(result)  # f None: a foreign FMU
    msg, warning = attrs.get("status_message", ""), attrs.get("warning")
    if warning and msg.endswith(warning):  # the file's message ends with it: printed below
        msg = msg[:-len(warning)].rstrip("; ")
    moved = "" if result == out else f" (not {out}: it appeared during the run)"
    force = ("" if f is None else
             f"contact force {f.min() / 1e3:.2f} .. {f.max() / 1e3:.2f} kN; ")
    say(f"wrote {result}{moved} in {wall:.2f} s wall; {force}{msg}")
    _warn(warning)
    if plot:
        from .io.plots import plot_result
        say(f"plot {_plot(plot_result, result, out.with_suffix('.png'), overwrite)}")


def _warn(*notes: str | None) -> None:
    """One ``warning:`` line per note (None: none)."""
    for note in notes:
        if note:
            err_console.print("warning: " + escape(note), highlight=False)


def _case_warnings(c: Case) -> None:
    """``output.dt`` caps the adaptive macro step below ``cosim.H_max``; fields set that the
    run does not use."""
    _warn(c.adaptive_note(), c.unused_note())


def _stability_warning(c: Case, progress) -> None:
    """One line before stepping when the stability map calls the run's configuration
    unstable (:func:`railcosim.runs.stability.run_warning`), its stage announced."""
    from .io.soil_cache import reporting
    from .runs.stability import run_checked, run_warning
    if not run_checked(c):
        return
    if progress:
        progress.stage(f"stability check at H = {c.cosim.macro_step:g} s "
                       "(cosim.check_stability = false skips it)")
    with reporting(progress.stage if progress else lambda line: None):  # it builds the soil
        _warn(run_warning(c))


def _say(quiet: bool):
    """``console.print``, or nothing with ``--quiet`` (errors and warnings go to stderr)."""
    return (lambda *args, **kwargs: None) if quiet else console.print


def _bar_updater(bar: Progress, t_end: float):
    task = bar.add_task("run", total=t_end, t=0.0)
    return lambda t: bar.update(task, completed=t, t=t)


def _resumed(result: Path, case: Optional[str], overrides: list[str]):
    """The case and checkpoint of ``--resume RESULT``; exit 2 with one line on a problem."""
    from .runs.resume import load_resume
    if case is not None or overrides:
        _fail("--resume: give no case file and no --set (the case is the result's)")
    try:
        return load_resume(result)
    except CaseError as exc:
        _fail(exc.errors)


def _plot(fn, *args):
    """``fn(*args)`` (a plot writer); an output or I/O error exits 2 / 4 with one line."""
    try:
        return fn(*args)
    except OutputError as exc:
        _fail(str(exc))
    except OSError as exc:
        _fail(f"writing the plot failed: {exc}", EXIT_IO)


@app.command()
def check(case: Optional[str] = typer.Argument(None, help="case file or shipped case name "
                                                "(default: the built-in paper case)"),
          set_: list[str] = SET):
    """Validate a case file without running it."""
    c = _load(case, set_)
    soil = ""
    if c.foundation.type == "soil":
        n, gb = c.soil_size()
        soil = f"; soil about {n:,} DOFs, {gb:.1f} GB (estimates)"
    console.print(f"ok: {describe(c)}{soil}")
    _case_warnings(c)


@app.command()
def plot(result: Path = typer.Argument(..., exists=True, help="result file (.nc)"),
         out: Optional[Path] = typer.Option(None, "-o", "--out",
                                            help="PNG, or a folder (default RESULT.png)"),
         overwrite: bool = OVERWRITE):
    """Plot contact force, wheel motion and rail deflection snapshots to PNG."""
    from .io.plots import plot_result, plot_soil_probes
    from .io.results import open_result
    _readable(result)
    png = out or result.with_suffix(".png")
    if png.is_dir():
        png = png / result.with_suffix(".png").name
    png = _output(png, ".png", overwrite, protect=(result,))
    with open_result(result) as ds:
        soil = png.with_name(png.stem + "_soil.png") if "soil_displacement" in ds else None
    if soil:
        _output(soil, ".png", overwrite, protect=(result,))
    console.print(f"plot {_plot(plot_result, result, png, overwrite)}")
    if soil:
        console.print(f"plot {_plot(plot_soil_probes, result, soil, overwrite)}")


def _readable(path: Path) -> None:
    """Exit 2 with a message when ``path`` is no railcosim result file."""
    from .io.results import open_result
    try:
        with open_result(path) as ds:
            ds.attrs["status"]
            if "time" not in ds.variables:
                raise KeyError("no time coordinate")
    except (OSError, ValueError, KeyError, RuntimeError) as exc:
        why = exc.args[0] if isinstance(exc, KeyError) and exc.args else type(exc).__name__
        _fail(f"{path}: not a railcosim result file ({why})")


def _show(value) -> str:
    return "(none)" if value is None else str(value)


@app.command()
def compare(reference: Path = typer.Argument(..., exists=True, help="reference result (A)"),
            other: Path = typer.Argument(..., exists=True, help="result to judge (B)"),
            plot: Optional[Path] = typer.Option(None, "--plot", help="write an error plot PNG"),
            force: bool = typer.Option(False, "--force",
                                       help="compare results of different geometry or speed"),
            overwrite: bool = OVERWRITE):
    """Error metrics of B against A (rail deflection, sleepers, contact force)."""
    from .io.compare import (
        case_differences,
        compare_results,
        format_comparison,
        incomparable,
        plot_comparison,
    )
    from .io.results import opened_result
    for p in (reference, other):
        _readable(p)
    if plot:
        _output(plot, ".png", overwrite, protect=(reference, other))
    with opened_result(reference) as a, opened_result(other) as b:  # each opened once
        diffs = case_differences(a, b)
        if diffs:
            console.print("case fields that differ (A vs B): " + "; ".join(
                f"{k} {_show(x)} vs {_show(y)}" for k, x, y in diffs))
        bad = incomparable(diffs)
        if bad and not force:
            _fail(f"the results differ in {', '.join(bad)}: not comparable point by point; "
                  "--force to compare anyway")
        for p, ds in ((reference, a), (other, b)):
            status, until = ds.attrs.get("status", "?"), ds.attrs.get("completed_until")
            note = "" if status == "completed" else "  (partial: compared up to there)"
            console.print(f"{p}: status {status}, completed until {until} s{note}")
        metrics = compare_results(a, b)
        metrics.update(reference=str(reference), candidate=str(other))  # as given, not titles
        console.print(format_comparison(metrics))
        if plot:
            png = _plot(plot_comparison, a, b, plot, ("A (reference)", "B"), overwrite)
            console.print(f"plot {png}")


def _sweep(option: str, text: str, kind, allowed, what: str) -> list | None:
    """A comma list of ``kind`` values, each ``allowed`` (None: empty ``text``)."""
    if not text:
        return None
    try:
        values = [kind(v.strip()) for v in text.split(",")]
    except ValueError:
        values = []
    if not values or not all(allowed(v) for v in values):
        raise ValueError(f"{option}: {text!r}; a comma list of {what}")
    return values


@app.command()
def stability(
    case: Optional[str] = typer.Argument(None, help="case file (default: the built-in paper case)"),
    H: str = typer.Option("1e-6:1e-3:30", "--H", help="macro steps: LO:HI:N (log) or a list"),
    out: Path = typer.Option(Path("stability.nc"), "-o", "--out", help="netCDF (+ .png)"),
    set_: list[str] = SET,
    positions: int = typer.Option(4, help="contact positions over a sleeper bay, 1 to 64 "
                                  "(fewer than 4 can miss an instability: with 1 the split in "
                                  "three is called stable at 2e-4 s, where it is not)"),
    extrapolation: str = typer.Option("", help="orders to map, e.g. 0,1,2 (default: the case's)"),
    feedthrough: str = typer.Option("", help="feed-throughs to map: held,exchange (default: "
                                    "the case's)"),
    iterations: str = typer.Option("", help="passes per macro step to map, e.g. 1,20 (1: "
                                   "explicit; default: the case's cosim.iterations.max; above "
                                   "1 slow: minutes per R/S configuration and H)"),
    jobs: int = typer.Option(1, help="processes sharing the configurations, 1 to 64"),
    overwrite: bool = OVERWRITE,
):
    """Spectral radius of the one-macro-step map over H for the paper's eight configurations
    (over the soil: the sleeper/soil split, Jacobi and Gauss-Seidel; a case split in three:
    its Jacobi and Gauss-Seidel)."""
    from .runs.stability import parse_sweep, stability_map, summary, write_map
    c = _load(case, set_)
    _output(out, RESULT_SUFFIX, overwrite)
    _output(out.with_suffix(".png"), ".png", overwrite)
    try:
        Hs = parse_sweep(H)
        orders = _sweep("--extrapolation", extrapolation, int, lambda p: p in (0, 1, 2),
                        "orders among 0, 1, 2")
        feeds = _sweep("--feedthrough", feedthrough, str, lambda f: f in ("held", "exchange"),
                       "held, exchange")
        passes = _sweep("--iterations", iterations, int, lambda n: 1 <= n <= 1000,
                        "integers in [1, 1000]")
        for name, value in (("--positions", positions), ("--jobs", jobs)):
            if not 1 <= value <= 64:
                raise ValueError(f"{name}: {value}; allowed 1 <= {name} <= 64")
    except ValueError as exc:
        _fail(str(exc))
    with _interruptible("{summary}", "no map written"):
        try:
            result = stability_map(c, Hs, positions, orders, log=console.print, jobs=jobs,
                                   feedthroughs=feeds, iterations=passes)
        except KeyboardInterrupt as exc:
            exc.summary = _partial_map(getattr(exc, "partial", None), out)
            raise
        for line in summary(result):
            console.print(line)
        nc, png = _plot(write_map, result, out)
    console.print(f"wrote {nc} and {png} in {result.wall:.1f} s wall")


def _partial_map(result, out: Path) -> str:
    """Write the configurations an interrupted map finished (``result``, status
    ``interrupted``) to ``out``; what was written, for the one line."""
    from .runs.stability import write_map
    if result is None or not result.mapped.any():
        return "no configuration mapped; no map written"
    nc, _ = _plot(write_map, result, out)
    return (f"partial map ({int(result.mapped.sum())} of {len(result.labels)} configurations) "
            f"in {nc}")


@app.command()
def reproduce(figure: str = typer.Argument(..., metavar="FIGURE",
                                            help=" | ".join(FIGURES)),
              out: Path = typer.Option(Path("reproduce"), "--out", metavar="FOLDER",
                                       help="output folder"),
              quick: bool = typer.Option(False, "--quick", help="coarser, faster version"),
              fine: bool = typer.Option(False, "--fine", help="soil figures: the paper's size")):
    """Regenerate a figure of the paper (PNG + the netCDF data behind it)."""
    from .reproduce import reproduce_figure
    if figure not in FIGURES:
        _fail(f"figure: unknown {figure!r}; one of {' | '.join(FIGURES)}")
    if quick and fine:
        _fail("--quick and --fine exclude each other (coarser vs the paper's soil size); "
              "give one")
    if out.exists() and not out.is_dir():
        _fail(f"--out: {out} is a file, not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        check_folder(out)
    except OutputError as exc:
        _fail(str(exc))
    except OSError as exc:
        _fail(f"--out: cannot create {out} ({exc.strerror or exc})")
    with _interruptible(f"{figure}: " + "{summary}",
                        f"the complete runs in {out} are reused by the next reproduce into it"):
        for line in reproduce_figure(figure, out, quick=quick, log=console.print, fine=fine):
            console.print(line)


@contextlib.contextmanager
def _interruptible(said: str, otherwise: str):
    """Ctrl-C, SIGTERM or SIGHUP in the block: one line ``interrupted (SIGNAL); said`` (its
    ``{summary}``: the exception's, else ``otherwise``), exit 130 as ``run``."""
    with terminate_as_interrupt():
        try:
            yield
        except KeyboardInterrupt as exc:
            _interrupted(exc, said.format(summary=getattr(exc, "summary", otherwise)))


def _interrupted(exc: KeyboardInterrupt, text: str):
    """The one line of an interrupted command, ``interrupted (SIGNAL); text``; exit 130."""
    what = f" ({exc})" if isinstance(exc, Terminated) else ""
    err_console.print(f"interrupted{what}; {escape(text)}", highlight=False)
    raise typer.Exit(130) from None


def _version(value: bool) -> None:
    if value:
        console.print(f"railcosim {__version__}")
        raise typer.Exit()


@app.callback()
def main(version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                      help="print the version and exit")):
    """Co-simulation of railway vehicle / track / soil dynamics."""


@app.command()
def cases():
    """List the shipped cases (name and title), to run by name or copy with ``new``."""
    for name, title in shipped_cases():
        console.print(f"{name:40s} {title}")


@app.command()
def new(file: Path = typer.Argument(..., metavar="FILE.toml", help="case file to write"),
        from_: str = typer.Option(..., "--from", metavar="CASE",
                                  help="shipped case to start from (see 'railcosim cases')"),
        overwrite: bool = OVERWRITE):
    """Write a new case file FILE.toml, a copy of a shipped case to edit."""
    source = resolve_case(from_)
    if not source.is_file():
        _fail(f"--from: no shipped case {from_!r}; 'railcosim cases' lists them")
    target = _output(file, ".toml", overwrite, protect=(source,))
    with written(target, overwrite) as tmp:
        tmp.write_text(source.read_text())
    console.print(f"wrote {target} (from {from_}); run it with: railcosim run {target}",
                  highlight=False)


@app.command()
def serve(case: str = typer.Argument(..., help="case file (the master's case)"),
          side: str = typer.Option(..., "--side", help="upper | lower"),
          bind: str = typer.Option("tcp://127.0.0.1:5555", "--bind",
                                   help="tcp://IP:PORT or ipc://PATH"),
          set_: list[str] = SET,
          out: Optional[Path] = typer.Option(None, "-o", "--out", help="where the side's own "
                                             "output (soil VTU snapshots) goes"),
          allow_remote: bool = typer.Option(False, "--allow-remote",
                                            help="allow a non-loopback --bind (needs auth)"),
          server_key: Optional[Path] = typer.Option(None, help="CURVE: this server's .key_secret"),
          client_keys: Optional[Path] = typer.Option(None, help="CURVE: folder of the accepted "
                                                     "clients' .key files")):
    """Serve one side of a case's split to a master (one run; token: RAILCOSIM_TOKEN)."""
    from .runs.connect import serve_side, server_auth
    c = _load(case, set_)
    try:
        why = serve_side(c, side, bind, out=out, auth=server_auth(server_key, client_keys),
                         allow_remote=allow_remote, ready=lambda a: console.print(
                             f"serving side {side} at {a}", highlight=False))
    except ValueError as exc:
        err_console.print(f"[red]error[/red] {escape(str(exc))}", highlight=False)
        raise typer.Exit(2) from None
    except KeyboardInterrupt:
        err_console.print("interrupted")
        raise typer.Exit(130) from None
    if why == "terminated":
        console.print(f"served side {side}: the master ended the session")
        return
    lost = {"timeout": f"its master was silent for cosim.timeout = {c.cosim.timeout:g} s",
            "parent": "the process that started it exited"}[why]
    _fail(f"side {side} at {bind}: {lost}; stopped serving", EXIT_TRANSPORT)


@app.command()
def keygen(folder: Path = typer.Argument(..., help="folder for the key files"),
           name: str = typer.Option("server", help="key name: NAME.key, NAME.key_secret")):
    """Write a CURVE key pair (public NAME.key, secret NAME.key_secret) for serve / run."""
    from .transport.security import keygen as make_keys
    try:
        public, secret = make_keys(folder, name)
    except (ValueError, OSError) as exc:
        _fail(str(exc))
    console.print(f"wrote {public} (public) and {secret} (secret)")


@app.command()
def fmu(case: str = typer.Argument(..., help="case file"),
        side: str = typer.Option(..., "--side", help="upper | lower side of the case's split"),
        out: Path = typer.Option(..., "-o", "--out", help="FMU file to write"),
        set_: list[str] = SET,
        overwrite: bool = typer.Option(False, "--overwrite", help="replace an existing OUT"),
        fmi: int = typer.Option(2, "--fmi", help="FMI version: 2 (pythonfmu) or 3 (pythonfmu3)")):
    """Write an FMI co-simulation FMU of one side of a case's split (pythonfmu; it runs in a
    Python with railcosim installed)."""
    from .cosim.split import THREE
    from .runs.sides import SIDES, THREE_SIDES, build_side, in_process, static_inputs
    from .transport.fmu_export import export_fmu
    c = _load(case, set_)
    problem = (f"--side: unknown {side!r}; one of {', '.join(SIDES)}" if side not in SIDES else
               f"--fmi: {fmi}; allowed: 2 or 3" if fmi not in (2, 3) else
               THREE_SIDES if c.cosim.split == THREE else None)
    if problem:
        _fail(problem)
    try:
        check_output(out, out.suffix.lower() or ".fmu", overwrite, (resolve_case(case),))
    except OutputError as exc:
        _fail(f"--out: {exc}")
    own = in_process(c)
    sub = build_side(own, side)
    export_fmu(own.model_dump(mode="json"), side, sub, out, overwrite=overwrite,
               start=static_inputs(own), fmi=fmi)
    console.print(f"wrote {out}: FMI {fmi}.0 co-simulation FMU of the {side} side; inputs "
                         f"{dict(sub.inputs)}, outputs {dict(sub.outputs)}")


if __name__ == "__main__":  # pragma: no cover
    app()
