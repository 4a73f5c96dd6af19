"""What ``swarmftc check`` prints and the summary's notes: the analysis of a design.

Nothing here is needed at run time (:mod:`swarmftc.design` holds what every robot uses:
rosters, plans, thresholds and ``Delta_d_max``); this module reads a
:class:`~swarmftc.design.TeamDesign` and reports on it in numbers and in words.
"""

from __future__ import annotations

import math

import numpy as np

from .core import thresholds as th
from .errors import ScenarioError
from .faults import magnitude, start_step
from .validation import stability_limits


def design_report(design, information: bool = False) -> dict:
    """The analysis ``swarmftc check`` prints (no simulation); ``information``: each
    constant fault's information bound on detection delay too (``_information_bound``)."""
    sc = design.scenario
    fdi = sc.fdi
    exact, gersh = stability_limits(design.topology, design.ko, [f.robot for f in sc.faults],
                                    design.dt)
    splitting = set(design.topology.splitting_exclusions())
    thr = design.threshold_set()
    own = np.diag(thr.steady)
    others = thr.steady[~np.eye(design.m, dtype=bool)]
    lam = design.paper_lambda
    rep: dict = {
        "scenario": sc.name,
        "robots": list(design.ids),
        "dim": design.dim,
        "graph": {
            "kind": sc.graph.kind,
            "edges": len(sc.edges),
            "strongly_connected": True,
            "in_degrees": dict(zip(design.ids, map(int, design.topology.in_degrees()))),
            "exclusion_keeps_team_connected": {r: r not in splitting for r in design.ids},
        },
        "stability": {"dt": design.dt, "max_stable_dt": exact, "gershgorin_dt": gersh},
        "decay_rate": lam,
        "thresholds": {
            "mode": fdi.thresholds,
            "own_residual": [float(own.min()), float(own.max())],
            "other_residuals": [float(others.min()), float(others.max())],
            "settle_time": _settle_time(design, thr),
        },
        "initial_error_bound": design.initial_error_bound,
    }
    notes: list[str] = []
    if "variance" in design.analysis():
        var = design.analysis()["variance"]
        rate = th.expected_exceedances(thr, var, design.dt, design.dim)
        rep["thresholds"]["expected_false_alarms_per_robot_hour"] = float(rate.max())
        rep["residual_std"] = {
            "own": [float(np.sqrt(np.diag(var)).min()), float(np.sqrt(np.diag(var)).max())],
            "other": [float(np.sqrt(var[~np.eye(design.m, dtype=bool)]).min()),
                      float(np.sqrt(var[~np.eye(design.m, dtype=bool)]).max())],
        }
        if fdi.thresholds == "statistical":
            rep["thresholds"]["design_false_alarms_per_robot_hour"] = fdi.false_alarm_rate
    try:
        delay, source = design.max_detection_delay
        rep["max_detection_delay"] = {"used": delay, "source": source}
    except ScenarioError as exc:
        rep["max_detection_delay"] = {"used": None, "source": str(exc)}
    rep["max_detection_delay"]["eq36"] = _nan_none(th.paper_eq36(
        design.m, design.ko, lam, fdi.noise_bound, design.initial_error_bound,
        design.design_fault_size or float("nan")))
    rep["min_detectable_fault"] = {"eq37": design.paper_eq37,
                                   "thresholds_in_use": design.min_detectable_fault}
    rep["faults"] = [_fault_report(design, f, information) for f in sc.faults]
    notes += _robot_report(design, rep)
    notes += _safety_report(design, rep)
    notes += _notes(design, rep)
    rep["notes"] = notes
    return rep

def _robot_report(design, rep: dict) -> list[str]:
    """Wheeled robots: the geometry, the command limit and what it implies (in ``rep``),
    and the notes that say so."""
    robot = design.scenario.robot
    if robot.model == "single_integrator":
        return []
    from .plants.unicycle import clipping_free_speed

    free = clipping_free_speed(robot)
    need = float(np.max(np.linalg.norm(design.centroid_rate, axis=1)))
    rep["robot"] = {"model": robot.model, "plant": robot.plant,
                    "control_offset": robot.control_offset, "wheel_radius": robot.wheel_radius,
                    "wheel_base": robot.wheel_base, "max_wheel_speed": robot.max_wheel_speed,
                    "clipping_free_speed": free, "command_limit": design.command_limit,
                    "mission_speed": need}
    notes = [f"Unicycles: no heading clips a wheel below {free:.4g} m/s "
             "(r w_max / sqrt(1 + (l / 2d)^2)); the mission moves the slots at up to "
             f"{need:.4g} m/s."]
    if robot.limit_commands:
        notes.append(f"Every command is limited to {free:.4g} m/s, by every observer for "
                     "every robot, so a healthy robot's wheels never clip and its applied "
                     "input is the one the observers assume.")
    else:
        notes.append("WARNING: commands are not limited (robot.limit_commands = false): "
                     "clipped wheels make the applied input differ from the observers' "
                     "u_hat, and the residuals read that as a fault (false alarms likely).")
    if need > free:
        notes.append(f"WARNING: the mission needs {need:.4g} m/s, more than the "
                     f"{free:.4g} m/s the wheels allow at every heading: the team lags.")
    return notes


def _safety_report(design, rep: dict) -> list[str]:
    """``[safety]`` and ``fdi.model_error``: what they are set to and imply (in ``rep``)."""
    notes = []
    sf = design.scenario.safety
    if sf is not None:
        from .mission import closest_slots

        closest = closest_slots(design.scenario.mission.formation, np.ones(design.m, bool),
                                design.dim)
        rep["safety"] = {"min_distance": sf.min_distance, "gamma": sf.gamma,
                         "formation_closest_pair": closest}
        notes.append(
            f"Safety filter: every robot keeps its control point {sf.min_distance:g} m from "
            f"every other it senses (barrier certificates, gamma = {sf.gamma:g}); the "
            f"formation's closest two slots are {closest:.4g} m apart. The residuals do not "
            "see the filtered commands (x - U integrates the applied input). A robot found "
            "closer than that (a plant's lag, a fault) is to be moved out within one period.")
        if math.isfinite(design.command_limit):
            notes.append(
                f"A robot sensed faster than {1.1 * design.command_limit:.4g} m/s (1.1x the "
                "command limit) is avoided as not under control; a faulty robot faster "
                f"than the {design.command_limit:.4g} m/s a healthy one may flee at can "
                "still close in.")
    if design.model_error > 0:
        rep["model_error"] = design.model_error
        notes.append(f"Statistical thresholds allow for a plant mismatch of "
                     f"{design.model_error:.3g} m/s per axis (fdi.model_error; swarmftc "
                     "calibrate).")
    return notes


def _settle_time(design, thr: th.ThresholdSet) -> float:
    """First time (s) after which the decaying term is under 10 % of the steady one."""
    return float(thr.decay.settles(0.1 * thr.steady) * design.dt)

def _fault_report(design, fault, information: bool = False) -> dict:
    if fault.kind != "constant":
        return {"robot": fault.robot, "start": fault.start, "kind": fault.kind, "size": None,
                "steady_signature": None, "guaranteed_isolation_delay": None}
    size = magnitude(fault)
    p = design.topology.position(fault.robot)
    steps = design.delay_bound_steps(size, start_step(fault.start, design.dt),
                                     robots=np.array([p]))[:, 0]
    others = np.delete(steps, p)
    worst = float(np.max(others))
    return {
        "robot": fault.robot, "start": fault.start, "kind": fault.kind, "size": size,
        "steady_signature": size / design.ko,
        "guaranteed_isolation_delay": None if math.isinf(worst) else worst * design.dt,
        "information_bound": _information_bound(design, fault, p) if information else None,
    }


INFO_MAGNITUDES = (0.005, 0.01, 0.02, 0.05, 0.1, 0.5)   # m/s per axis
INFO_MAX_ROBOTS = 30     # teams whose information bound check computes (dense responses)
INFO_MAX_SAMPLES = 4096  # ... over at most this many samples after the fault


def has_information_bound(design) -> bool:
    """Whether the information bound is computed for a design: statistical thresholds on a
    noise model, a team of at most :data:`INFO_MAX_ROBOTS`."""
    sc = design.scenario
    return (design.m <= INFO_MAX_ROBOTS and sc.noise.std > 0
            and sc.fdi.thresholds == "statistical")


def information_delays(design, p: int, norms: list[float],
                       ramp: bool = False) -> tuple[list, int, float]:
    """The information bound (steps, or None beyond the samples looked at) at every healthy
    observer (in roster order, less ``p``) for constant faults of the norms ``norms``
    (m/s; ``ramp``: ramps of those rates, m/s^2) on the robot at position ``p``; the
    samples looked at (doubled from 256 up to :data:`INFO_MAX_SAMPLES` until every bound is
    found) and ``log gamma``."""
    from .core import information as inf

    sc = design.scenario
    lap = design.analysis()["lap"]
    log_g = inf.log_gamma(sc.fdi.false_alarm_rate, design.dt, design.m)
    others = np.delete(np.arange(design.m), p)
    samples = 256
    while True:   # the information given the past (the innovations' signature)
        info = [inf.innovation_information(lap, design.ko, design.dt, sc.noise.std, p, int(i),
                                           samples, ramp) for i in others]
        bounds = [[inf.delay_bound(i, n, log_g) for i in info] for n in norms]
        if all(b is not None for row in bounds for b in row) or samples >= INFO_MAX_SAMPLES:
            return bounds, samples, log_g
        samples *= 2


def _information_bound(design, fault, p: int) -> dict | None:
    """Per magnitude (m/s on every axis; the bound depends on the norm only): the least
    delay (s) any detector at the design's false-alarm rate needs at the first and at the
    last healthy observer (:mod:`~swarmftc.core.information`), and what the threshold
    test guarantees (the worst healthy observer); None for a team above
    :data:`INFO_MAX_ROBOTS`, without noise or without statistical thresholds."""
    if not has_information_bound(design):
        return None
    norms = [a * math.sqrt(design.dim) for a in INFO_MAGNITUDES]   # a on every axis
    bounds, samples, log_g = information_delays(design, p, norms)
    out = []
    for a, n, row in zip(INFO_MAGNITUDES, norms, bounds):
        steps = design.delay_bound_steps(n, start_step(fault.start, design.dt),
                                         robots=np.array([p]))[:, 0]
        test = float(np.max(np.delete(steps, p)))
        first = [b for b in row if b is not None]
        out.append({"per_axis": a, "norm": n,
                    "bound_first": min(first) * design.dt if first else None,
                    "bound_last": (max(row) * design.dt
                                   if all(b is not None for b in row) else None),
                    "threshold_test": None if math.isinf(test) else test * design.dt,
                    "sequential_test": design.detectors.expected_delay(n)})
    return {"log_gamma": log_g, "max_seconds": samples * design.dt, "magnitudes": out}


def _notes(design, rep: dict) -> list[str]:
    sc, fdi = design.scenario, design.scenario.fdi
    notes = []
    t = rep["thresholds"]
    if fdi.thresholds == "paper":
        eta_true = 3.0 * sc.noise.std * math.sqrt(design.dim)
        honest = th.paper(design.analysis()["lap"], design.ko, design.dt, max(eta_true, 1e-12),
                          design.initial_error_bound)
        notes.append(
            f"eq. 22 with noise_bound = {fdi.noise_bound:g} m puts the own-residual floor "
            f"at {t['own_residual'][0]:.3g}-{t['own_residual'][1]:.3g} m and the others at "
            f"{t['other_residuals'][0]:.3g}-{t['other_residuals'][1]:.3g} m.")
        if sc.noise.std > 0:
            notes.append(
                f"That bound does not hold for Gaussian noise of std {sc.noise.std:g} m: a "
                f"bound that does (3 std sqrt(n) = {eta_true:.3g} m) gives floors of "
                f"{honest.steady.min():.3g}-{honest.steady.max():.3g} m, above any fault "
                f"signature phi/k_o here, so eq. 22 read honestly detects nothing.")
            rate = t.get("expected_false_alarms_per_robot_hour")
            if rate is not None:
                notes.append(
                    f"With noise_bound = {fdi.noise_bound:g} m each robot's residuals "
                    f"exceed their thresholds about {rate:.3g} times per robot-hour in "
                    "fault-free operation (mostly its own residual, which carries the raw "
                    "measurement noise): expect false alarms.")
    elif fdi.thresholds == "statistical":
        notes.append(
            f"Statistical thresholds for {fdi.false_alarm_rate:g} false alarms per "
            "robot-hour (chi-square on the exact residual covariance), plus a decaying "
            f"initial-error term that settles by t = {t['settle_time']:.3g} s.")
        notes.append(
            "The own residual carries the raw measurement noise: its threshold is "
            f"{t['own_residual'][0] / max(t['other_residuals'][1], 1e-300):.3g}x the "
            "others', so a robot mostly learns of its own fault from its teammates.")
    det = design.detectors
    if det.active:
        rows = det.rows(frozenset())
        what = (f"a fault of norm {det.nu:.3g} m/s mixed over its direction"
                if det.kind == 1 else "a fault of any direction and size")
        on = ("each residual's exact innovations" if det.block == 1 else
              f"the exact innovations of each residual's sums over {det.block} periods")
        unit = "periods" if det.block == 1 else f"samples of {det.block} periods"
        notes.append(
            f"Sequential test {det.test} (likelihood ratio of {what}, on {on}, looking back "
            f"up to {det.window * det.block * design.dt:g} s): threshold log A = "
            f"{float(np.max(rows['limit'])):.3g} per test, a mean time to a false alarm of at "
            f"least A {unit}; it decides from t = {det.arm_step() * design.dt:.3g}"
            " s (the initial error gone), the thresholds above before that and after each "
            "resize until the switch has settled.")
    mdf = design.min_detectable_fault
    for f in rep["faults"]:
        delay = f["guaranteed_isolation_delay"]
        if f["kind"] != "constant":
            what = {"ramp": "once rate (t - t_f) exceeds",
                    "intermittent": "during its on-phases if their value exceeds",
                    "runaway": "once its growing bias exceeds",
                    "stuck": "while the held value differs from the command by more than",
                    "loss_of_effectiveness": "while loss * |u| exceeds",
                    "dead": "while the robot's command exceeds",
                    "wheel_loss": "while the control-point velocity its wheel no longer "
                                  "delivers exceeds",
                    "wheel_stuck": "while the control-point velocity error of the stuck "
                                   "wheel exceeds"}[f["kind"]]
            notes.append(
                f"The {f['kind']} fault on robot {f['robot']} at t = {f['start']:g} s is "
                f"guaranteed to be isolated only {what} {mdf:.3g} m/s (long enough for the "
                "residual to settle); no closed-form delay bound for this kind.")
            continue
        if delay is None:
            notes.append(
                f"The fault on robot {f['robot']} ({f['size']:.3g} m/s, signature "
                f"{f['steady_signature']:.3g} m) is not guaranteed to be isolated by "
                f"every teammate (needs {design.min_detectable_fault:.3g} m/s).")
        else:
            notes.append(
                f"The fault on robot {f['robot']} at t = {f['start']:g} s is guaranteed "
                f"isolated by every teammate within {delay:.3g} s.")
            left = design.scenario.sim.duration - f["start"]
            if delay > left:
                notes.append(
                    f"WARNING: the run ends {left:.3g} s after the fault on robot "
                    f"{f['robot']}, before its guaranteed isolation delay ({delay:.3g} s): "
                    "teammates may not all isolate it within the run (sim.duration >= "
                    f"{f['start'] + delay:.4g} s covers the guarantee).")
        info = f.get("information_bound")
        if info:
            top = f">{info['max_seconds']:g}"
            seq = design.detectors.test if design.detectors.active else None
            rows = "; ".join(
                f"{r['per_axis']:g}: {_secs(r['bound_first'], top)}-"
                f"{_secs(r['bound_last'], top)} (threshold test "
                f"{_secs(r['threshold_test'], 'none')}"
                + (f", {seq} ~{_secs(r['sequential_test'], 'none')}" if seq else "") + ")"
                for r in info["magnitudes"])
            what = ("the threshold test's guarantee" + (
                f"; the {seq} test's noise-free delay at the last teammate" if seq else ""))
            notes.append(
                f"Information bound (Lorden; log gamma = {info['log_gamma']:.1f}: the design "
                f"rate over {design.m} tests per robot), a constant fault on robot "
                f"{f['robot']} of m/s on every axis: least delay of any detector in s at the "
                f"first-last teammate ({what}): {rows}.")
    delay = rep["max_detection_delay"]["used"]
    if delay is not None:
        notes.append(f"Delta_d_max = {delay:.3g} s ({rep['max_detection_delay']['source']}).")
        for f in rep["faults"]:
            need = f["guaranteed_isolation_delay"]
            if need is not None and need > delay:
                notes.append(
                    f"WARNING: Delta_d_max = {delay:.3g} s is shorter than the guaranteed "
                    f"isolation delay ({need:.3g} s) of the fault on robot {f['robot']}: "
                    "robots may resize before every teammate has isolated it, and the "
                    "others then see a changed graph (false alarms are likely).")
    return notes


def _secs(x: float | None, none: str) -> str:
    return f"{x:.2f}" if x is not None else none


def _nan_none(x: float) -> float | None:
    return None if (x is None or math.isnan(x)) else float(x)
