"""The team in motion as a video: ``animation.mp4`` of a run (``swarmftc run --animate``).

Every frame shows the robots (healthy, faulty while their fault is active, excluded) with
their trails, the desired centroid and the desired formation of the team's current roster,
a flash from each observer to the robot it isolates, and beside the plane the time stamp,
the speed-up and the log of events so far: each fault's start (and end), each isolation (who
isolated whom; false alarms marked), each exclusion and the re-formed team. A run of any
length gives at most :data:`MAX_VIDEO_S` of video: the speed-up is the smallest of 1, 2, 5,
10, 20, ... that fits.

Frames are drawn with matplotlib (Agg) and encoded in this process with PyAV's libx264 (the
``video`` extra: ``pip install 'swarmftc[video]'``; ``make run`` installs it).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.collections import LineCollection

from ..extras import import_from
from .story import Event, TeamStory, timeline

MAX_VIDEO_S = 60.0     # longest video, s, whatever the run's length
FPS = 25               # frames per second of video
SIZE = (1280, 720)     # pixels (even, as yuv420p needs)
TRAIL_S = 10.0         # run seconds of trail behind each robot
FLASH_S = 1.0          # video seconds an isolation's flash lasts
LOG_LINES = 14         # events listed beside the plane
LABEL_MAX = 12         # robots up to which each is labelled with its ID (text costs ~2 ms)
PER_ISOLATION_MAX = 10  # teams up to this size log every isolation; larger ones one line per
#                         isolated robot, with the number of teammates that isolated it

COLORS = {"healthy": "#1f77b4", "faulty": "#d62728", "excluded": "#9a9a9a"}


def speedup_for(duration: float, max_video: float = MAX_VIDEO_S) -> int:
    """The smallest of 1, 2, 5, 10, 20, 50, ... with ``duration / speedup <= max_video``."""
    if duration <= max_video:
        return 1
    need = duration / max_video
    decade = 10 ** math.floor(math.log10(need))
    for step in (1, 2, 5, 10):
        if step * decade >= need * (1 - 1e-12):
            return int(step * decade)
    raise AssertionError("unreachable")


def frame_rows(time: np.ndarray, speedup: int, fps: int = FPS) -> np.ndarray:
    """For each frame, the recorded sample nearest its run time ``k * speedup / fps``
    (frames k = 0 .. until the run's last sample). ``time`` (R,) s, increasing."""
    t_end = float(time[-1]) if len(time) else 0.0
    want = np.arange(0.0, t_end + 1e-9, speedup / fps)
    rows = np.searchsorted(time, want)
    rows = np.clip(rows, 0, len(time) - 1)
    left = np.clip(rows - 1, 0, len(time) - 1)
    closer = np.abs(time[left] - want) < np.abs(time[rows] - want)
    return np.where(closer, left, rows)


def _log_lines(events: list[Event], t: float, m: int) -> list[tuple[str, str]]:
    """(text, kind) of the events up to ``t``, newest last, isolations aggregated per robot
    in teams larger than :data:`PER_ISOLATION_MAX`."""
    past = [e for e in events if e.time <= t + 1e-9]
    if m > PER_ISOLATION_MAX:
        lines, counted = [], {}
        for e in past:
            if e.kind in ("isolation", "false_alarm") and e.who != e.whom:
                counted.setdefault((e.whom, e.kind), [e, 0])[1] += 1
                continue
            lines.append((e.time, e.text, e.kind))
        for (_, kind), (first, n) in counted.items():
            mark = "  (FALSE ALARM)" if kind == "false_alarm" else ""
            lines.append((first.time, f"{first.subject} isolated by {n} teammates{mark}",
                          kind))
        lines.sort(key=lambda x: x[0])
        return [(f"{tt:8.2f} s  {text}", kind) for tt, text, kind in lines][-LOG_LINES:]
    return [(f"{e.time:8.2f} s  {e.text}", e.kind) for e in past][-LOG_LINES:]


def _plane(x: np.ndarray) -> np.ndarray:
    """Positions (..., n) as (..., 2): x-y (a line team gets y = 0)."""
    if x.shape[-1] >= 2:
        return x[..., :2]
    return np.concatenate([x, np.zeros_like(x)], axis=-1)


def _limits(result, xy: np.ndarray, cen: np.ndarray,
            ratio: float) -> tuple[np.ndarray, np.ndarray]:
    """Axis limits framing the team (an excluded robot only until its exclusion) and the
    desired centroid path with a margin, widened to the axes' width/height ``ratio`` so
    that the plane's aspect is equal."""
    end = {e["position"]: int(np.searchsorted(result.steps, e["step"])) + 1
           for e in result.exclusions_steps}
    pts = [xy[: end.get(p, len(xy)), p] for p in range(xy.shape[1])]
    pts = np.concatenate([*pts, cen])
    lo, hi = np.nanmin(pts, axis=0), np.nanmax(pts, axis=0)
    pad = 0.1 * float(np.max(hi - lo)) + 0.1
    lo, hi = lo - pad, hi + pad
    mid, half = (lo + hi) / 2, (hi - lo) / 2
    half = np.maximum(half, [half[1] * ratio, half[0] / ratio])
    return mid - half, mid + half


class _Scene:
    """The figure and its artists, updated frame by frame."""

    def __init__(self, result, physics: bool = False):
        self.r = result
        d = result.design
        self.m = d.m
        self.xy = _plane(result.x)
        self.cen = _plane(d.centroid[result.steps])
        self.story = TeamStory(result)
        self.events = self.story.events
        self.offsets = {ex: _plane(d.plan(ex).offsets) for _, ex in self.story.rosters}
        w, h = SIZE
        self.fig = plt.figure(figsize=(w / 100, h / 100), dpi=100)
        box = (0.055, 0.08, 0.52, 0.84)
        ax = self.fig.add_axes(box)
        self.ax = ax
        lo, hi = _limits(result, self.xy, self.cen, box[2] * w / (box[3] * h))
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        inset = 0.015 * (hi - lo)
        self._view = (lo + inset, hi - inset)   # a robot outside is drawn on this edge
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("x [m]" if d.dim >= 2 else "x [m] (a line team)")
        ax.set_ylabel("y [m]")
        ax.grid(alpha=0.25)
        ax.plot(*self.cen.T, ls="--", color="0.6", lw=0.8, label="desired centroid path")
        self.trails = LineCollection([], linewidths=0.9, alpha=0.6)
        ax.add_collection(self.trails)
        self.slots = ax.scatter([], [], s=60, facecolors="none", edgecolors="0.35",
                                linewidths=1.0, label="desired formation", zorder=3)
        self.centroid = ax.scatter([], [], marker="x", s=60, color="k",
                                   label="desired centroid", zorder=4)
        self.flashes = LineCollection([], linewidths=1.4, colors=COLORS["faulty"],
                                      linestyles="--", zorder=2)
        ax.add_collection(self.flashes)
        self.rings = ax.scatter([], [], s=260, facecolors="none", edgecolors=COLORS["faulty"],
                                linewidths=1.6, zorder=4)
        self.robots = ax.scatter(self.xy[0, :, 0], self.xy[0, :, 1], s=40, zorder=5)
        self.off_view = ax.scatter([], [], s=50, marker="D", facecolors="none",
                                   edgecolors="0.3", linewidths=1.2, zorder=5,
                                   label="off view (on the edge, towards it)")
        for kind, label in (("healthy", "healthy"), ("faulty", "faulty (fault active)"),
                            ("excluded", "excluded")):
            ax.scatter([], [], s=40, color=COLORS[kind], label=label)
        self.heading = None
        if result.heading is not None:
            yaw = result.heading[0]
            self.heading = ax.quiver(self.xy[0, :, 0], self.xy[0, :, 1], np.cos(yaw),
                                     np.sin(yaw), angles="xy", scale_units="inches",
                                     scale=3.0, width=0.003, color="0.25", zorder=6)
        self.labels = [ax.annotate(str(i), self.xy[0, p], xytext=(5, 5),
                                   textcoords="offset points", fontsize=8, zorder=7)
                       for p, i in enumerate(d.ids)] if self.m <= LABEL_MAX else []
        ax.legend(loc="upper left", fontsize=7, framealpha=0.8)
        self.physics = None
        if physics:   # the engine's picture in place of the plane
            from .physics_view import PhysicsView

            pw, ph = int(box[2] * SIZE[0]) // 2 * 2, int(box[3] * SIZE[1]) // 2 * 2
            self.physics = PhysicsView(result, (pw, ph))
            ax.set_visible(False)
            self.image_ax = self.fig.add_axes(box)
            self.image_ax.set_axis_off()
            self.image = self.image_ax.imshow(np.zeros((ph, pw, 3), np.uint8),
                                              interpolation="nearest")
            self.image_ax.set_title("MuJoCo (chassis: blue healthy, red faulty, grey "
                                    "excluded); camera follows the desired centroid",
                                    fontsize=8)
        self.title = self.fig.text(0.60, 0.93, "", fontsize=15, weight="bold",
                                   family="monospace")
        self.status = self.fig.text(0.60, 0.86, "", fontsize=10, family="monospace",
                                    va="top")
        self.fig.text(0.60, 0.74, "events", fontsize=10, weight="bold")
        self.log = [self.fig.text(0.60, 0.70 - 0.045 * k, "", fontsize=9,
                                  family="monospace") for k in range(LOG_LINES)]
        self.fig.text(0.60, 0.03, f"{d.scenario.name}: {self.m} robots, dt = {d.dt:g} s",
                      fontsize=8, color="0.4")
        arrows = [] if self.heading is None else [self.heading]
        self._moving = [self.trails, self.slots, self.centroid, self.flashes, self.rings,
                        self.robots, self.off_view, *arrows, *self.labels, self.title]
        if self.physics is not None:
            self._moving = [self.image, self.title]
        self._panel = [self.status, *self.log]
        for artist in self._moving + self._panel:
            artist.set_animated(True)
        # the panel's pixels (below the title, above the footnote), pasted while unchanged
        self._panel_box = (slice(int(0.085 * h), int(0.93 * h)), slice(int(0.595 * w), w))
        self._background = None
        self._panel_text: tuple = ()
        self._panel_pixels = None

    def draw(self, row: int, speedup: int) -> np.ndarray:
        """The frame at recorded sample ``row`` as an (H, W, 4) uint8 RGBA image: the
        canvas's buffer, valid until the next call (copy it to keep it)."""
        r = self.r
        t = float(r.time[row])
        step = int(r.steps[row])
        xy = self.xy[row]
        excluded, faulty = self.story.excluded(step), self.story.faulty(t)
        state = self.story.states(step, t)
        colors = [COLORS[s] for s in state]
        if self.physics is not None:
            self.image.set_data(self.physics.render(row, state))
        lo, hi = self._view
        shown = np.clip(xy, lo, hi)
        away = np.any(shown != xy, axis=1)
        self.robots.set_offsets(xy)
        self.robots.set_facecolors(colors)
        self.robots.set_edgecolors(colors)
        self.off_view.set_offsets(shown[away].reshape(-1, 2))
        self.rings.set_offsets(xy[sorted(faulty - excluded)].reshape(-1, 2))
        first = int(np.searchsorted(r.time, t - TRAIL_S))
        self.trails.set_segments([self.xy[first:row + 1, p] for p in range(self.m)])
        self.trails.set_colors(colors)
        live = [p for p in range(self.m) if p not in excluded]
        self.slots.set_offsets(self.cen[row] + self.offsets[excluded][live])
        self.centroid.set_offsets(self.cen[row][None])
        flash = FLASH_S * speedup
        self.flashes.set_segments([[xy[e.who], xy[e.whom]] for e in self.events
                                   if e.kind in ("isolation", "false_alarm")
                                   and e.who != e.whom and t - flash <= e.time <= t])
        if self.heading is not None:
            h = r.heading[row]
            self.heading.set_offsets(xy)
            self.heading.set_UVC(np.cos(h), np.sin(h))
        mid = (lo + hi) / 2
        for p, label in enumerate(self.labels):
            label.xy = shown[p]
            if away[p]:   # inside the plane, on the side away from the edge it sits on
                far = float(np.linalg.norm(xy[p] - self.cen[row]))
                label.set_text(f"{r.ids[p]} ({far:.1f} m away)")
                right, top = shown[p] > mid
                label.xyann = (-8 if right else 8, -14 if top else 8)
                label.set_horizontalalignment("right" if right else "left")
            else:
                label.set_text(str(r.ids[p]))
                label.xyann = (5, 5)
                label.set_horizontalalignment("left")
        self.title.set_text(f"t = {t:7.2f} s   ({speedup}x)" if speedup > 1
                            else f"t = {t:7.2f} s   (real time)")
        team = [r.ids[p] for p in live]
        listed = ", ".join(map(str, team[:12])) + (", ..." if len(team) > 12 else "")
        self.status.set_text(f"team: {len(team)} robots [{listed}]\n"
                             f"faulty now: {[r.ids[p] for p in sorted(faulty)] or 'none'}")
        lines = _log_lines(self.events, t, self.m)
        for k, text in enumerate(self.log):
            if k < len(lines):
                body, kind = lines[k]
                text.set_text(body)
                text.set_color(COLORS["faulty"] if kind in ("fault", "false_alarm")
                               else "k" if kind == "exclusion" else "0.2")
                text.set_weight("bold" if kind in ("exclusion", "false_alarm") else "normal")
            else:
                text.set_text("")
        return self._render()

    def _render(self) -> np.ndarray:
        """The static background drawn once, the moving artists over it every frame, and
        the panel of status and events only when its text changed (text is what costs)."""
        canvas = self.fig.canvas
        if self._background is None:
            canvas.draw()
            self._background = canvas.copy_from_bbox(self.fig.bbox)
        canvas.restore_region(self._background)
        panel = tuple(a.get_text() + a.get_color() for a in self._panel)
        redraw = panel != self._panel_text
        for artist in self._moving + (self._panel if redraw else []):
            self.fig.draw_artist(artist)
        image = np.asarray(canvas.buffer_rgba())   # the canvas's own pixels, no copy
        rows, cols = self._panel_box
        if redraw:
            self._panel_text, self._panel_pixels = panel, image[rows, cols].copy()
        else:
            image[rows, cols] = self._panel_pixels
        return image


def animate(result, path: str | Path, max_video: float = MAX_VIDEO_S, fps: int = FPS,
            progress=None, physics: bool = False) -> Path:
    """Write ``path`` (mp4, H.264, :data:`SIZE`) of ``result``'s run: at most ``max_video``
    seconds of video at ``fps``; ``progress(done, total)`` after every frame; ``physics``:
    the MuJoCo engine's picture in place of the plane (a run on ``robot.plant =
    "mujoco"``: :mod:`~swarmftc.analysis.physics_view`). Written to a temporary file and
    renamed, so ``path`` is whole or absent."""
    av = import_from("video", "av", "swarmftc run --animate")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    speedup = speedup_for(float(result.time[-1]), max_video)
    rows = frame_rows(result.time, speedup, fps)
    scene = _Scene(result, physics)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp.mp4")
    try:
        with av.open(str(tmp), mode="w") as container:
            stream = container.add_stream("libx264", rate=fps)
            stream.width, stream.height = SIZE
            stream.pix_fmt = "yuv420p"
            stream.options = {"crf": "23", "preset": "veryfast"}
            for k, row in enumerate(rows):
                frame = av.VideoFrame.from_ndarray(scene.draw(int(row), speedup),
                                                   format="rgba")
                container.mux(stream.encode(frame))
                if progress:
                    progress(k + 1, len(rows))
            container.mux(stream.encode(None))
        os.replace(tmp, path)
    finally:
        plt.close(scene.fig)
        if scene.physics is not None:
            scene.physics.close()
        tmp.unlink(missing_ok=True)
    return path


def frame_strip(result, times, path: str | Path, scale: int = 2) -> Path:
    """Write ``path`` (PNG): the video's frames at run ``times`` (s) side by side, each
    shrunk by ``scale`` (pixel averaging): a still preview of the animation."""
    scene = _Scene(result)
    speedup = speedup_for(float(result.time[-1]))
    try:
        frames = []
        for t in times:
            row = min(int(np.searchsorted(result.time, t)), len(result.time) - 1)
            img = scene.draw(row, speedup)[..., :3].astype(float)
            h, w = (img.shape[0] // scale) * scale, (img.shape[1] // scale) * scale
            img = img[:h, :w].reshape(h // scale, scale, w // scale, scale, 3).mean((1, 3))
            frames.append(img.round().astype(np.uint8))
    finally:
        plt.close(scene.fig)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    plt.imsave(path, np.concatenate(frames, axis=1))
    return path


__all__ = ["FPS", "MAX_VIDEO_S", "Event", "animate", "frame_rows", "frame_strip",
           "speedup_for", "timeline"]
