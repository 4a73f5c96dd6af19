"""HTML building blocks of the report: one self-contained page (styles, plotly.js, data and
video inline; nothing fetched), tables, figures, a video."""

from __future__ import annotations

import base64
import html
import json
import math
from pathlib import Path
from typing import Any

STYLE = """
body { font: 14px/1.45 system-ui, sans-serif; margin: 0 auto; max-width: 1200px;
       padding: 0 24px 48px; color: #1b1b1b; }
h1 { margin: 24px 0 4px; } h2 { margin: 32px 0 8px; border-bottom: 1px solid #ddd; }
p.sub { color: #555; margin: 0 0 16px; }
table { border-collapse: collapse; margin: 8px 0 16px; }
th, td { padding: 3px 10px; border-bottom: 1px solid #e5e5e5; text-align: left; }
th { background: #f4f4f4; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
tr.bad td { color: #b00020; font-weight: 600; }
ul.notes li { margin: 4px 0; }
.figure { margin: 8px 0 24px; } video { max-width: 100%; border: 1px solid #ddd; }
nav a { margin-right: 14px; }
"""


def esc(value: Any) -> str:
    return html.escape(str(value), quote=True)


def fmt(value: Any, digits: int = 4) -> str:
    """A cell's text: numbers to ``digits`` significant figures, None and NaN as a dash."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if not math.isfinite(value):
            return "-" if math.isnan(value) else ("inf" if value > 0 else "-inf")
        return f"{value:.{digits}g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(fmt(v, digits) for v in value) + "]"
    return str(value)


def table(headers: list[str], rows: list[list[Any]], table_id: str = "",
          bad: list[bool] | None = None) -> str:
    """An HTML table; number cells right-aligned; rows flagged in ``bad`` in red."""
    head = "".join(f"<th>{esc(h)}</th>" for h in headers)
    body = []
    for k, row in enumerate(rows):
        cells = "".join(
            f'<td class="num">{esc(fmt(c))}</td>' if isinstance(c, (int, float))
            and not isinstance(c, bool) else f"<td>{esc(fmt(c))}</td>" for c in row)
        cls = ' class="bad"' if bad and bad[k] else ""
        body.append(f"<tr{cls}>{cells}</tr>")
    ident = f' id="{esc(table_id)}"' if table_id else ""
    return f"<table{ident}><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def figure(fig, div_id: str, caption: str = "") -> str:
    """A plotly figure as a div and the script that draws it (plotly.js is in the page's
    head: :func:`page`)."""
    spec = fig.to_plotly_json()
    data = json.dumps(spec["data"], default=_plain, allow_nan=False)
    layout = json.dumps(spec["layout"], default=_plain, allow_nan=False)
    config = json.dumps({"responsive": True, "displaylogo": False})
    note = f"<p class=sub>{esc(caption)}</p>" if caption else ""
    return (f'<div class="figure"><div id="{esc(div_id)}" class="plot"></div>{note}'
            f"<script>Plotly.newPlot({json.dumps(div_id)}, {data}, {layout}, {config});"
            "</script></div>")


def _plain(obj):
    """JSON for numpy arrays and scalars inside plotly's figure dict (NaN -> null)."""
    import numpy as np

    if isinstance(obj, np.ndarray):
        return [None if isinstance(v, float) and not math.isfinite(v) else v
                for v in obj.tolist()] if obj.ndim == 1 else [_plain(r) for r in obj]
    if isinstance(obj, np.generic):
        v = obj.item()
        return None if isinstance(v, float) and not math.isfinite(v) else v
    raise TypeError(f"not JSON: {type(obj)}")


def video(path: Path) -> str:
    """``path`` (mp4) inline as a data URI in a ``<video>`` element."""
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return (f'<video id="animation-video" controls muted preload="metadata" '
            f'src="data:video/mp4;base64,{data}"></video>')


def page(title: str, subtitle: str, sections: list[tuple[str, str, str]]) -> str:
    """The whole page: ``sections`` are (anchor, heading, body HTML)."""
    from plotly.offline import get_plotlyjs

    nav = " ".join(f'<a href="#{esc(a)}">{esc(h)}</a>' for a, h, _ in sections)
    body = "".join(f'<section id="{esc(a)}"><h2>{esc(h)}</h2>{b}</section>'
                   for a, h, b in sections)
    return (f"<!DOCTYPE html><html lang=en><head><meta charset=utf-8>"
            f"<meta name=viewport content='width=device-width, initial-scale=1'>"
            f"<title>{esc(title)}</title><style>{STYLE}</style>"
            f"<script>{get_plotlyjs()}</script></head><body>"
            f"<h1>{esc(title)}</h1><p class=sub>{esc(subtitle)}</p><nav>{nav}</nav>"
            f"{body}</body></html>\n")


__all__ = ["esc", "figure", "fmt", "page", "table", "video"]
