"""The live run on a Foxglove WebSocket (``swarmftc launch --foxglove PORT``): the same
ROS 2 topics as ``run.mcap`` (:mod:`~swarmftc.mcaplog.team`), read while the team runs
from the robots' live records (:mod:`~swarmftc.runtime.robot_record`) and served on
loopback by the Foxglove SDK's server (protocol ``foxglove.websocket.v1``) every
:data:`PERIOD`.

What a live view knows is what the robots know: a robot's pose is its own latest
measurement, its observer's residual norms and thresholds are its own latest row, the
isolations and resizes are those its live log lists. A robot whose record has not advanced
for :data:`STALE_S` is STALE in ``/diagnostics``.
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import numpy as np

from ..extras import import_from
from . import ros2
from .team import (
    SCENE_PERIOD,
    TRAIL_S,
    _xyz,
    diagnostics_message,
    observer_messages,
    scene_message,
    topics,
)

PERIOD = SCENE_PERIOD   # s between updates
STALE_S = 1.0           # s without a new row before a robot is STALE


class _Tail:
    """One robot's live record, reopened when its process changes (a restart)."""

    def __init__(self, work: Path, rid: int):
        self.work, self.rid = work, rid
        self.path: Path | None = None
        self.rows = None
        self.cursor = -1          # newest row written
        self.moved_at = time.monotonic()
        self.events: list = []
        self.resizes: list = []

    def poll(self) -> None:
        files = sorted(self.work.glob(f"robot-{self.rid}.live-*.npy"),
                       key=lambda p: p.stat().st_mtime if p.exists() else 0.0)
        if files and files[-1] != self.path:
            try:
                self.rows = np.load(files[-1], mmap_mode="r")
                self.path = files[-1]
            except (OSError, ValueError):
                return   # being created
        if self.rows is None:
            return
        k = self.cursor
        while k + 1 < len(self.rows) and self.rows["meas_step"][k + 1] >= 0:
            k += 1
        if k != self.cursor:
            self.cursor, self.moved_at = k, time.monotonic()
        try:
            small = json.loads(self.path.with_suffix(".json").read_text())
            self.events, self.resizes = small.get("events", []), small.get("resizes", [])
        except (OSError, ValueError, AttributeError):
            pass   # not written yet, or being replaced


class LiveView:
    """Serve a launched team's live records (``work``: its ``runtime`` directory) on
    ``ws://host:port``; :meth:`start`, then :meth:`stop` when the run ends."""

    def __init__(self, design, work: str | Path, port: int, host: str = "127.0.0.1"):
        self.design, self.work, self.port, self.host = design, Path(work), port, host
        self.tails = [_Tail(self.work, rid) for rid in design.ids]
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._server = None
        self.sent = 0
        self._trails: list[list[np.ndarray]] = [[] for _ in design.ids]
        self._told: set[tuple] = set()   # events already sent to /rosout

    def start(self) -> LiveView:
        fox = import_from("foxglove", "foxglove", "swarmftc launch --foxglove")
        self._ctx = fox.Context()
        try:
            self._server = fox.start_server(name="swarmftc", host=self.host, port=self.port,
                                            context=self._ctx)
        except RuntimeError as exc:   # the SDK's FoxgloveError, e.g. the port is taken
            from ..errors import ScenarioError

            raise ScenarioError("<command line>", "--foxglove", self.port,
                                "a free TCP port on this machine", str(exc)) from None
        self._channels = {
            topic: fox.Channel(topic, schema=fox.Schema(name=kind, encoding="ros2msg",
                                                        data=ros2.schema_text(kind).encode()),
                               message_encoding="cdr", context=self._ctx)
            for topic, kind in topics(self.design.ids, self.design.detectors.active).items()}
        self._thread = threading.Thread(target=self._run, name="foxglove-live", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)
        if self._server is not None:
            self._server.stop()
            self._server = None

    def _send(self, topic: str, kind: str, msg) -> None:
        self._channels[topic].log(ros2.encode(msg, kind), log_time=time.time_ns())
        self.sent += 1

    def _run(self) -> None:
        while not self._stop.wait(PERIOD):
            try:
                self.update()
            except Exception:   # a half-written record: the next period reads it again
                import logging

                logging.getLogger(__name__).debug("live view update failed", exc_info=True)

    def update(self) -> None:
        """Read every robot's record once and send what is new."""
        d = self.design
        ids, m = d.ids, d.m
        for tail in self.tails:
            tail.poll()
        ready = [t for t in self.tails if t.cursor >= 0]
        if not ready:
            return
        step = min(t.cursor for t in ready)
        now = step * d.dt
        xyz = np.zeros((m, 3))
        stale = np.zeros(m, bool)
        for p, tail in enumerate(self.tails):
            if tail.cursor < 0:
                stale[p] = True
                continue
            row = tail.rows[tail.cursor]
            xyz[p] = _xyz(np.asarray(row["meas_used"], dtype=float))
            stale[p] = time.monotonic() - tail.moved_at > STALE_S
            self._send(f"/robot_{ids[p]}/pose", ros2.POSE,
                       ros2.pose_stamped(tail.cursor * d.dt, xyz[p]))
            seq = (row["statistic"], row["statistic_limit"]) if d.detectors.active else ()
            for topic, msg in observer_messages(ids[p], row["r_norm"], row["mu"], *seq):
                self._send(topic, ros2.ARRAY, msg)
            trail = self._trails[p]
            trail.append(np.r_[xyz[p], now])
            while trail and trail[0][3] < now - TRAIL_S:
                trail.pop(0)
        isolated: dict[int, set[int]] = {}
        dropped: dict[int, set[int]] = {}
        for tail in self.tails:
            for s, i, l, kind in tail.events:
                if kind == 0 and i != l:
                    isolated.setdefault(l, set()).add(i)
                told = (i, l) if kind == 0 else (s, i, l)   # first isolation; each recovery
                if told not in self._told:
                    self._told.add(told)
                    whom = "itself" if i == l else f"robot {ids[l]}"
                    text = f"robot {ids[i]} {'isolates' if kind == 0 else 'clears'} {whom}"
                    self._send("/rosout", ros2.LOG, ros2.log(
                        s * d.dt, ros2.LOG_WARN if kind == 0 else ros2.LOG_INFO,
                        "swarmftc.isolation" if kind == 0 else "swarmftc.recovery", text))
            for _, i, l in tail.resizes:
                dropped.setdefault(l, set()).add(i)
        # excluded: dropped by every robot that has not itself been dropped by another
        excluded = {l for l, by in dropped.items()
                    if by and by >= {p for p in range(m) if p not in dropped and p != l}}
        faulty = {d.topology.position(f.robot) for f in d.scenario.faults
                  if now >= f.start and (f.end is None or now < f.end)}
        states = ["excluded" if p in excluded else "faulty" if p in faulty else "healthy"
                  for p in range(m)]
        live = [p for p in range(m) if p not in excluded]
        cen = _xyz(d.centroid[min(step, len(d.centroid) - 1)])
        slots = cen + _xyz(d.plan(frozenset(excluded)).offsets)[live]
        trails = [np.array([q[:3] for q in tr]) if tr else xyz[p:p + 1]
                  for p, tr in enumerate(self._trails)]
        self._send("/team/markers", ros2.MARKERS,
                   scene_message(now, ids, xyz, trails, cen, slots, states))
        self._send("/diagnostics", ros2.DIAGNOSTICS,
                   diagnostics_message(now, ids, states, isolated, stale,
                                       f"no new period for {STALE_S:g} s"))


__all__ = ["PERIOD", "STALE_S", "LiveView"]
