"""A run's output directory: what ``run``, ``launch`` and ``collect`` write."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path


def write_outputs(result, out: str | Path, figures: bool = True, animate: bool = False,
                  progress: Callable[[int, int], None] | None = None,
                  mcap: bool = False, physics_view: bool = False) -> dict:
    """``summary.json``, ``timeseries.nc``, optionally Figures 1-3 (and 4 for a sequential
    test; ``.png``, ``.svg``), ``animation.mp4`` (``progress(frame, frames)`` while it is
    encoded) and ``run.mcap`` (ROS 2 topics for Foxglove: :mod:`swarmftc.mcaplog`) in
    ``out``; returns the summary.
    ``physics_view``: the animation shows the MuJoCo engine's picture (a run on
    ``robot.plant = "mujoco"``)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary = result.summary()
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    result.to_netcdf(out / "timeseries.nc")
    if figures:
        from .analysis import save_figures

        save_figures(result, out)
    if animate:
        from .analysis.animation import animate as write_video

        write_video(result, out / "animation.mp4", progress=progress, physics=physics_view)
    if mcap:
        from .mcaplog import write_mcap

        write_mcap(result, out / "run.mcap")
    return summary


__all__ = ["write_outputs"]
