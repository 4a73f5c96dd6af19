"""A run as ROS 2 topics: what the MCAP log (and a live view) carries, built from a
:class:`~swarmftc.sim.result.Result`.

Topics (``{id}``: a robot's ID):

- ``/robot_{id}/pose`` ``geometry_msgs/msg/PoseStamped`` at every recorded sample;
- ``/observer_{id}/residual_norm`` and ``/observer_{id}/threshold``
  ``std_msgs/msg/Float64MultiArray``, one entry per robot in roster order, every sample
  (plot ``/observer_1/residual_norm.data[1]`` against ``/observer_1/threshold.data[1]``);
- ``/team/markers`` ``visualization_msgs/msg/MarkerArray`` every :data:`SCENE_PERIOD`:
  the robots by state, their trails, the desired formation and centroid, ID labels;
- ``/diagnostics`` ``diagnostic_msgs/msg/DiagnosticArray`` every :data:`SCENE_PERIOD`: a
  status per robot, OK (in the team, isolated by nobody), WARN (isolated by some
  teammates), ERROR (excluded), STALE (no teammate tracks it any more);
- ``/rosout`` ``rcl_interfaces/msg/Log``: the design's warnings, each fault's start, each
  isolation (false alarms at ERROR), each exclusion.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from ..analysis.story import TeamStory
from . import ros2

SCENE_PERIOD = 0.1     # s between scene and diagnostics messages
TRAIL_S = 10.0         # s of trail
COLORS = {"healthy": "#1f77b4", "faulty": "#d62728", "excluded": "#9a9a9a"}


def _xyz(x: np.ndarray) -> np.ndarray:
    """Positions (..., n) as (..., 3)."""
    pad = [(0, 0)] * (x.ndim - 1) + [(0, 3 - x.shape[-1])]
    return np.pad(x[..., :3], pad)


def scene_rows(time: np.ndarray, period: float = SCENE_PERIOD) -> np.ndarray:
    """Recorded samples at which the scene is sent: the first at or after each multiple of
    ``period``."""
    want = np.arange(0.0, float(time[-1]) + 1e-9, period)
    return np.unique(np.clip(np.searchsorted(time, want - 1e-9), 0, len(time) - 1))


def team_messages(result) -> Iterator[tuple[float, str, str, object]]:
    """(time s, topic, ROS 2 type, message) of the whole run, in time order."""
    d = result.design
    ids, m, t = d.ids, d.m, result.time
    xyz = _xyz(result.x)
    cen = _xyz(d.centroid[result.steps])
    story = TeamStory(result)
    offsets = {ex: _xyz(d.plan(ex).offsets) for _, ex in story.rosters}
    scene = set(scene_rows(t).tolist())
    trail_rows = scene_rows(t)
    isolated: dict[int, set[int]] = {}
    events = list(story.events)
    warnings = [(0.0, "/rosout", ros2.LOG, ros2.log(0.0, ros2.LOG_WARN, "swarmftc.design", w))
                for w in d.warnings]   # as the summary reports them
    yield from warnings
    k = 0
    for r in range(len(t)):
        now = float(t[r])
        while k < len(events) and events[k].time <= now + 1e-9:
            e = events[k]
            k += 1
            if e.kind in ("isolation", "false_alarm") and e.who != e.whom:
                isolated.setdefault(e.whom, set()).add(e.who)
            level = {"false_alarm": ros2.LOG_ERROR, "exclusion": ros2.LOG_WARN,
                     "fault": ros2.LOG_WARN, "isolation": ros2.LOG_WARN}.get(e.kind,
                                                                          ros2.LOG_INFO)
            yield now, "/rosout", ros2.LOG, ros2.log(e.time, level, f"swarmftc.{e.kind}",
                                                     e.text)
        heading = result.heading[r] if result.heading is not None else np.zeros(m)
        for p, rid in enumerate(ids):
            yield now, f"/robot_{rid}/pose", ros2.POSE, ros2.pose_stamped(now, xyz[r, p],
                                                                           heading[p])
        seq = result.statistic is not None
        for i, rid in enumerate(ids):
            for topic, msg in observer_messages(
                    rid, result.r_norm[r, i], result.mu[r, i],
                    *((result.statistic[r, i], result.statistic_limit[r, i]) if seq else ())):
                yield now, topic, ros2.ARRAY, msg
        if r in scene:
            step = int(result.steps[r])
            states = story.states(step, now)
            yield now, "/team/markers", ros2.MARKERS, _scene(result, r, now, xyz, cen,
                                                            offsets[story.excluded(step)],
                                                            states, trail_rows)
            yield now, "/diagnostics", ros2.DIAGNOSTICS, _diagnostics(result, r, now, states,
                                                                      isolated)


def observer_messages(rid: int, residual, threshold, statistic=None, limit=None):
    """(topic, ``Float64MultiArray``) of observer ``rid``'s row at one sample: its residual
    norms and thresholds (m,), and a sequential test's statistic and ``log A`` if given
    (the run's and the live view's channels, :func:`topics`)."""
    out = [(f"/observer_{rid}/residual_norm", ros2.float_array(residual)),
           (f"/observer_{rid}/threshold", ros2.float_array(threshold))]
    if statistic is not None:   # the sequential tests (NaN: the thresholds decide)
        out += [(f"/observer_{rid}/test_statistic", ros2.float_array(statistic)),
                (f"/observer_{rid}/test_threshold", ros2.float_array(limit))]
    return out


def _scene(result, r, now, xyz, cen, offsets, states, trail_rows):
    live = [p for p, s in enumerate(states) if s != "excluded"]
    past = trail_rows[(trail_rows <= r) & (result.time[trail_rows] >= now - TRAIL_S)]
    trails = [xyz[np.append(past, r), p] for p in range(result.design.m)]
    return scene_message(now, result.design.ids, xyz[r], trails, cen[r],
                         cen[r] + offsets[live], states)


def scene_message(now: float, ids, xyz: np.ndarray, trails, centroid: np.ndarray,
                  slots: np.ndarray, states: list[str]):
    """``/team/markers`` at ``now`` s: robots (``xyz`` (m, 3) m) coloured by ``states``,
    ``trails`` ((K, 3) per robot), the desired ``centroid`` (3,) and formation ``slots``
    (k, 3), ID labels."""
    markers = [
        ros2.marker(now, "robots", 0, "SPHERE_LIST", xyz, scale=0.06,
                    colors=[ros2.color(COLORS[s]) for s in states]),
        ros2.marker(now, "formation", 0, "SPHERE_LIST", slots, rgb="#555555", scale=0.05),
        ros2.marker(now, "centroid", 0, "CUBE", (), rgb="#000000", scale=0.04,
                    pose=tuple(centroid)),
    ]
    for p, rid in enumerate(ids):
        pts = trails[p] if len(trails[p]) > 1 else np.vstack([xyz[p], xyz[p]])
        markers.append(ros2.marker(now, "trails", p, "LINE_STRIP", pts,
                                   rgb=COLORS[states[p]], scale=0.01))
        markers.append(ros2.marker(now, "labels", p, "TEXT_VIEW_FACING", (), rgb="#000000",
                                   scale=0.06, pose=tuple(xyz[p] + [0, 0, 0.08]),
                                   text=str(rid)))
    return ros2.marker_array(markers)


def _diagnostics(result, r, now, states, isolated):
    tracked = np.ones(result.design.m, bool)   # robots whose residuals were not recorded
    tracked[result.residual_robots] = np.isfinite(result.r_norm[r]).any(axis=0)
    return diagnostics_message(now, result.design.ids, states, isolated, ~tracked,
                               "no teammate tracks it")


def diagnostics_message(now: float, ids, states: list[str], isolated: dict[int, set[int]],
                        stale, why_stale: str):
    """``/diagnostics`` at ``now``: per robot OK, WARN (``isolated[p]``: observers that
    isolated it), ERROR (excluded) or STALE (``stale[p]``, for ``why_stale``)."""
    out = []
    for p, rid in enumerate(ids):
        by = sorted(ids[i] for i in isolated.get(p, ()))
        if states[p] == "excluded":
            level, text = ros2.ERROR, "excluded by the team"
        elif stale[p]:
            level, text = ros2.STALE, why_stale
        elif by:
            level, text = ros2.WARN, f"isolated by {len(by)} teammate(s)"
        else:
            level, text = ros2.OK, "in the team"
        out.append((f"swarmftc/robot_{rid}", level, text,
                    {"isolated_by": by, "fault_active": states[p] == "faulty",
                     "state": states[p]}))
    return ros2.diagnostic_array(now, out)


def topics(result_or_ids, statistics: bool | None = None) -> dict[str, str]:
    """Topic -> ROS 2 type of every channel of a run (a Result, or the robot IDs);
    ``statistics``: with the sequential tests' channels (default: if the Result has
    them)."""
    ids = getattr(getattr(result_or_ids, "design", None), "ids", result_or_ids)
    if statistics is None:
        statistics = getattr(result_or_ids, "statistic", None) is not None
    out = {f"/robot_{i}/pose": ros2.POSE for i in ids}
    for i in ids:
        out[f"/observer_{i}/residual_norm"] = ros2.ARRAY
        out[f"/observer_{i}/threshold"] = ros2.ARRAY
        if statistics:
            out[f"/observer_{i}/test_statistic"] = ros2.ARRAY
            out[f"/observer_{i}/test_threshold"] = ros2.ARRAY
    out.update({"/team/markers": ros2.MARKERS, "/diagnostics": ros2.DIAGNOSTICS,
                "/rosout": ros2.LOG})
    return out


__all__ = ["SCENE_PERIOD", "diagnostics_message", "observer_messages", "scene_message",
           "scene_rows", "team_messages", "topics"]
