"""The report of one run (``run``, ``launch`` or ``collect`` output): its summary as tables,
the paper's three figures as interactive plots (and a sequential test's statistic), the
animation if there is one."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .html import esc, figure, table, video

MAX_POINTS = 4000       # per trace: longer series keep each bin's min and max
MAX_OBSERVERS = 20      # residual plots show at most this many observers
MAX_ROBOTS_SHOWN = 4    # residual plots for at most this many robots
PALETTE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
           "#7f7f7f", "#bcbd22", "#17becf")


def envelope(y: np.ndarray, max_points: int = MAX_POINTS) -> np.ndarray:
    """Indices of ``y`` (R,) to plot: all if ``R <= max_points``, else each bin's first
    minimum and maximum in time order, so that no peak is lost (NaN bins keep their
    first sample)."""
    n = len(y)
    if n <= max_points:
        return np.arange(n)
    width = math.ceil(n / (max_points // 2))
    keep = [0, n - 1]
    for start in range(0, n, width):
        seg = y[start:start + width]
        if np.all(np.isnan(seg)):
            keep.append(start)
            continue
        keep += [start + int(np.nanargmin(seg)), start + int(np.nanargmax(seg))]
    return np.unique(keep)


def _trace(go, t, y, **kw):
    y = np.where(np.isfinite(y), y, np.nan)   # +-inf (no decision, no lag yet): a gap
    idx = envelope(y)
    return go.Scatter(x=t[idx], y=y[idx], mode="lines", **kw)


def _shown_robots(summary: dict, ids: list[int]) -> list[int]:
    """Robots whose residuals are plotted: the faulty ones, then falsely alarmed ones, of
    the recorded ``ids``."""
    shown = []
    for f in summary.get("faults", []) + summary.get("false_alarms", []):
        if f["robot"] not in shown and f["robot"] in ids:
            shown.append(f["robot"])
    return (shown or ids[:1])[:MAX_ROBOTS_SHOWN]


def _shown_observers(summary: dict, ids: list[int], robot: int) -> list[int]:
    """At most :data:`MAX_OBSERVERS`: the first to isolate ``robot``, then others evenly
    spread over the roster."""
    if len(ids) <= MAX_OBSERVERS:
        return ids
    first = [d["observer"] for d in sorted(summary["detections"], key=lambda d: d["time"])
             if d["robot"] == robot][: MAX_OBSERVERS // 2]
    rest = [i for i in ids if i not in first]
    pick = np.linspace(0, len(rest) - 1, MAX_OBSERVERS - len(first)).round().astype(int)
    return first + [rest[k] for k in sorted(set(pick))]


def _marks(fig, summary: dict, robot: int | None) -> None:
    for f in summary.get("faults", []):
        if robot is None or f["robot"] == robot:
            fig.add_vline(x=f["start"], line_color="green", line_width=1,
                          annotation_text=f"fault on {f['robot']}", annotation_position="top")
    for e in summary.get("exclusions", []):
        if robot is None or e["robot"] == robot:
            fig.add_vline(x=e["time"], line_color="black", line_width=1,
                          annotation_text=f"{e['robot']} excluded",
                          annotation_position="bottom right")


def residual_dim(ds) -> str:
    """The dataset's axis of residual robots: "robot" (every robot's residuals recorded)
    or "residual_robot" (some: ``sim.record_residuals``)."""
    return "residual_robot" if "residual_robot" in ds.dims else "robot"


def _per_observer_figure(ds, summary: dict, robot: int, value: str, limit: str, hover: tuple,
                         **layout):
    """Each shown observer's ``value`` (solid) and ``limit`` (dashed) about ``robot``
    (dataset variables), with the isolations, faults and exclusions marked; ``hover``:
    the two traces' hover labels."""
    import plotly.graph_objects as go

    ids = [int(i) for i in ds["robot"].values]
    rdim = residual_dim(ds)
    t = ds["time"].values
    fig = go.Figure()
    for k, obs in enumerate(_shown_observers(summary, ids, robot)):
        color = PALETTE[k % len(PALETTE)]
        r = ds[value].sel(observer=obs, **{rdim: robot}).values
        mu = ds[limit].sel(observer=obs, **{rdim: robot}).values
        group = f"observer {obs}"
        fig.add_trace(_trace(go, t, r, name=group, legendgroup=group, line_color=color,
                             line_width=1, hovertemplate="t %{x:.2f} s<br>" + hover[0]))
        fig.add_trace(_trace(go, t, mu, name=f"threshold ({obs})", legendgroup=group,
                             showlegend=False, line_color=color, line_dash="dash", line_width=1,
                             hovertemplate="t %{x:.2f} s<br>" + hover[1]))
    for d in summary["detections"] + summary["false_alarms"]:
        if d["robot"] == robot:
            fig.add_vline(x=d["time"], line_color="red", line_width=0.6, line_dash="dot")
    _marks(fig, summary, robot)
    fig.update_layout(xaxis_title="time (s)", height=460, margin={"t": 60, "b": 40},
                      legend_title_text="observers", xaxis_range=[float(t[0]), float(t[-1])],
                      **layout)
    return fig


def residual_figure(ds, summary: dict, robot: int):
    return _per_observer_figure(
        ds, summary, robot, "residual_norm", "threshold",
        ("||r|| %{y:.3g} m", "mu %{y:.3g} m"),
        title=f"Residual norms about robot {robot} (solid) and thresholds (dashed), per "
              "observer: click the legend to toggle one", yaxis_title="m", yaxis_type="log")


def statistic_figure(ds, summary: dict, robot: int):
    """The sequential test's statistic about ``robot`` (``test_statistic``; None if the
    run has none) against its threshold log A, from the step each test decides."""
    if "test_statistic" not in ds:
        return None
    test = ds["test_statistic"].attrs.get("test", "sequential")
    return _per_observer_figure(
        ds, summary, robot, "test_statistic", "test_threshold",
        ("max log Lambda %{y:.3g}", "log A %{y:.3g}"),
        title=f"The {test} test's statistic about robot {robot} (solid) and its threshold "
              "log A (dashed), from the step it decides (before: the thresholds above)",
        yaxis_title="log-likelihood ratio", yaxis_rangemode="tozero")


def trajectory_figure(ds, summary: dict):
    import plotly.graph_objects as go

    ids = [int(i) for i in ds["robot"].values]
    t = ds["time"].values
    x = ds["position"].values
    fig = go.Figure()
    cen = ds["desired_centroid"].values
    yc = cen[:, 1] if cen.shape[1] > 1 else np.zeros(len(cen))
    idx = np.unique(np.linspace(0, len(t) - 1, min(len(t), MAX_POINTS)).round().astype(int))
    fig.add_trace(go.Scatter(x=cen[idx, 0], y=yc[idx], mode="lines", name="desired centroid",
                             line={"dash": "dash", "color": "#555"}))
    faulty = {f["robot"] for f in summary.get("faults", [])}
    for p, rid in enumerate(ids[:50]):
        y = x[idx, p, 1] if x.shape[2] > 1 else np.zeros(len(idx))
        fig.add_trace(go.Scatter(
            x=x[idx, p, 0], y=y, mode="lines", name=f"robot {rid}" + (" (faulty)" if rid in
                                                                          faulty else ""),
            line={"width": 1.2, "color": "#d62728" if rid in faulty else None},
            customdata=t[idx], hovertemplate="t %{customdata:.2f} s<br>(%{x:.3f}, %{y:.3f}) m"))
    # frame the team, a robot the team excluded only until its exclusion (zoom out for it)
    gone = {e["robot"]: e["time"] for e in summary.get("exclusions", [])}
    pts = [cen[:, :2] if cen.shape[1] > 1 else np.c_[cen[:, 0], yc]]
    for p, rid in enumerate(ids):
        upto = int(np.searchsorted(t, gone[rid])) + 1 if rid in gone else len(t)
        xy = x[:upto, p, :2] if x.shape[2] > 1 else np.c_[x[:upto, p, 0], np.zeros(upto)]
        pts.append(xy)
    pts = np.concatenate(pts)
    lo, hi = np.nanmin(pts, axis=0), np.nanmax(pts, axis=0)
    pad = 0.1 * float(np.max(hi - lo)) + 0.1
    fig.update_layout(title="Trajectories (an excluded robot may leave the frame: zoom out "
                            "or double-click)", xaxis_title="x (m)", yaxis_title="y (m)",
                      xaxis_range=[lo[0] - pad, hi[0] + pad],
                      yaxis_range=[lo[1] - pad, hi[1] + pad],
                      yaxis_scaleanchor="x", height=520, margin={"t": 50, "b": 40})
    return fig


def error_figure(ds, summary: dict):
    import plotly.graph_objects as go

    t = ds["time"].values
    fig = go.Figure()
    for name, label in (("estimation_error", "max_i ||x^_i - x|| (observer)"),
                        ("centroid_error", "centroid error"),
                        ("formation_error", "formation error")):
        fig.add_trace(_trace(go, t, ds[name].values, name=label, line_width=1.2,
                             hovertemplate="t %{x:.2f} s<br>%{y:.3g} m"))
    _marks(fig, summary, None)
    fig.update_layout(title="Observer and task errors", xaxis_title="time (s)",
                      yaxis_title="m", yaxis_type="log", height=420, margin={"t": 50})
    return fig


def _threshold_table(ds) -> str:
    """Each observer's threshold on each robot at the end of the run (m)."""
    ids = [int(i) for i in ds[residual_dim(ds)].values]
    mu = ds["threshold"].isel(time=-1).values
    if len(ids) > 12 or mu.shape[0] != mu.shape[1]:
        fin = mu[np.isfinite(mu)]
        rows = [["min", float(fin.min()) if fin.size else None],
                ["median", float(np.median(fin)) if fin.size else None],
                ["max", float(fin.max()) if fin.size else None]]
        return table(["at the end, over observers and robots", "threshold (m)"], rows,
                     "thresholds")
    rows = [[f"observer {o}", *[float(v) for v in mu[k]]]
            for k, o in enumerate(int(i) for i in ds["observer"].values)]
    return table(["", *[f"robot {i}" for i in ids]], rows, "thresholds")


def run_sections(out: Path) -> tuple[str, str, list[tuple[str, str, str]]]:
    """(title, subtitle, sections) of a run directory's report."""
    import xarray as xr

    summary = json.loads((out / "summary.json").read_text())
    with xr.open_dataset(out / "timeseries.nc", engine="scipy") as ds:
        ds = ds.load()
    ids = [int(i) for i in ds["robot"].values]
    t = ds["time"].values
    delay = summary["max_detection_delay"]
    start = {f["robot"]: f["start"] for f in summary.get("faults", [])}
    overview = table(["", ""], [
        ["scenario", summary["scenario"]], ["backend", summary["backend"]],
        ["robots", summary["robots"]], ["duration (s)", float(t[-1])],
        ["samples", len(t)], ["thresholds", summary["thresholds"]],
        ["Delta_d_max used (s)", delay["used"]], ["its source", delay["source"]],
        ["largest measured delay (s)", delay["measured"]],
    ], "overview")
    faults = table(["robot", "kind", "start (s)"], [[f["robot"], f["kind"], f["start"]]
                                                   for f in summary.get("faults", [])],
                   "faults") if summary.get("faults") else "<p>No faults.</p>"
    det = table(["observer", "robot", "time (s)", "delay (s)"],
                [[d["observer"], d["robot"], d["time"],
                  d["time"] - start[d["robot"]] if d["robot"] in start else None]
                 for d in summary["detections"]], "detections")
    fa = summary["false_alarms"]
    false_alarms = (table(["observer", "robot", "time (s)"],
                          [[d["observer"], d["robot"], d["time"]] for d in fa],
                          "false-alarms", bad=[True] * len(fa))
                    if fa else '<p id="false-alarms">None: no healthy robot was isolated.</p>')
    missed = summary.get("missed_detections") or []
    excl = table(["robot", "time (s)"], [[e["robot"], e["time"]]
                                         for e in summary["exclusions"]], "exclusions")
    final = summary["final"]
    errors = table(["final team", "centroid error (m)", "formation error (m)",
                    "estimation error (m)"],
                   [[final["team"], final["centroid_error"], final["formation_error"],
                     final["estimation_error"]]], "final")
    notes = "".join(f"<li>{esc(n)}</li>" for n in summary.get("notes", []))
    warnings = "".join(f"<li>{esc(w)}</li>" for w in summary.get("warnings", []))
    design = (f"<h3>Thresholds at the end of the run</h3>{_threshold_table(ds)}"
              f"<h3>The design's notes</h3><ul class=notes>{notes}</ul>"
              + (f"<h3>Warnings</h3><ul class=notes>{warnings}</ul>" if warnings else ""))
    missed_table = (table(list(missed[0]), [list(m.values()) for m in missed], "missed")
                    if missed else "")
    fdi = (f"<h3>Isolations of faulty robots</h3>{det}<h3>False alarms</h3>{false_alarms}"
           + (f"<h3>Missed detections</h3>{missed_table}" if missed else "")
           + f"<h3>Exclusions (eq. 29's t_r)</h3>{excl}<h3>Errors</h3>{errors}")
    recorded = [int(i) for i in ds[residual_dim(ds)].values]
    plots = ""
    for rid in _shown_robots(summary, recorded):
        plots += figure(residual_figure(ds, summary, rid), f"residuals-{rid}")
        stat = statistic_figure(ds, summary, rid)
        if stat is not None:
            plots += figure(stat, f"statistic-{rid}")
    plots += figure(trajectory_figure(ds, summary), "trajectories")
    plots += figure(error_figure(ds, summary), "errors")
    sections = [("overview", "Run", overview + "<h3>Faults</h3>" + faults),
                ("fdi", "Detections, false alarms, exclusions", fdi),
                ("figures", "Figures", plots),
                ("design", "Thresholds and the design", design)]
    clip = out / "animation.mp4"
    if clip.exists():
        sections.insert(1, ("animation", "Animation", video(clip)))
    subtitle = (f"{len(ids)} robots, {float(t[-1]):g} s; {len(summary['detections'])} "
                f"isolations of faulty robots, {len(fa)} false alarms, "
                f"{len(summary['exclusions'])} exclusions")
    return f"swarmftc report: {summary['scenario']}", subtitle, sections


__all__ = ["envelope", "error_figure", "residual_figure", "run_sections", "statistic_figure",
           "trajectory_figure"]
