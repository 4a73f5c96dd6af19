"""``swarmftc report OUT_DIR``: one HTML file that opens with no network, for a run's output
directory (``run``, ``launch``, ``collect``) or a sweep's."""

from __future__ import annotations

import json
import os
from pathlib import Path

from ..errors import ScenarioError
from ..extras import require

VALID = ("a directory written by swarmftc run, launch or collect (summary.json and "
         "timeseries.nc) or by swarmftc sweep (summary.json and trials.parquet)")


def write_report(out_dir: str | Path, path: str | Path | None = None) -> Path:
    """Write ``OUT_DIR/report.html`` (or ``path``) and return its path. Written to a
    temporary file and renamed: whole or absent."""
    require("report", "swarmftc report")
    out = Path(out_dir)
    summary_path = out / "summary.json"
    if not summary_path.is_file():
        raise ScenarioError("<command line>", "OUT_DIR", str(out), VALID,
                            "no summary.json there")
    try:
        summary = json.loads(summary_path.read_text())
    except (OSError, ValueError) as exc:
        raise ScenarioError(str(summary_path), "<file>", str(summary_path), VALID,
                            f"not readable JSON ({exc})") from None
    from .html import page

    if isinstance(summary, dict) and "points" in summary:
        from .sweep_page import sweep_sections

        title, subtitle, sections = _read(sweep_sections, out, "trials.parquet")
    elif isinstance(summary, dict) and "detections" in summary:
        if not (out / "timeseries.nc").is_file():
            raise ScenarioError("<command line>", "OUT_DIR", str(out), VALID,
                                "a run's summary.json without its timeseries.nc")
        from .run_page import run_sections

        title, subtitle, sections = _read(run_sections, out, "timeseries.nc")
    else:
        raise ScenarioError(str(summary_path), "<file>", str(summary_path), VALID,
                            "neither a run's nor a sweep's summary")
    target = Path(path) if path is not None else out / "report.html"
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(page(title, subtitle, sections), encoding="utf-8")
        os.replace(tmp, target)
    finally:
        tmp.unlink(missing_ok=True)
    return target


def _read(sections, out: Path, data: str):
    """``sections(out)``; a data file or summary that does not read as swarmftc writes
    them (truncated, edited, another program's) is a :class:`ScenarioError` naming it."""
    try:
        return sections(out)
    except (OSError, ValueError, KeyError, TypeError, IndexError) as exc:
        first = (str(exc).splitlines() or [""])[0]
        raise ScenarioError(str(out / data), "<file>", str(out / data), VALID,
                            f"it and summary.json do not read as swarmftc writes them "
                            f"({type(exc).__name__}: {first})") from None


__all__ = ["write_report"]
