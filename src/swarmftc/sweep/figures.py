"""Sweep figures: detection probability vs fault size, delay distribution, false alarms."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np


def sweep_figures(summary: dict, rows: list[dict], out: Path) -> list[Path]:
    written = []
    ok = [r for r in rows if r.get("status") == "ok" and r.get("n_faults", 0) > 0]
    # detection probability against fault magnitude, one line per threshold mode
    fig, ax = plt.subplots(figsize=(6, 4))
    modes = sorted({p["thresholds"] for p in summary["points"]})
    for mode in modes:
        pts = [p for p in summary["points"] if p["thresholds"] == mode
               and p["detection_probability"] is not None]
        sizes = []
        for p in pts:
            mine = [r["fault_size"] for r in ok if r["point"] == p["point"]]
            sizes.append(float(np.nanmean(mine)) if mine else np.nan)
        order = np.argsort(sizes)
        ax.plot(np.array(sizes)[order], np.array([p["detection_probability"] for p in pts])[order],
                "o-", label=mode)
        if pts:
            ax.axvline(pts[0]["bounds"]["min_fault_thresholds_in_use"], ls=":", lw=0.8,
                       color=ax.lines[-1].get_color())
    ax.set_xlabel("fault magnitude |phi| (m/s)")
    ax.set_ylabel("P(every healthy robot isolates it)")
    ax.set_ylim(-0.05, 1.05)
    ax.legend(title="thresholds")
    fig.tight_layout()
    written += _save(fig, out / "detection_probability")
    # detection delay distribution (worst observer per trial)
    fig, ax = plt.subplots(figsize=(6, 4))
    for mode in modes:
        delays = [r["delay_max"] for r in ok if r["delay_max"] == r["delay_max"]
                  and summary["points"][r["point"]]["thresholds"] == mode]
        if delays:
            ax.hist(delays, bins=40, alpha=0.6, label=mode)
    ax.set_xlabel("detection delay of the last healthy robot (s)")
    ax.set_ylabel("trials")
    if modes:
        ax.legend(title="thresholds")
    fig.tight_layout()
    written += _save(fig, out / "detection_delay")
    # false-alarm rate against the design rate
    fig, ax = plt.subplots(figsize=(6, 4))
    for p in summary["points"]:
        fa = p["false_alarms"]
        if fa["per_robot_hour"] is None:
            continue
        lo, hi = fa["ci95"]
        ax.errorbar([p["point"]], [fa["per_robot_hour"]],
                    yerr=[[fa["per_robot_hour"] - lo], [hi - fa["per_robot_hour"]]], fmt="o",
                    color="tab:blue")
        if fa["design_rate"] is not None:
            ax.plot([p["point"] - 0.3, p["point"] + 0.3], [fa["design_rate"]] * 2, "r-")
    ax.set_xlabel("sweep point")
    ax.set_ylabel("false alarms per robot-hour (95% CI); red: design")
    ax.set_title(json.dumps([p["overrides"] for p in summary["points"]])[:80], fontsize=7)
    fig.tight_layout()
    written += _save(fig, out / "false_alarm_rate")
    return written


def _save(fig, stem: Path) -> list[Path]:
    paths = [stem.with_suffix(".png"), stem.with_suffix(".svg")]
    for p in paths:
        fig.savefig(p, dpi=120)
    plt.close(fig)
    return paths
