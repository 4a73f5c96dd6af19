"""One flat row of metrics per trial (the columns of a sweep's ``trials.parquet``).

Times in s, errors in m. The first fault of the trial is "the" fault of the row; columns
that need a fault are NaN without one. ``fa_*`` columns count false alarms in the
time at risk (until the first fault or the first false alarm), for rates per robot-hour.
"""

from __future__ import annotations

import math

import numpy as np

FORMATION_OK = 0.02  # m: the formation counts as recovered below this error


def trial_row(result) -> dict:
    """Metrics of one :class:`~swarmftc.sim.result.Result`."""
    d = result.design
    dt = d.dt
    faults = sorted(result.faults, key=lambda f: f.start)
    duration = d.n_steps * dt
    err = result.errors
    row: dict = {
        "status": "ok" if np.all(np.isfinite(result.x[-1])) else "diverged",
        "n_faults": len(faults),
        "fault_robot": math.nan, "fault_start": math.nan, "fault_kind": "",
        "fault_size": math.nan,
        "detected_by": 0, "healthy_observers": 0, "all_detected": False,
        "delay_min": math.nan, "delay_median": math.nan, "delay_max": math.nan,
        "resize_time": math.nan, "recovery_time": math.nan,
    }
    # time at risk for the false-alarm rate: from the start to the first fault or the first
    # false alarm (counted). After a false alarm the observer excludes a healthy teammate
    # and the team is no longer consistent: later alarms are consequences, not new events.
    window = faults[0].start if faults else duration
    first_fa = min((f["time"] for f in result.false_alarms), default=math.inf)
    row["false_alarms"] = len(result.false_alarms)
    row["first_false_alarm"] = first_fa if first_fa < math.inf else math.nan
    row["fa_window_false_alarms"] = int(first_fa < window)
    row["fa_window_robot_hours"] = d.m * min(window, first_fa) / 3600.0
    row["missed_detections"] = len(result.missed_detections())
    if faults:
        f = faults[0]
        faulty_ids = {g.robot for g in faults}
        healthy = [i for i in d.ids if i not in faulty_ids]
        found = {x["observer"]: x["time"] for x in result.detections if x["robot"] == f.robot}
        delays = np.array([found[o] - f.start for o in healthy if o in found])
        row.update({
            "fault_robot": f.robot, "fault_start": f.start, "fault_kind": f.kind,
            "fault_size": float(np.linalg.norm(f.value)) if hasattr(f, "value") else math.nan,
            "detected_by": len(delays), "healthy_observers": len(healthy),
            "all_detected": len(delays) == len(healthy),
        })
        if len(delays):
            row.update({"delay_min": float(delays.min()),
                        "delay_median": float(np.median(delays)),
                        "delay_max": float(delays.max())})
        t_r = next((e["time"] for e in result.exclusions if e["robot"] == f.robot), None)
        if t_r is not None:
            row["resize_time"] = t_r
            after = result.time >= t_r
            bad = after & (err["formation"] >= FORMATION_OK)
            if not err["formation"][-1] >= FORMATION_OK:
                last_bad = result.time[bad].max() if bad.any() else t_r
                row["recovery_time"] = float(last_bad - t_r)
    row["peak_formation_error"] = float(np.nanmax(err["formation"][result.time > 10.0])
                                        if (result.time > 10.0).any() else np.nan)
    row["final_formation_error"] = float(err["formation"][-1])
    row["final_centroid_error"] = float(err["centroid"][-1])
    row["final_estimation_error"] = float(err["estimation"][-1])
    row["final_team_size"] = len(result.final_team())
    row.update(_robot_columns(result))
    return row


def _robot_columns(result) -> dict:
    """Wheeled robots and ``[safety]``: periods with a wheel clipped, the closest two robots
    came (m, excluded ones included), intervals closer than ``min_distance`` and periods
    without a safe command; NaN where they do not apply (the single integrator without
    ``[safety]``: pairwise distances cost O(samples m^2))."""
    sc = result.design.scenario
    wheeled, safe = sc.robot.model != "single_integrator", sc.safety is not None
    row = {"clipped_periods": math.nan, "closest_any": math.nan, "collisions": math.nan,
           "filtered_periods": math.nan, "infeasible_periods": math.nan}
    if result.clipped is not None:
        row["clipped_periods"] = int(result.clipped.sum())
    if wheeled or safe:
        closest = result.closest_approach(live_only=False)[0]
        row["closest_any"] = math.nan if closest is None else closest
    if safe:
        row["collisions"] = len(result.collisions())
        if result.avoidance is not None:
            row["filtered_periods"] = int(result.avoidance[:, 0].sum())
            row["infeasible_periods"] = int(result.avoidance[:, 1].sum())
    return row
