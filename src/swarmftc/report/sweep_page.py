"""The report of a sweep directory: the points as a table and, against the swept values
(:func:`~swarmftc.sweep.layout.sweep_layout`), detection probability, delays as box plots
and false-alarm rates on a log scale with their intervals and the design rate."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..sweep.layout import sweep_layout, x_label, x_number
from .html import esc, figure, table


def _x(p: dict, key: str | None):
    return p["point"] if key is None else p["overrides"].get(key)


def _series(points: list[dict], key: str | None) -> list[tuple[str, list[dict]]]:
    if key is None:
        return [("", points)]
    groups: dict[str, list[dict]] = {}
    for p in points:
        groups.setdefault(f"{key} = {p['overrides'].get(key)}", []).append(p)
    return list(groups.items())


def _ordered(ps: list[dict], key: str | None) -> list[dict]:
    vals = [x_number(_x(p, key)) for p in ps]
    if all(v is not None for v in vals):
        return [p for _, p in sorted(zip(vals, ps), key=lambda vp: vp[0])]
    return ps


def _xvalue(p: dict, key: str | None):
    v = _x(p, key)
    n = x_number(v)
    return n if n is not None else str(v)


def detection_figure(points, layout):
    import plotly.graph_objects as go

    fig = go.Figure()
    for name, ps in _series(points, layout.series):
        ps = [p for p in _ordered(ps, layout.x) if p["detection_probability"] is not None]
        fig.add_trace(go.Scatter(x=[_xvalue(p, layout.x) for p in ps],
                                 y=[p["detection_probability"] for p in ps],
                                 mode="lines+markers", name=name or "P(detect)",
                                 customdata=[p["point"] for p in ps],
                                 hovertemplate="point %{customdata}<br>P = %{y:.3f}"))
    fig.update_layout(title="P(every healthy robot isolates the fault)",
                      xaxis_title=x_label(points, layout.x), yaxis_title="probability",
                      yaxis_range=[-0.05, 1.05], height=420)
    return fig


def delay_figure(points, rows, layout):
    import plotly.graph_objects as go

    fig = go.Figure()
    by_point: dict[int, list[float]] = {}
    for r in rows:
        d = r.get("delay_max")
        if r.get("status") == "ok" and d is not None and np.isfinite(d):
            by_point.setdefault(r["point"], []).append(float(d))
    for name, ps in _series(points, layout.series):
        xs, ys = [], []
        for p in _ordered(ps, layout.x):
            for d in by_point.get(p["point"], []):
                xs.append(str(_x(p, layout.x)))
                ys.append(d)
        if ys:
            fig.add_trace(go.Box(x=xs, y=ys, name=name or "delay", boxpoints="outliers"))
    fig.update_layout(title="Detection delay of the last healthy robot, per trial",
                      xaxis_title=x_label(points, layout.x), yaxis_title="delay (s)",
                      boxmode="group", height=420)
    return fig


def false_alarm_figure(points, layout):
    import plotly.graph_objects as go

    fig = go.Figure()
    design = None
    for name, ps in _series(points, layout.series):
        ps = [p for p in _ordered(ps, layout.x) if p["false_alarms"]["per_robot_hour"]
              is not None]
        seen = [p for p in ps if p["false_alarms"]["count"] > 0]
        zero = [p for p in ps if p["false_alarms"]["count"] == 0]
        if seen:
            rate = [p["false_alarms"]["per_robot_hour"] for p in seen]
            hi = [p["false_alarms"]["ci95"][1] for p in seen]
            lo = [p["false_alarms"]["ci95"][0] for p in seen]
            fig.add_trace(go.Scatter(
                x=[_xvalue(p, layout.x) for p in seen], y=rate, mode="markers",
                marker_size=9,
                name=(name + ": " if name else "") + "measured",
                error_y={"type": "data", "symmetric": False,
                         "array": [h - r for h, r in zip(hi, rate)],
                         "arrayminus": [r - max(low, 1e-12) for r, low in zip(rate, lo)]}))
        if zero:
            fig.add_trace(go.Scatter(
                x=[_xvalue(p, layout.x) for p in zero],
                y=[p["false_alarms"]["ci95"][1] for p in zero], mode="markers",
                marker_symbol="triangle-down", marker_size=11, name=(name + ": " if name else "")
                + "none seen: 95 % upper bound"))
        for p in ps:
            design = p["false_alarms"].get("design_rate") or design
    if design:
        fig.add_hline(y=design, line_dash="dash", line_color="black",
                      annotation_text=f"design rate {design:g}")
    fig.update_layout(title="False alarms per robot-hour (95 % intervals)",
                      xaxis_title=x_label(points, layout.x), yaxis_title="per robot-hour",
                      yaxis_type="log", height=420)
    return fig


def sweep_sections(out: Path) -> tuple[str, str, list[tuple[str, str, str]]]:
    """(title, subtitle, sections) of a sweep directory's report."""
    import pyarrow.parquet as pq

    summary = json.loads((out / "summary.json").read_text())
    points = summary["points"]
    trials = out / "trials.parquet"
    rows = pq.read_table(trials).to_pylist() if trials.exists() else []
    layout = sweep_layout(points)
    keys = list(layout.keys)
    head = ["point", *keys, "trials", "failed", "P(detect)", "delay median (s)",
            "delay p95 (s)", "delay max (s)", "isolation accuracy", "missed",
            "false alarms", "per robot-hour", "95 % interval", "design rate"]
    body = []
    for p in points:
        fa, dm = p["false_alarms"], p.get("delay_max") or {}
        body.append([p["point"], *[p["overrides"].get(k) for k in keys], p["trials"],
                     p["failed"], p["detection_probability"], dm.get("median"), dm.get("p95"),
                     dm.get("max"), p.get("isolation_accuracy"), p.get("missed_detections"),
                     fa["count"], fa["per_robot_hour"], fa["ci95"], fa.get("design_rate")])
    bad = [p["false_alarms"]["count"] > 0 or p["failed"] > 0 for p in points]
    lay = (f"<p>Swept: {esc(', '.join(keys) or 'nothing')}. On the x axis: "
           f"{esc(x_label(points, layout.x))}"
           + (f"; one series per value of {esc(layout.series)}" if layout.series else "")
           + (f"; the others ({esc(', '.join(layout.rest))}) are in the table"
              if layout.rest else "") + ".</p>")
    plots = (figure(detection_figure(points, layout), "sweep-detection")
             + figure(delay_figure(points, rows, layout), "sweep-delay")
             + figure(false_alarm_figure(points, layout), "sweep-false-alarms"))
    failures = [f for p in points for f in p.get("failures", [])]
    sections = [("points", "Points", lay + table(head, body, "points", bad=bad)),
                ("figures", "Figures", plots)]
    if failures:
        sections.append(("failures", "Failed trials",
                         "<ul>" + "".join(f"<li>{esc(f)}</li>" for f in failures) + "</ul>"))
    subtitle = (f"{len(points)} points x {summary['trials_per_point']} trials on "
                f"{summary['base']}")
    return f"swarmftc sweep report: {summary['sweep']}", subtitle, sections


__all__ = ["delay_figure", "detection_figure", "false_alarm_figure", "sweep_sections"]
