"""The paper's figures: residuals vs thresholds (Fig. 1), trajectories (Fig. 2), errors (Fig. 3);
and a sequential test's statistic (Fig. 4)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np


def _focus_robot(result) -> int:
    """Roster position of the robot Fig. 1 shows: the first faulty one, else the first."""
    return result.fault_positions[0] if result.faults else 0


def _marks(result, robot_pos: int) -> tuple[list[float], float | None]:
    """Fault starts on the robot (s) and its exclusion time t_r (s) or None."""
    starts = [f.start for f, p in zip(result.faults, result.fault_positions) if p == robot_pos]
    t_r = next((e["step"] * result.design.dt for e in result.exclusions_steps
                if e["position"] == robot_pos), None)
    return starts, t_r


def _vlines(ax, starts, t_r, detections=()):
    for t in starts:
        ax.axvline(t, color="green", lw=1.0)
    for t in detections:
        ax.axvline(t, color="red", lw=1.0)
    if t_r is not None:
        ax.axvline(t_r, color="black", lw=1.0)


MAX_LABELLED = 50   # robots up to which Fig. 2 names every robot (above: the faulty ones)
MAX_PANELS = 12   # observers Fig. 1 shows at most (a large team: the telling ones)


def pick_observers(result, robot_pos: int, limit: int = MAX_PANELS) -> list[int]:
    """Roster positions of the observers worth showing for a robot, at most ``limit``, in
    roster order: all of a small team; else the robot itself, the first and the last to
    isolate it, those that never did, and the first to alarm falsely about it, then
    evenly spread others."""
    m = result.m
    if m <= limit:
        return list(range(m))
    first: dict[int, int] = {}
    for step, i, k in result.isolations:
        if k == robot_pos:
            first.setdefault(i, step)
    order = sorted(first, key=first.get)
    picks = [robot_pos, *order[:2], *order[-3:]]
    picks += [i for i in range(m) if i not in first and i != robot_pos][:3]
    picks += [i for i in np.linspace(0, m - 1, limit).round().astype(int)]
    out: list[int] = []
    for i in picks:
        if int(i) not in out and len(out) < limit:
            out.append(int(i))
    return sorted(out)


def _per_observer(result, robot: int | None, draw, title: str):
    """Panels of one robot ``l`` (ID; default the first faulty robot), one per observer
    shown (:func:`pick_observers`), each drawn by ``draw(ax, i, c)`` (observer position
    ``i``, ``l``'s recorded column ``c``) with t_f (green), observer i's first isolation of
    ``l`` t_d_i (red) and t_r (black); ``title`` names ``{robot}``. A robot whose
    residuals were not recorded (``sim.record_residuals``) gets panels that say so."""
    l = result.design.topology.position(robot) if robot is not None else _focus_robot(result)
    c = result.residual_column(l)
    shown = pick_observers(result, l)
    panels = len(shown)
    cols = 1 if panels <= 5 else 2
    rows = int(np.ceil(panels / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(7 * cols, 1.7 * rows + 0.6), sharex=True,
                             squeeze=False)
    starts, t_r = _marks(result, l)
    first: dict[int, float] = {}
    for step, i, k in result.isolations:
        if k == l:
            first.setdefault(i, step * result.design.dt)
    for ax, i in zip(axes.flat, shown):
        ax.set_ylabel(f"observer {result.ids[i]}")
        if c is None:
            ax.text(0.5, 0.5, "not recorded (sim.record_residuals)", ha="center",
                    transform=ax.transAxes)
            continue
        draw(ax, i, c)
        _vlines(ax, starts, t_r, [first[i]] if i in first else [])
    for ax in axes.flat[panels:]:
        ax.set_visible(False)
    if c is not None:
        axes.flat[0].legend(loc="upper right", fontsize=8)
    some = "" if panels == result.m else f" ({panels} of {result.m} observers)"
    axes.flat[0].set_title(title.format(robot=result.ids[l]) + some)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    fig.tight_layout()
    return fig


def plot_residuals(result, robot: int | None = None):
    """Fig. 1: each observer's ``||r_i,l||`` (blue) against ``mu_i,l`` (green dashed) for robot
    ``l`` (ID; default the first faulty robot), with t_f (green), t_d_i (red), t_r (black);
    at most :data:`MAX_PANELS` observers (:func:`pick_observers`). A robot whose residuals
    were not recorded (``sim.record_residuals``) gets a panel that says so."""
    t = result.time

    def draw(ax, i, c):
        ax.plot(t, result.r_norm[:, i, c], color="tab:blue", lw=0.8, label=r"$\|r_{i,l}\|$")
        ax.plot(t, result.mu[:, i, c], color="tab:green", ls="--", lw=1.0, label=r"$\mu_{i,l}$")
        ax.set_yscale("log")
        mu = result.mu[:, i, c]
        if np.isfinite(mu).any():
            floor = np.nanmin(mu)
            top = max(np.nanmax(result.r_norm[len(t) // 20:, i, c]), floor) * 3
            ax.set_ylim(floor / 20, top)

    title = "Residual norms about robot {robot} and thresholds [m]"
    if result.statistic is not None:   # what decides after the thresholds: Fig. 4
        live = np.flatnonzero(np.isfinite(result.statistic_limit).any(axis=(1, 2)))
        if len(live):
            title += (f"\n(from {t[live[0]]:.1f} s the {result.design.scenario.fdi.test} "
                      "test decides: fig4_test_statistic)")
    return _per_observer(result, robot, draw, title)


def plot_test_statistic(result, robot: int | None = None):
    """Fig. 4, for the sequential tests (``fdi.test`` "cusum" or "glr"): each observer's
    statistic ``max log Lambda`` about robot ``l`` (purple) against its threshold ``log A``
    (dashed), from the step its test decides (before: the thresholds of Fig. 1), with the
    marks of Fig. 1; None for the threshold test. Below the threshold the statistic is its
    lags' simple bounds or their groups' energy bound
    (:func:`~swarmftc.core.sequential.record_statistics`)."""
    if result.statistic is None:
        return None
    t = result.time

    def draw(ax, i, c):
        stat = np.where(np.isfinite(result.statistic[:, i, c]), result.statistic[:, i, c],
                        np.nan)   # -inf: no lag tested yet (a test just started)
        limit = result.statistic_limit[:, i, c]
        ax.plot(t, stat, color="tab:purple", lw=0.8, label=r"$\max \log \Lambda_{i,l}$")
        ax.plot(t, limit, color="tab:green", ls="--", lw=1.0, label=r"$\log A$")
        if np.isfinite(limit).any():
            ax.set_ylim(0.0, 1.5 * np.nanmax(limit))
        ax.set_xlim(t[0], t[-1])

    return _per_observer(result, robot, draw, f"{result.design.scenario.fdi.test} statistic "
                         "about robot {robot} and its threshold")


def plot_trajectories(result):
    """Fig. 2: desired centroid path (blue dashed), robot paths (green; faulty in red), and the
    team at t_f and t_r."""
    d = result.design
    fig, ax = plt.subplots(figsize=(7, 5))
    cen = d.centroid[result.steps]
    ax.plot(cen[:, 0], cen[:, 1], "b--", lw=1.0, label="desired centroid")
    faulty = set(result.fault_positions)
    for p in range(d.m):
        color = "red" if p in faulty else "green"
        ax.plot(result.x[:, p, 0], result.x[:, p, 1], ls="--", color=color, lw=0.8)
        ax.plot(*result.x[0, p, :2], "o", color=color, ms=3)
        if d.m <= MAX_LABELLED or p in faulty:
            ax.annotate(str(d.ids[p]), result.x[0, p, :2], fontsize=7)
    l = _focus_robot(result)
    starts, t_r = _marks(result, l)
    for t, style in [(starts[0] if starts else None, "s"), (t_r, "^")]:
        if t is None:
            continue
        r = int(np.searchsorted(result.time, t))
        r = min(r, len(result.time) - 1)
        live = [p for p in range(d.m) if not (t_r is not None and t >= t_r and p == l)]
        pts = result.x[r, live, :2]
        ax.plot(*np.vstack([pts, pts[:1]]).T, "-", color="gray", lw=0.8)
        for p in range(d.m):
            ax.plot(*result.x[r, p, :2], style, color="red" if p in faulty else "black", ms=5)
    # frame the team; a robot that leaves after its exclusion runs off the edge
    end = len(result.time) if t_r is None else int(np.searchsorted(result.time, t_r)) + 1
    keep = [result.x[:end, p, :2] if p in faulty else result.x[:, p, :2] for p in range(d.m)]
    pts = np.concatenate([*keep, cen[:, :2]])
    lo, hi = np.nanmin(pts, axis=0), np.nanmax(pts, axis=0)
    pad = 0.1 * max(hi - lo) + 0.1
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if result.heading is not None:  # unicycles: headings at about 12 instants
        rows = np.unique(np.linspace(0, len(result.time) - 1, 12).round().astype(int))
        h = result.heading[rows]
        ax.quiver(result.x[rows, :, 0], result.x[rows, :, 1], np.cos(h), np.sin(h),
                  angles="xy", scale_units="inches", scale=4.0, width=0.003,
                  color="0.3", label="heading")
    ax.set_title("Trajectories (squares: t_f, triangles: t_r)")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    return fig


def plot_errors(result):
    """Fig. 3: observer error, centroid error and formation error, with t_f and t_r."""
    err = result.errors
    l = _focus_robot(result)
    starts, t_r = _marks(result, l)
    fig, axes = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
    for ax, key, label in zip(axes, ["estimation", "centroid", "formation"],
                              [r"$\max_i\|\hat x_i - x\|$", r"$\|\tilde\sigma_1\|$",
                               r"$\|\tilde\sigma_2\|$"]):
        ax.plot(result.time, err[key], lw=0.8)
        _vlines(ax, starts, t_r)
        ax.set_ylabel(label + " [m]")
        ax.set_yscale("log")
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title("Observer and task errors")
    fig.tight_layout()
    return fig


def save_figures(result, out_dir: str | Path) -> list[Path]:
    """Write fig1_residuals, fig2_trajectories and fig3_errors as PNG and SVG, and
    fig4_test_statistic for the sequential tests."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, make in [("fig1_residuals", plot_residuals), ("fig2_trajectories",
                       plot_trajectories), ("fig3_errors", plot_errors),
                       ("fig4_test_statistic", plot_test_statistic)]:
        fig = make(result)
        if fig is None:
            continue
        for ext in ("png", "svg"):
            path = out / f"{name}.{ext}"
            fig.savefig(path, dpi=130)
            written.append(path)
        plt.close(fig)
    return written
