"""The run's animation (issue 16, item 3): frame timing, the events it shows, and the video
holding the frames drawn."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import swarmftc
from conftest import shortened
from swarmftc.analysis import animation
from swarmftc.analysis.animation import (
    COLORS,
    FPS,
    MAX_VIDEO_S,
    Event,
    _log_lines,
    _Scene,
    frame_rows,
    speedup_for,
    timeline,
)

NICE = sorted({k * 10**e for k in (1, 2, 5) for e in range(0, 8)})


@given(st.floats(min_value=1e-3, max_value=1e7))
@settings(max_examples=200, deadline=None)
def test_speedup_is_the_smallest_nice_value_that_fits(duration):
    s = speedup_for(duration)
    assert s in NICE
    assert duration / s <= MAX_VIDEO_S * (1 + 1e-12)
    smaller = [v for v in NICE if v < s]
    if smaller:
        assert duration / smaller[-1] > MAX_VIDEO_S


@given(st.floats(min_value=0.05, max_value=5000.0), st.sampled_from([0.01, 0.05, 0.1, 1.0]))
@settings(max_examples=100, deadline=None)
def test_frames_follow_the_run_clock(duration, every):
    time = np.arange(0.0, duration + 1e-9, every)
    speedup = speedup_for(float(time[-1]))
    rows = frame_rows(time, speedup)
    want = np.arange(len(rows)) * speedup / FPS
    assert len(rows) == math.floor(time[-1] * FPS / speedup + 1e-9) + 1
    assert len(rows) / FPS <= MAX_VIDEO_S + 1 / FPS
    assert np.all(np.abs(time[rows] - want) <= every / 2 + 1e-9)
    assert np.all(np.diff(rows) >= 0)


def test_timeline_of_the_paper_run(paper_result):
    r = paper_result
    events = timeline(r)
    assert [e.time for e in events] == sorted(e.time for e in events)
    assert events[0] == Event(60.0, "fault", "fault on robot 2 starts (constant)", -1,
                              r.design.topology.position(2), "robot 2")
    isolations = [(r.ids[e.who], r.ids[e.whom], e.time) for e in events
                  if e.kind == "isolation"]
    assert isolations == [(d["observer"], d["robot"], d["time"]) for d in r.detections]
    assert not [e for e in events if e.kind == "false_alarm"]
    excl = [e for e in events if e.kind == "exclusion"]
    assert [(r.ids[e.whom], e.time) for e in excl] == [(x["robot"], x["time"])
                                                       for x in r.exclusions]
    assert events[-1].kind == "exclusion"


def test_large_teams_log_one_line_per_isolated_robot():
    events = [Event(1.0, "fault", "fault on robot 7 starts (constant)", whom=6,
                    subject="robot 7")]
    events += [Event(1.1 + 0.01 * k, "isolation", f"robot {k + 1} isolates robot 7", k, 6,
                     "robot 7") for k in range(30) if k != 6]
    events += [Event(2.0, "false_alarm", "robot 1 isolates robot 3  (FALSE ALARM)", 0, 2,
                     "robot 3")]
    lines = _log_lines(events, 1.5, 40)
    assert [text for text, _ in lines] == ["    1.00 s  fault on robot 7 starts (constant)",
                                           "    1.10 s  robot 7 isolated by 29 teammates"]
    lines = _log_lines(events, 5.0, 40)
    assert lines[-1] == ("    2.00 s  robot 3 isolated by 1 teammates  (FALSE ALARM)",
                         "false_alarm")
    assert len(_log_lines(events, 5.0, 8)) == animation.LOG_LINES   # small: every one


@pytest.fixture(scope="module")
def short_result():
    """The paper's scenario shortened: robot 2 faulty from 3 s, excluded by about 9 s."""
    sc = shortened("scenarios/paper.toml")
    result = swarmftc.simulate(sc)
    assert result.exclusions and result.exclusions[0]["time"] < 11.0
    return result


def _pixel(scene, row: int, robot_pos: int) -> tuple[int, int]:
    """(row, column) of a robot's marker centre in the frame image."""
    x, y = scene.ax.transData.transform(scene.xy[row, robot_pos])
    return round(animation.SIZE[1] - y), round(x)


def _color_near(image: np.ndarray, at: tuple[int, int], color: str, radius: int = 3) -> bool:
    rgb = np.array([int(color[k:k + 2], 16) for k in (1, 3, 5)])
    r, c = at
    patch = image[r - radius:r + radius + 1, c - radius:c + radius + 1].astype(int)
    return bool(np.any(np.all(np.abs(patch - rgb) <= 40, axis=-1)))


def test_each_robot_is_drawn_in_its_state(short_result):
    r = short_result
    scene = _Scene(r)
    p = r.design.topology.position(2)
    t_r = r.exclusions[0]["time"]
    for t, state in ((2.0, "healthy"), (4.0, "faulty"), (t_r, "excluded")):
        row = int(np.searchsorted(r.time, t))
        image = scene.draw(row, 1)[..., :3]
        at = _pixel(scene, row, p)
        assert _color_near(image, at, COLORS[state]), (t, state)
        others = {"healthy", "faulty", "excluded"} - {state}
        assert not any(_color_near(image, at, COLORS[o], radius=1) for o in others)
    row = len(r.time) - 1   # robot 2 has run off the plane: a diamond on the edge
    image = scene.draw(row, 1)[..., :3]
    for q in range(r.m):
        if q != p:
            assert _color_near(image, _pixel(scene, row, q), COLORS["healthy"])
    lo, hi = scene._view
    edge = np.clip(scene.xy[row, p], lo, hi)
    assert not np.array_equal(edge, scene.xy[row, p])
    np.testing.assert_allclose(scene.off_view.get_offsets(), [edge])
    far = np.linalg.norm(scene.xy[row, p] - scene.cen[row])
    assert scene.labels[p].get_text() == f"2 ({far:.1f} m away)"


def test_blitted_frames_equal_a_full_draw(short_result):
    r = short_result
    fast, full = _Scene(r), _Scene(r)
    for artist in full._moving + full._panel:
        artist.set_animated(False)
    for t in (1.0, 3.5, 10.5):
        row = int(np.searchsorted(r.time, t))
        image = fast.draw(row, 1)[..., :3].astype(int)
        full.draw(row, 1)
        full.fig.canvas.draw()
        ref = np.asarray(full.fig.canvas.buffer_rgba())[..., :3].astype(int)
        assert (np.abs(ref - image) > 30).mean() < 1e-4, t


def test_animation_file_holds_the_frames(short_result, tmp_path):
    av = pytest.importorskip("av")
    r = short_result
    path = animation.animate(r, tmp_path / "animation.mp4")
    assert not list(tmp_path.glob(".*tmp*"))
    rows = frame_rows(r.time, 1)
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        assert (stream.width, stream.height) == animation.SIZE
        frames = [f.to_ndarray(format="rgb24") for f in container.decode(stream)]
    assert len(frames) == len(rows) == 12 * FPS + 1
    scene = _Scene(r)
    for k in (0, 100, len(rows) - 1):
        drawn = scene.draw(int(rows[k]), 1)[..., :3].astype(int)
        assert np.abs(frames[k].astype(int) - drawn).mean() < 2.0, k


def test_unicycles_animate_with_their_headings(tmp_path):
    """Wheeled robots draw a heading arrow per robot (a unicycle run once crashed here)."""
    sc = shortened("scenarios/paper_unicycle.toml", 4.0, 2.0)
    r = swarmftc.simulate(sc)
    scene = _Scene(r)
    row = len(r.time) - 1
    scene.draw(row, 1)
    np.testing.assert_allclose(scene.heading.U, np.cos(r.heading[row]))
    np.testing.assert_allclose(scene.heading.V, np.sin(r.heading[row]))
    assert animation.animate(r, tmp_path / "a.mp4").stat().st_size > 10_000


def test_physics_view_shows_the_engine(tmp_path):
    """``--animate --physics-view`` on a MuJoCo run: the chassis of robot 2 turns red when
    its fault starts; the frames are the engine's picture, not the plane."""
    import subprocess
    import sys

    av = pytest.importorskip("av")
    pytest.importorskip("mujoco")
    text = open("scenarios/paper_mujoco.toml").read()
    path = tmp_path / "mj.toml"
    path.write_text(text.replace("duration = 120.0", "duration = 5.0")
                    .replace("start = 60.0", "start = 2.0"))
    proc = subprocess.run([sys.executable, "-m", "swarmftc.cli", "run", str(path), "--out",
                           str(tmp_path / "out"), "--animate", "--physics-view",
                           "--no-figures", "--quiet"], capture_output=True, text=True,
                          timeout=600)
    if proc.returncode == 2 and "offscreen OpenGL" in proc.stderr:
        pytest.skip(proc.stderr.strip())   # no libEGL here
    assert proc.returncode == 0, proc.stderr
    with av.open(str(tmp_path / "out" / "animation.mp4")) as container:
        frames = [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
    assert len(frames) == 5 * FPS + 1
    plane = (slice(int(0.1 * 720), int(0.9 * 720)), slice(int(0.06 * 1280), int(0.57 * 1280)))

    def red(img):
        p = img[plane].astype(int)
        return int(((p[..., 0] > 90) & (p[..., 1] < 50) & (p[..., 2] < 50)).sum())

    assert red(frames[FPS]) == 0            # 1 s: every chassis blue
    assert red(frames[3 * FPS]) > 200       # 3 s: robot 2's chassis red
    # the engine's floor, not the plane's white background
    assert frames[FPS][plane].mean() < 150
