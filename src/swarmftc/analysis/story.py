"""What happened to a team, in time: its events (faults, isolations, exclusions) and each
robot's state at any recorded sample. The animation and the MCAP log tell the same story
from this one module."""

from __future__ import annotations

from dataclasses import dataclass

STATES = ("healthy", "faulty", "excluded")


@dataclass(frozen=True)
class Event:
    """Something the video's log shows from ``time`` (s) on: ``kind`` one of ``fault``,
    ``fault_end``, ``isolation``, ``false_alarm``, ``exclusion``, ``recovery``; ``who`` the
    observer's roster position (or -1), ``whom`` the robot's, ``subject`` its name."""

    time: float
    kind: str
    text: str
    who: int = -1
    whom: int = -1
    subject: str = ""


def timeline(result) -> list[Event]:
    """The run's events in time order (first isolation of each robot by each observer)."""
    ids, dt = result.ids, result.design.dt
    events = []
    for f, p in zip(result.faults, result.fault_positions):
        name = f"robot {ids[p]}"
        events.append(Event(f.start, "fault", f"fault on {name} starts ({f.kind})", whom=p,
                            subject=name))
        if f.end is not None:
            events.append(Event(f.end, "fault_end", f"fault on {name} ends", whom=p,
                                subject=name))
    seen = set()
    for step, i, l in result.isolations:
        if (i, l) in seen:
            continue
        seen.add((i, l))
        false = result._fault_start(l, step) is None
        what = "itself" if i == l else f"robot {ids[l]}"
        text = f"robot {ids[i]} isolates {what}" + ("  (FALSE ALARM)" if false else "")
        events.append(Event(round(step * dt, 10), "false_alarm" if false else "isolation",
                            text, i, l, f"robot {ids[l]}"))
    for step, i, l in result.recoveries:
        events.append(Event(round(step * dt, 10), "recovery",
                            f"robot {ids[i]} clears robot {ids[l]}", i, l, f"robot {ids[l]}"))
    for e in result.exclusions_steps:
        name = f"robot {ids[e['position']]}"
        events.append(Event(round(e["step"] * dt, 10), "exclusion",
                            f"team excludes {name}; the rest re-form", whom=e["position"],
                            subject=name))
    order = {"fault": 0, "fault_end": 1, "isolation": 2, "false_alarm": 2, "recovery": 3,
             "exclusion": 4}
    return sorted(events, key=lambda e: (e.time, order[e.kind]))


def _team_roster(result) -> list[tuple[int, frozenset[int]]]:
    """(from step, excluded positions) of the team's roster over the run."""
    out, gone = [(0, frozenset())], set()
    for e in sorted(result.exclusions_steps, key=lambda e: e["step"]):
        gone.add(e["position"])
        out.append((e["step"], frozenset(gone)))
    return out


class TeamStory:
    """Each robot's state over a run: ``excluded(step)`` (the team's roster),
    ``faulty(t)`` (robots whose fault is active) and ``states(step, t)``."""

    def __init__(self, result):
        self.result = result
        self.events = timeline(result)
        self.rosters = _team_roster(result)
        self.faults = [(f.start, f.end, p) for f, p in zip(result.faults,
                                                              result.fault_positions)]

    def excluded(self, step: int) -> frozenset[int]:
        """Roster positions the team has excluded by ``step``."""
        ex: frozenset[int] = frozenset()
        for start, gone in self.rosters:
            if step >= start:
                ex = gone
        return ex

    def faulty(self, t: float) -> set[int]:
        """Positions of robots whose fault is active at ``t`` s."""
        return {p for start, end, p in self.faults
                if t >= start - 1e-9 and (end is None or t < end)}

    def states(self, step: int, t: float) -> list[str]:
        """``"excluded"``, ``"faulty"`` or ``"healthy"`` per roster position."""
        excluded, faulty = self.excluded(step), self.faulty(t)
        return ["excluded" if p in excluded else "faulty" if p in faulty else "healthy"
                for p in range(self.result.m)]


__all__ = ["STATES", "Event", "TeamStory", "timeline"]
