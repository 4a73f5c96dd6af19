"""A run's output directory: what ``run``, ``launch`` and ``collect`` write."""

from __future__ import annotations

import json
import tempfile
from collections.abc import Callable
from pathlib import Path

from .errors import ScenarioError


def writable_dir(out: str | Path, key: str = "--out") -> Path:
    """``out``, created if absent, once a file can be written in it: checked before a run,
    a sweep or a calibration starts, so that none of its work is lost at the end. Raises
    :class:`ScenarioError` (``key`` of the command line) naming the path and the reason."""
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out, prefix=".swarmftc-write-check-"):
            pass
    except FileExistsError:
        raise ScenarioError("<command line>", key, str(out), "a directory to write to",
                            "a file of that name exists") from None
    except OSError as exc:
        raise ScenarioError("<command line>", key, str(out), "a directory that can be "
                            "created and written to", exc.strerror or str(exc)) from None
    return out


def writable_file(path: str | Path, key: str = "--out") -> Path:
    """``path``, once its directory is :func:`writable_dir` and it is not a directory."""
    path = Path(path)
    if path.is_dir():
        raise ScenarioError("<command line>", key, str(path), "a file to write",
                            "it is a directory")
    try:
        writable_dir(path.parent, key)
    except ScenarioError as exc:
        raise ScenarioError("<command line>", key, str(path), "a file in a directory that "
                            "can be created and written to",
                            f"its directory {exc.value}: {exc.problem}") from None
    return path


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


__all__ = ["writable_dir", "writable_file", "write_outputs"]
