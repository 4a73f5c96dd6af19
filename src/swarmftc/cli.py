"""Command line: ``swarmftc run | check``.

Errors in the user's input exit with status 2 and one line naming the file, the key, the
value and what would be valid; no traceback.
"""

from __future__ import annotations

import json
import sys
from enum import Enum
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from .errors import SwarmFTCError
from .extras import require
from .outputs import writable_dir, writable_file

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Decentralized fault-tolerant control of multi-robot teams.")
out_console = Console()
err_console = Console(stderr=True)
FIGURES_HELP = ("Write Figures 1-3 (and Fig. 4, the sequential test's statistic, with fdi.test "
                "cusum or glr).")

ScenarioArg = Annotated[Path, typer.Argument(help="Scenario TOML file.")]


def _fail(exc: Exception) -> None:
    """One line saying why, then exit 2 (bad input) or the error's own ``exit_code``
    (:class:`~swarmftc.errors.GaveUp`: 4)."""
    err_console.print("[bold red]error:[/] ", markup=True, end="")
    err_console.print(str(exc), markup=False, highlight=False, soft_wrap=True)
    raise typer.Exit(code=getattr(exc, "exit_code", 2))


@app.command()
def run(
    scenario: ScenarioArg,
    out: Annotated[Path, typer.Option(help="Output directory.")] = Path("out/run"),
    backend: Annotated[str, typer.Option(help="vectorized | nodes")] = "vectorized",
    thresholds: Annotated[Optional[str], typer.Option(  # noqa: UP045 - typer needs Optional
        help="Override fdi.thresholds: statistical | paper | constant")] = None,
    figures: Annotated[bool, typer.Option(help=FIGURES_HELP)] = True,
    animate: AnimateOpt = False,
    physics_view: PhysicsViewOpt = False,
    mcap: McapOpt = False,
    quiet: Annotated[bool, typer.Option(help="No progress bar or table.")] = False,
) -> None:
    """Simulate a scenario; write summary.json, timeseries.nc and the paper's figures."""
    from .scenario import load_scenario
    from .simulate import simulate

    try:
        if animate:
            require("video", "swarmftc run --animate")
        if mcap:
            require("mcap", "swarmftc run --mcap")
        sc = load_scenario(scenario)
        _check_physics_view(physics_view, animate, sc)
        writable_dir(out)
        if thresholds is not None:
            sc = sc.replace(fdi={"thresholds": thresholds})
        with Progress(TextColumn("[bold]{task.description}"), BarColumn(),
                      TextColumn("{task.percentage:>5.1f}%"), TimeRemainingColumn(),
                      console=err_console, disable=quiet, transient=True) as bar:
            task = bar.add_task(f"simulating {sc.name}", total=sc.n_steps + 1)
            result = simulate(sc, backend=backend,
                              progress=lambda done, total: bar.update(task, completed=done))
        summary = _write_outputs(result, out, figures, animate, quiet, mcap, physics_view)
    except SwarmFTCError as exc:
        _fail(exc)
    if not quiet:
        _print_summary(summary, out)


def _check_physics_view(physics_view: bool, animate: bool, sc) -> None:
    """--physics-view draws --animate's frames from the MuJoCo engine."""
    from .errors import ScenarioError

    if physics_view and not animate:
        raise ScenarioError("<command line>", "--physics-view", True, "with --animate",
                            "it draws the animation's frames")
    if physics_view and sc.robot.plant != "mujoco":
        raise ScenarioError("<command line>", "--physics-view", True,
                            "a scenario with robot.plant = 'mujoco'",
                            f"{sc.source} has robot.plant = '{sc.robot.plant}'")


AnimateOpt = Annotated[bool, typer.Option(
    help="Write animation.mp4: the team moving, its faults, isolations and exclusions "
         "(at most 60 s of video; the 'video' extra).")]


PhysicsViewOpt = Annotated[bool, typer.Option(
    help="With --animate on a MuJoCo scenario: the engine's picture in place of the plane "
         "(offscreen EGL; about 0.15 s a frame here).")]
McapOpt = Annotated[bool, typer.Option(
    help="Write run.mcap: ROS 2 topics (poses, scene, residuals, diagnostics, /rosout) "
         "for Foxglove and ros2 bag (the 'mcap' extra).")]


def _write_outputs(result, out: Path, figures: bool, animate: bool = False,
                   quiet: bool = False, mcap: bool = False,
                   physics_view: bool = False) -> dict:
    """:func:`~swarmftc.outputs.write_outputs` with a progress bar while animating."""
    from .outputs import write_outputs

    with Progress(TextColumn("[bold]{task.description}"), BarColumn(),
                  TextColumn("{task.percentage:>5.1f}%"), TimeRemainingColumn(),
                  console=err_console, disable=quiet or not animate, transient=True) as bar:
        task = bar.add_task("animating", total=None)
        return write_outputs(result, out, figures, animate,
                             progress=lambda done, total: bar.update(task, completed=done,
                                                                     total=total),
                             mcap=mcap, physics_view=physics_view)


def _print_summary(summary: dict, out: Path) -> None:
    table = Table(title=f"{summary['scenario']}: FDI events", show_lines=False)
    for col in ("event", "observer", "robot", "time (s)"):
        table.add_column(col)
    for d in summary["detections"]:
        table.add_row("isolation", str(d["observer"]), str(d["robot"]), f"{d['time']:.2f}")
    for d in summary["false_alarms"][:20]:
        table.add_row("[red]false alarm[/]", str(d["observer"]), str(d["robot"]),
                      f"{d['time']:.2f}")
    if len(summary["false_alarms"]) > 20:
        table.add_row("...", "", "", f"{len(summary['false_alarms'])} false alarms in all")
    for e in summary["exclusions"]:
        table.add_row("[bold]exclusion[/]", "team", str(e["robot"]), f"{e['time']:.2f}")
    out_console.print(table)
    f = summary["final"]
    delay = summary["max_detection_delay"]
    out_console.print(
        f"Delta_d_max used {delay['used']:.3g} s ({delay['source']}), measured "
        f"{'-' if delay['measured'] is None else format(delay['measured'], '.3g')} s.  "
        f"Final team {f['team']}: centroid error {f['centroid_error']:.4f} m, formation error "
        f"{f['formation_error']:.4f} m, estimation error {f['estimation_error']:.4f} m.")
    for line in _robot_lines(summary):
        out_console.print(line)
    extra = "".join(f", {name}" for name in ("animation.mp4", "run.mcap")
                    if (out / name).exists())
    out_console.print(f"Wrote {out}/summary.json, timeseries.nc, figures{extra}.")


def _robot_lines(summary: dict) -> list[str]:
    """What a run on wheeled robots or with ``[safety]`` adds to the printed summary."""
    lines = []
    robot, safety = summary.get("robot"), summary.get("safety")
    if robot and robot.get("clipped_periods") is not None:
        lines.append(f"Robots: {robot['model']} ({robot['plant']}); periods with a wheel "
                     f"clipped: {robot['clipped_periods']}.")
    if safety and safety["closest_any"] is not None:
        at = safety["closest_any_at"]
        hits = safety["collisions"]
        lines.append(
            f"Safety: closest approach {safety['closest_any']:.4f} m (robots "
            f"{at['robots'][0]} and {at['robots'][1]} at {at['time']:.2f} s) against "
            f"min_distance {safety['min_distance']} m; "
            + (f"{len(hits)} interval(s) closer, the first from {hits[0]['start']:.2f} s"
               if hits else "never closer") + ".")
    return lines


@app.command()
def sweep(
    sweep_file: Annotated[Path, typer.Argument(help="Sweep TOML file.")],
    out: Annotated[Path, typer.Option(help="Output directory.")] = Path("out/sweep"),
    workers: Annotated[int, typer.Option(help="Worker processes (1: in this process).")] = 2,
    resume: Annotated[bool, typer.Option(help="Continue a sweep in --out.")] = False,
    scheduler: Annotated[Optional[str], typer.Option(  # noqa: UP045 - typer needs Optional
        help="Dask scheduler address (tcp://host:port): run on that cluster.")] = None,
    quiet: Annotated[bool, typer.Option(help="No progress bar or table.")] = False,
) -> None:
    """Monte Carlo sweep: trials.parquet, summary.json and figures in --out."""
    from .sweep import load_sweep, run_sweep

    try:
        spec = load_sweep(sweep_file)
        with Progress(TextColumn("[bold]{task.description}"), BarColumn(),
                      TextColumn("{task.completed}/{task.total} units"), TimeRemainingColumn(),
                      console=err_console, disable=quiet, transient=True) as bar:
            task = bar.add_task("sweeping", total=None)
            summary = run_sweep(spec, out, workers=workers, resume=resume,
                                scheduler=scheduler,
                                progress=lambda d, t: bar.update(task, completed=d, total=t))
    except SwarmFTCError as exc:
        _fail(exc)
    except KeyboardInterrupt:
        kept = len(list((out / "parts").glob("point*.parquet")))
        err_console.print(f"interrupted: {kept} finished units are kept in {out}/parts; "
                          f"`swarmftc sweep {sweep_file} --out {out} --resume` continues",
                          markup=False, highlight=False, soft_wrap=True)
        raise typer.Exit(code=130) from None
    if quiet:
        return
    table = Table(title=f"sweep {sweep_file.name}")
    for col in ("point", "overrides", "trials", "P(detect)", "delay max p95 (s)",
                "false alarms/robot-h"):
        table.add_column(col)
    for p in summary["points"]:
        fa = p["false_alarms"]["per_robot_hour"]
        table.add_row(str(p["point"]), json.dumps(p["overrides"]), str(p["trials"]),
                      _fmt(p["detection_probability"]), _fmt(p["delay_max"]["p95"]),
                      _fmt(fa))
    out_console.print(table)
    out_console.print(f"Wrote {out}/trials.parquet, summary.json and figures.")


def _choices(name: str, *values: str) -> type[Enum]:
    """A str Enum whose members are ``values`` (typer shows them as the valid choices)."""
    return Enum(name, {v: v for v in values}, type=str)


# the runtime checks these too (robot_proc.CLOCKS, launch.TOPOLOGIES, auth.SCHEMES,
# transport.MODES); kept literal so that the CLI does not import the runtime to start
Clock = _choices("Clock", "lockstep", "realtime")
Topology = _choices("Topology", "mesh", "router")
Auth = _choices("Auth", "hmac", "ed25519")
Mode = _choices("Mode", "peer", "client")


ClockOpt = Annotated[Clock, typer.Option(
    help="lockstep: rounds paced by the plant (reproducible); realtime: every process runs "
         "its own loop at 1/dt with the latest messages.")]


@app.command()
def launch(
    scenario: ScenarioArg,
    out: Annotated[Path, typer.Option(help="Output directory.")] = Path("out/launch"),
    clock: ClockOpt = Clock.lockstep,
    auth: Annotated[Auth, typer.Option(
        help="hmac: pairwise keys, a tag per recipient (fast); ed25519: signatures.")
    ] = Auth.hmac,
    topology: Annotated[Topology, typer.Option(
        help="mesh: every process connects to every other (peers); router: all connect to "
             "one router process.")] = Topology.mesh,
    figures: Annotated[bool, typer.Option(help=FIGURES_HELP)] = True,
    animate: AnimateOpt = False,
    mcap: McapOpt = False,
    foxglove: Annotated[Optional[int], typer.Option(  # noqa: UP045 - typer needs Optional
        min=1, max=65535, help="Serve the live run to Foxglove on ws://127.0.0.1:PORT "
                               "while it runs (the 'foxglove' extra).")] = None,
    quiet: Annotated[bool, typer.Option(help="No table.")] = False,
) -> None:
    """One process per robot and a plant process over Zenoh on loopback; same outputs as run."""
    try:
        require("runtime", "swarmftc launch")
        if animate:
            require("video", "swarmftc launch --animate")
        if mcap:
            require("mcap", "swarmftc launch --mcap")
        if foxglove is not None:
            require("foxglove", "swarmftc launch --foxglove")
        from .runtime.launch import launch as run_processes

        writable_dir(out)
        result = run_processes(scenario, out, clock=clock.value, auth=auth.value,
                               topology=topology.value, foxglove=foxglove)
        summary = _write_outputs(result, out, figures, animate, quiet, mcap)
    except SwarmFTCError as exc:
        _fail(exc)
    except KeyboardInterrupt:
        err_console.print(f"interrupted: every process of the team is stopped; their logs "
                          f"are in {out}/runtime", markup=False, highlight=False,
                          soft_wrap=True)
        raise typer.Exit(code=130) from None
    if not quiet:
        _print_summary(summary, out)


@app.command()
def collect(
    dirs: Annotated[list[Path], typer.Argument(
        help="Directories holding the run's logs (plant.npz, robot-<id>.npz), e.g. one "
             "per host.")],
    out: Annotated[Path, typer.Option(help="Output directory.")] = Path("out/collect"),
    figures: Annotated[bool, typer.Option(help=FIGURES_HELP)] = True,
    animate: AnimateOpt = False,
    mcap: McapOpt = False,
    quiet: Annotated[bool, typer.Option(help="No table.")] = False,
) -> None:
    """A hand-started run's outputs (as launch writes them) from its processes' logs."""
    from .runtime.collect import collect as collect_logs

    try:
        if animate:
            require("video", "swarmftc collect --animate")
        if mcap:
            require("mcap", "swarmftc collect --mcap")
        writable_dir(out)
        summary = _write_outputs(collect_logs(dirs), out, figures, animate, quiet, mcap)
    except SwarmFTCError as exc:
        _fail(exc)
    if not quiet:
        _print_summary(summary, out)


EndpointOpt = Annotated[list[str], typer.Option(help="Zenoh endpoint, e.g. tcp/127.0.0.1:7447")]
ListenOpt = Annotated[Optional[list[str]], typer.Option(  # noqa: UP045 - typer needs Optional
    help="Zenoh endpoint to listen on, e.g. tcp/0.0.0.0:7447 (none for a client).")]


ModeOpt = Annotated[Mode, typer.Option(
    help="peer: connect to the other processes directly; client: through the router(s) "
         "given with --connect (then --peers counts routers).")]
ScenarioOpt = Annotated[Path, typer.Option(help="Scenario TOML file.")]
LogDirOpt = Annotated[Path, typer.Option(help="Where to write this process's log.")]
PeersOpt = Annotated[int, typer.Option(help="Zenoh peers to wait for before starting.")]
KeysOpt = Annotated[Optional[Path], typer.Option(  # noqa: UP045 - typer needs Optional
    help="Team key directory (team.json and this member's keys, from launch or "
         "swarmftc.runtime.auth.generate_team_keys): authenticate and verify.")]


def _keys(keys: Path | None) -> str | None:
    return None if keys is None else str(keys)


@app.command()
def robot(
    scenario: ScenarioOpt,
    id: Annotated[int, typer.Option("--id", help="This robot's ID.")],
    connect: EndpointOpt,
    listen: ListenOpt = None,
    out: LogDirOpt = Path("."),
    peers: PeersOpt = 1,
    keys: KeysOpt = None,
    clock: ClockOpt = Clock.lockstep,
    mode: ModeOpt = Mode.peer,
    crash_at: Annotated[Optional[int], typer.Option(  # noqa: UP045 - typer needs Optional
        help="Die at this step (for tests of crashes).", hidden=True)] = None,
) -> None:
    """Run one robot (RobotNode + Zenoh transport); every process of a team needs the same
    --clock."""
    try:
        require("runtime", "swarmftc robot")
        from .runtime.robot_proc import run_robot

        run_robot(str(scenario), id, listen or [], connect, str(out), peers,
                  keys=_keys(keys), crash_at=crash_at, clock=clock.value, mode=mode.value)
    except SwarmFTCError as exc:
        _fail(exc)


@app.command()
def plant(
    scenario: ScenarioOpt,
    connect: EndpointOpt,
    listen: ListenOpt = None,
    out: LogDirOpt = Path("."),
    peers: PeersOpt = 1,
    keys: KeysOpt = None,
    clock: ClockOpt = Clock.lockstep,
    mode: ModeOpt = Mode.peer,
) -> None:
    """Run the plant: physics, measurement noise and faults of every robot."""
    try:
        require("runtime", "swarmftc plant")
        from .runtime.plant_proc import run_plant

        run_plant(str(scenario), listen or [], connect, str(out), peers, keys=_keys(keys),
                  clock=clock.value, mode=mode.value)
    except SwarmFTCError as exc:
        _fail(exc)


@app.command()
def router(
    listen: EndpointOpt,
    connect: Annotated[Optional[list[str]], typer.Option(  # noqa: UP045 - typer needs Optional
        help="Other routers to link to.")] = None,
) -> None:
    """Run a Zenoh router (for robots and the plant started with --mode client) until
    stopped (SIGTERM or Ctrl-C); it routes in Zenoh's own threads."""
    try:
        require("runtime", "swarmftc router")
        from .runtime.transport import run_router

        run_router(listen, connect or [])
    except SwarmFTCError as exc:
        _fail(exc)


@app.command()
def report(
    out_dir: Annotated[Path, typer.Argument(
        help="A run's output directory (run, launch, collect) or a sweep's.")],
    out: Annotated[Optional[Path], typer.Option(  # noqa: UP045 - typer needs Optional
        help="HTML file to write (default: OUT_DIR/report.html).")] = None,
) -> None:
    """Write OUT_DIR/report.html: the summary as tables, interactive figures, the animation
    (if the run has one); one file that opens with no network."""
    try:
        require("report", "swarmftc report")
        from .report import write_report

        path = write_report(out_dir, None if out is None else writable_file(out))
    except SwarmFTCError as exc:
        _fail(exc)
    out_console.print(f"Wrote {path} ({path.stat().st_size / 1e6:.1f} MB).")


@app.command()
def check(
    scenario: ScenarioArg,
    as_json: Annotated[bool, typer.Option("--json", help="Print the analysis as JSON.")] = False,
) -> None:
    """Validate a scenario and print its analysis without simulating."""
    from .design import TeamDesign
    from .scenario import load_scenario

    try:
        report = TeamDesign(load_scenario(scenario)).report(information=True)
    except SwarmFTCError as exc:
        _fail(exc)
    if as_json:
        out_console.print_json(json.dumps(report))
        return
    _print_report(report)


@app.command()
def calibrate(
    scenario: ScenarioArg,
    out: Annotated[Path | None, typer.Option(
        help="Calibration file to write (default: SCENARIO with .calibration.toml).")] = None,
    trials: Annotated[int, typer.Option(min=1, help="Fault-free trials to run.")] = 4,
    duration: Annotated[float | None, typer.Option(
        help="Seconds per trial (default: the scenario's sim.duration).")] = None,
    seed: Annotated[int, typer.Option(min=0, help="First trial's seed.")] = 1,
) -> None:
    """Measure the plant's residual excess over the design on fault-free trials and fit the
    model error (fdi.model_error) that restores the stated false-alarm rate."""
    from .analysis.calibration import calibrate as run_calibration
    from .scenario import load_scenario

    try:
        sc = load_scenario(scenario)
        target = writable_file(out if out is not None
                               else Path(scenario).with_suffix(".calibration.toml"))
        cal = run_calibration(sc, trials=trials, duration=duration, seed=seed)
    except (SwarmFTCError, ValueError) as exc:
        _fail(exc)
    target.write_text(cal.to_toml(), encoding="utf-8")
    out_console.print(
        f"{cal.trials} fault-free trials of {cal.duration:g} s on the {cal.plant} plant: "
        f"velocity mismatch {cal.mismatch_rms:.3g} m/s RMS per axis; residual std up to "
        f"{cal.excess_max:.4f}x the design's (median {cal.excess_median:.4f}x); fitted "
        f"model_error {cal.model_error:.3g} m/s (then up to {cal.covered_max:.4f}x).")
    out_console.print(f"Wrote {target}; use it with [fdi] model_error = \"{target.name}\".",
                      markup=False)


def _fmt(x) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.4g}"
    if isinstance(x, list):
        return " .. ".join(_fmt(v) for v in x)
    return str(x)


def _print_report(rep: dict) -> None:
    c = out_console
    c.print(f"[bold]{rep['scenario']}[/]: robots {rep['robots']}, n = {rep['dim']}")
    g = rep["graph"]
    bad = [r for r, ok in g["exclusion_keeps_team_connected"].items() if not ok]
    c.print(f"graph: {g['edges']} edges, strongly connected; in-degrees {g['in_degrees']}")
    c.print("exclusions: every single exclusion keeps the team strongly connected" if not bad
            else f"exclusions: excluding {bad} would split the team")
    s = rep["stability"]
    exact = ("not computed (dt is within the Gershgorin bound, which guarantees it)"
             if s["max_stable_dt"] is None else f"{s['max_stable_dt']:.4g} s")
    c.print(f"dt = {s['dt']:g} s; largest stable dt {exact} "
            f"(Gershgorin {s['gershgorin_dt']:.4g} s); decay rate lambda = "
            f"{rep['decay_rate']:.4g} 1/s")
    t = rep["thresholds"]
    table = Table(title="thresholds", show_header=True)
    table.add_column("quantity")
    table.add_column("value")
    table.add_row("mode", t["mode"])
    table.add_row("own residual (steady) (m)", _fmt(t["own_residual"]))
    table.add_row("other residuals (steady) (m)", _fmt(t["other_residuals"]))
    table.add_row("initial-error term settles by (s)", _fmt(t["settle_time"]))
    if "expected_false_alarms_per_robot_hour" in t:
        table.add_row("expected false alarms / robot-hour (Gaussian)",
                      _fmt(t["expected_false_alarms_per_robot_hour"]))
    if "residual_std" in rep:
        table.add_row("residual std own / others (m)",
                      f"{_fmt(rep['residual_std']['own'])} / {_fmt(rep['residual_std']['other'])}")
    d = rep["max_detection_delay"]
    table.add_row("Delta_d_max used (s)", f"{_fmt(d['used'])} ({d['source']})")
    table.add_row("Delta_d_max by eq. 36 (s)", _fmt(d["eq36"]))
    mdf = rep["min_detectable_fault"]
    table.add_row("smallest detectable fault, eq. 37 (m/s)", _fmt(mdf["eq37"]))
    table.add_row("smallest guaranteed fault, thresholds in use (m/s)",
                  _fmt(mdf["thresholds_in_use"]))
    c.print(table)
    for f in rep["faults"]:
        if f["size"] is None:
            c.print(f"{f['kind']} fault on robot {f['robot']} at {f['start']:g} s")
            continue
        c.print(f"fault on robot {f['robot']} at {f['start']:g} s: |phi| = {f['size']:.4g} m/s, "
                f"signature {f['steady_signature']:.4g} m, guaranteed isolation within "
                f"{_fmt(f['guaranteed_isolation_delay'])} s")
    for note in rep["notes"]:
        c.print(f"- {note}", highlight=False)


def main() -> None:
    try:
        app()
    except SwarmFTCError as exc:  # pragma: no cover - commands catch their own
        err_console.print(f"error: {exc}")
        sys.exit(2)


if __name__ == "__main__":  # pragma: no cover
    main()
