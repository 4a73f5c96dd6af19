"""``run.mcap`` (issue 16, items 5 and 6): ROS 2 types in CDR, read back with the mcap
reader and checked against ``timeseries.nc``, ``summary.json`` and the run's events."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import swarmftc
from conftest import shortened
from swarmftc.analysis.story import timeline
from swarmftc.mcaplog import read_mcap, ros2, topics
from swarmftc.mcaplog.team import scene_rows

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def logged(tmp_path_factory):
    """The paper's scenario shortened to 12 s (robot 2 faulty from 3 s), with run.mcap."""
    sc = shortened(ROOT / "scenarios" / "paper.toml")
    result = swarmftc.simulate(sc)
    out = tmp_path_factory.mktemp("mcap")
    swarmftc.write_outputs(result, out, figures=False, mcap=True)
    return result, out, read_mcap(out / "run.mcap")


def test_channels_schemas_and_encodings(logged):
    from mcap.reader import make_reader

    result, out, (channels, _, _) = logged
    assert channels == topics(result)
    with open(out / "run.mcap", "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
    assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
    pose = next(s for s in summary.schemas.values() if s.name == ros2.POSE)
    assert pose.data.decode().startswith("std_msgs/Header header\ngeometry_msgs/Pose pose")


def test_counts(logged):
    result, _, (_, messages, _) = logged
    count: dict[str, int] = {}
    for topic, _, _ in messages:
        count[topic] = count.get(topic, 0) + 1
    samples, scenes = len(result.time), len(scene_rows(result.time))
    for rid in result.ids:
        assert count[f"/robot_{rid}/pose"] == samples
        assert count[f"/observer_{rid}/residual_norm"] == samples
        assert count[f"/observer_{rid}/threshold"] == samples
    assert count["/team/markers"] == count["/diagnostics"] == scenes == 121
    warnings = result.summary()["warnings"]
    assert count["/rosout"] == len(timeline(result)) + len(warnings)


def test_values_equal_the_time_series(logged):
    import xarray as xr

    result, out, (_, messages, _) = logged
    with xr.open_dataset(out / "timeseries.nc", engine="scipy") as ds:
        position = ds["position"].values
        residual = ds["residual_norm"].values
        threshold = ds["threshold"].values
        t = ds["time"].values
    row_of = {round(float(x) * 1e9): k for k, x in enumerate(t)}
    ids = list(result.ids)
    seen = 0
    for topic, ns, msg in messages:
        r = row_of.get(ns)
        if topic.endswith("/pose"):
            p = ids.index(int(topic.split("_")[1].split("/")[0]))
            assert (msg.pose.position.x, msg.pose.position.y, msg.pose.position.z) == (
                position[r, p, 0], position[r, p, 1], 0.0)
            assert msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9 == pytest.approx(
                t[r], abs=1e-9)
            seen += 1
        elif topic.endswith("/residual_norm") or topic.endswith("/threshold"):
            i = ids.index(int(topic.split("_")[1].split("/")[0]))
            want = (residual if topic.endswith("/residual_norm") else threshold)[r, i]
            np.testing.assert_array_equal(msg.data, want)
            assert msg.layout.dim[0].label == "robot" and msg.layout.dim[0].size == len(ids)
            seen += 1
    assert seen == 3 * len(ids) * len(t)


def test_events_diagnostics_and_metadata(logged):
    result, out, (_, messages, metadata) = logged
    summary = json.loads((out / "summary.json").read_text())
    logs = [(ns, m) for topic, ns, m in messages if topic == "/rosout"]
    isolations = [m.msg for _, m in logs if m.name == "swarmftc.isolation"]
    assert isolations == [f"robot {d['observer']} isolates "
                          + ("itself" if d["observer"] == d["robot"] else f"robot {d['robot']}")
                          for d in summary["detections"]]
    assert all(m.level == ros2.LOG_WARN for _, m in logs if m.name == "swarmftc.isolation")
    [fault] = [m for _, m in logs if m.name == "swarmftc.fault"]
    assert (fault.stamp.sec, fault.stamp.nanosec) == (3, 0)
    excluded_at = summary["exclusions"][0]["time"]
    first_iso = min(d["time"] for d in summary["detections"] if d["observer"] != 2)

    def level_of_robot_2(t: float) -> int:
        diag = [m for topic, ns, m in messages if topic == "/diagnostics" and ns <= t * 1e9]
        [status] = [s for s in diag[-1].status if s.name == "swarmftc/robot_2"]
        return status.level

    assert level_of_robot_2(2.9) == ros2.OK
    assert level_of_robot_2(math.ceil(first_iso * 10) / 10 + 0.1) == ros2.WARN
    assert level_of_robot_2(excluded_at + 0.2) == ros2.ERROR
    assert json.loads(metadata["summary"]["json"]) == summary
    assert json.loads(metadata["scenario"]["json"])["name"] == result.design.scenario.name
    scene = [m for topic, _, m in messages if topic == "/team/markers"][-1]
    robots = next(mk for mk in scene.markers if mk.ns == "robots")
    gray = ros2.color("#9a9a9a")
    p = list(result.ids).index(2)
    got = (robots.colors[p].r, robots.colors[p].g, robots.colors[p].b)
    assert got == pytest.approx((gray.r, gray.g, gray.b), abs=1e-6)   # ColorRGBA: float32


def test_a_sequential_test_logs_its_statistic(tmp_path):
    """With fdi.test = "glr" the statistic and log A go out as two more arrays per
    observer, equal to timeseries.nc's (NaN until the test decides, at 23.4 s)."""
    import xarray as xr

    sc = swarmftc.load_scenario(ROOT / "scenarios" / "paper.toml").replace(
        fdi={"test": "glr"}, faults=[], sim={"duration": 26.0, "record_every": 50})
    result = swarmftc.simulate(sc)
    swarmftc.write_outputs(result, tmp_path, figures=False, mcap=True)
    channels, messages, _ = read_mcap(tmp_path / "run.mcap")
    assert channels == topics(result) and "/observer_3/test_threshold" in channels
    with xr.open_dataset(tmp_path / "timeseries.nc", engine="scipy") as ds:
        stat, limit = ds["test_statistic"].values, ds["test_threshold"].values
        t = ds["time"].values
    row_of = {round(float(x) * 1e9): k for k, x in enumerate(t)}
    ids, seen = list(result.ids), 0
    for topic, ns, msg in messages:
        if topic.endswith("/test_statistic") or topic.endswith("/test_threshold"):
            i = ids.index(int(topic.split("_")[1].split("/")[0]))
            want = (stat if topic.endswith("/test_statistic") else limit)[row_of[ns], i]
            np.testing.assert_array_equal(msg.data, want)
            seen += 1
    assert seen == 2 * len(ids) * len(row_of)
    assert np.isnan(stat[t < 23.3]).all() and np.isfinite(stat[t > 23.5]).all()
    assert (stat[t > 23.5] < limit[t > 23.5]).all()   # fault-free: under log A = 23.1
