"""Checks of a scenario that need more than its shape: IDs, graph, vectors, stability, bounds.

Each failure is one :class:`~swarmftc.errors.ScenarioError` naming the key and what is valid.
"""

from __future__ import annotations

import math
import os

import numpy as np

from .core import errordynamics as ed
from .errors import ScenarioError
from .faults import WHEEL_FAULT_KINDS, magnitude
from .scenario import FAULT_KINDS

EXACT_EIGEN_LIMIT = 200  # larger teams use the Gershgorin bound for dt


def _check_robot(sc, dim: int) -> None:
    """A unicycle drives in the plane; the physics engine holds unicycles and is installed."""
    if sc.robot.model == "unicycle" and dim != 2:
        raise ScenarioError(sc.source, "robot.model", sc.robot.model,
                            "'single_integrator' for team.dim = 3 (a unicycle drives in the "
                            "plane: team.dim = 2)")
    if sc.robot.plant == "mujoco":
        if sc.robot.model != "unicycle":
            raise ScenarioError(sc.source, "robot.plant", "mujoco",
                                "'kinematic' for robot.model = 'single_integrator' (the "
                                "physics engine drives differential-drive robots: "
                                "robot.model = 'unicycle')")
        from .plants.physics import physics_available

        if not physics_available():
            raise ScenarioError(sc.source, "robot.plant", "mujoco",
                                "'kinematic', or install the physics engine: "
                                "pip install 'swarmftc[physics]'",
                                "the mujoco package is not installed")


def _check_safety(sc, dim: int) -> None:
    """The safety filter works in the plane, and the formations themselves (the full team's
    and each team less one robot) must keep ``min_distance``."""
    if sc.safety is None:
        return
    if dim != 2:
        raise ScenarioError(sc.source, "safety", "[safety]",
                            "team.dim = 2 (the safety filter works in the plane)")
    from .mission import closest_slots

    ids, gap = list(sc.team.ids), sc.safety.min_distance
    for out in [None, *ids]:
        closest = closest_slots(sc.mission.formation, np.array([i != out for i in ids]), dim)
        if closest < gap:
            team = "the formation" if out is None else f"the formation without robot {out}"
            raise ScenarioError(sc.source, "safety.min_distance", gap,
                                f"at most {closest:.6g} m, the closest two points of {team}",
                                "the formation itself violates it")


def validate_scenario(sc) -> None:
    src = sc.source
    ids = list(sc.team.ids)
    dim = sc.team.dim
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise ScenarioError(src, "team.ids", ids, "distinct robot IDs", f"repeated: {dup}")
    known = set(ids)
    _check_length(sc, dim)
    if sc.noise.std > MAX_NOISE_STD or 0.0 < sc.noise.std < MIN_NOISE_STD:
        raise ScenarioError(src, "noise.std", sc.noise.std,
                            f"0 or {MIN_NOISE_STD:g} to {MAX_NOISE_STD:g} (m)",
                            "the design's variances and Riccati equation leave float64's "
                            "range beyond that (use other length units)")
    from .graphs import generate_edges
    from .topology import Topology

    edges = generate_edges(sc.graph, ids, src)
    _check_edges(sc, known, edges)
    sc._edges = edges  # derived once, here, where the file path and IDs are known
    topo = Topology(tuple(ids), edges)
    if not topo.is_strongly_connected():
        pairs = ", ".join(f"{a} cannot reach {b}" for a, b in topo.unreachable_pairs())
        raise ScenarioError(src, "graph.edges" if sc.graph.kind == "edges" else "graph",
                            f"<{len(edges)} edges>",
                            "a strongly connected directed graph (every robot reaches every "
                            "other along edges [j, i])", pairs)
    _check_links(sc, set(edges))
    _check_robot(sc, dim)
    _check_mission(sc, dim)
    _check_safety(sc, dim)
    check_faults(sc, topo, dim)
    check_fault_union(sc, topo)
    _check_dt(sc, topo)
    _check_fdi(sc, dim)
    if sc.sim.record_every > sc.n_steps:
        raise ScenarioError(src, "sim.record_every", sc.sim.record_every,
                            f"an integer from 1 to {sc.n_steps} (the number of steps)")


def physical_memory_bytes() -> int:
    """This machine's physical memory (bytes; 16 GiB where the OS does not say)."""
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):   # not POSIX
        return 16 * 2**30


MAX_NOISE_STD = 1e6    # m; the design solves in float64 (1e100 no longer converges)
MIN_NOISE_STD = 1e-12  # m; (nor does 1e-100)


def _check_length(sc, dim: int) -> None:
    """A run whose per-step tables (the mission's centroid and rate, ``dim`` each, and
    the time: ``(2 dim + 1) x 8`` bytes a step) would take more than half this machine's
    memory is refused naming the memory and the longest ``sim.duration`` that fits."""
    per_step = (2 * dim + 1) * 8
    need = (sc.n_steps + 1) * per_step
    have = physical_memory_bytes()
    if need > have // 2:
        longest = (have // 2 // per_step - 1) * sc.sim.dt
        raise ScenarioError(sc.source, "sim.duration", sc.sim.duration,
                            f"at most {longest:.4g} s at dt = {sc.sim.dt:g} s on this machine",
                            f"{sc.n_steps:,} steps: the per-step tables alone would need "
                            f"{need / 2**30:.3g} GiB of its {have / 2**30:.3g} GiB")


def _check_links(sc, edges: set[tuple[int, int]]) -> None:
    seen: dict[tuple[int, int], int] = {}
    for e, entry in enumerate(sc.links.lossy):
        link = tuple(entry.link)
        if link not in edges:
            raise ScenarioError(sc.source, f"links.lossy[{e}].link", list(link),
                                "an edge [j, i] of the graph (i hears j)",
                                "no such edge")
        if link in seen:
            raise ScenarioError(sc.source, f"links.lossy[{e}].link", list(link),
                                "each link at most once",
                                f"already given as links.lossy[{seen[link]}]")
        seen[link] = e


def _check_edges(sc, known: set[int], edges) -> None:
    for e, (j, i) in enumerate(edges):
        for rid in (j, i):
            if rid not in known:
                raise ScenarioError(sc.source, f"graph.edges[{e}]", [j, i],
                                    f"robot IDs from team.ids {sorted(known)}",
                                    f"robot {rid} does not exist")
        if j == i:
            raise ScenarioError(sc.source, f"graph.edges[{e}]", [j, i],
                                "an edge between two different robots", "self-loop")


def _vec(sc, key: str, value, dim: int) -> None:
    if len(value) != dim:
        raise ScenarioError(sc.source, key, value, f"a vector of {dim} numbers (team.dim = {dim})",
                            f"length {len(value)}")


def _check_mission(sc, dim: int) -> None:
    cen = sc.mission.centroid
    key = "mission.centroid"
    if cen.kind == "line":
        _vec(sc, f"{key}.start", cen.start, dim)
        _vec(sc, f"{key}.velocity", cen.velocity, dim)
    elif cen.kind == "circle":
        _vec(sc, f"{key}.center", cen.center, dim)
    else:
        if len(cen.points) != len(cen.times):
            raise ScenarioError(sc.source, f"{key}.points", f"<{len(cen.points)} points>",
                                f"one point per time ({len(cen.times)} times)")
        for p, point in enumerate(cen.points):
            _vec(sc, f"{key}.points[{p}]", point, dim)
        if any(b <= a for a, b in zip(cen.times, cen.times[1:])):
            raise ScenarioError(sc.source, f"{key}.times", cen.times, "strictly increasing times")
    form = sc.mission.formation
    if form.kind == "offsets":
        m = len(sc.team.ids)
        if len(form.points) != m:
            raise ScenarioError(sc.source, "mission.formation.points",
                                f"<{len(form.points)} points>", f"one point per robot ({m})")
        for p, point in enumerate(form.points):
            _vec(sc, f"mission.formation.points[{p}]", point, dim)


def check_faults(sc, topo, dim: int) -> None:
    for f, fault in enumerate(sc.faults):
        key = f"faults[{f}]"
        if fault.robot not in topo.ids:
            raise ScenarioError(sc.source, f"{key}.robot", fault.robot,
                                f"a robot ID from team.ids {list(topo.ids)}",
                                "robot does not exist")
        if fault.start >= sc.sim.duration:
            raise ScenarioError(sc.source, f"{key}.start", fault.start,
                                f"a time before the end of the run (sim.duration = "
                                f"{sc.sim.duration} s)", "fault after the end")
        if fault.end is not None and fault.end <= fault.start:
            raise ScenarioError(sc.source, f"{key}.end", fault.end,
                                f"a time after the fault's start ({fault.start} s)")
        if fault.kind in WHEEL_FAULT_KINDS:
            if sc.robot.model != "unicycle":
                raise ScenarioError(sc.source, f"{key}.kind", fault.kind,
                                    "a fault of the control point's velocity (one of "
                                    f"{[k for k in FAULT_KINDS if k not in WHEEL_FAULT_KINDS]}"
                                    "), or robot.model = \"unicycle\" for a wheel fault",
                                    f"robot.model = \"{sc.robot.model}\" has no wheels")
        else:
            for field in ("value", "rate"):
                if hasattr(fault, field):
                    _vec(sc, f"{key}.{field}", getattr(fault, field), dim)
        _check_magnitudes(sc, key, fault)
        live = np.ones(topo.size, bool)
        live[topo.position(fault.robot)] = False
        if not topo.is_strongly_connected(live):
            splitting = sorted(topo.splitting_exclusions())
            raise ScenarioError(sc.source, f"{key}.robot", fault.robot,
                                "a robot whose exclusion leaves the others strongly connected "
                                f"(these are not: {splitting})",
                                "excluding it would split the team")


MAX_FAULT_MAGNITUDE = 1e6  # a fault's value (m/s, rad/s) or rate (m/s^2), per component


def _check_magnitudes(sc, key: str, fault) -> None:
    """A fault's ``value`` and ``rate`` (a number or a vector) are at most
    :data:`MAX_FAULT_MAGNITUDE` in each component: beyond it (1e300 was accepted)
    positions and residual norms leave float64's range and the report's figures are inf
    and NaN."""
    units = {"value": "rad/s" if fault.kind == "wheel_stuck" else "m/s", "rate": "m/s^2"}
    for field, unit in units.items():
        value = getattr(fault, field, None)
        if value is not None and np.max(np.abs(np.asarray(value, float))) > MAX_FAULT_MAGNITUDE:
            raise ScenarioError(sc.source, f"{key}.{field}", value,
                                f"components from -{MAX_FAULT_MAGNITUDE:g} to "
                                f"{MAX_FAULT_MAGNITUDE:g} ({unit})",
                                "positions and residuals would leave float64's range")


def check_fault_union(sc, topo) -> None:
    """Excluding every faulty robot together must leave the others strongly connected."""
    faulty = sorted({f.robot for f in sc.faults})
    if len(faulty) < 2:
        return
    live = np.ones(topo.size, bool)
    live[[topo.position(r) for r in faulty]] = False
    if not live.any() or not topo.is_strongly_connected(live):
        raise ScenarioError(sc.source, "faults", f"<robots {faulty}>",
                            "faulty robots whose exclusion together leaves the others strongly "
                            "connected", "excluding them all would split the team")


def stability_limits(topo, ko: float, excluded_ids=(),
                     dt: float | None = None) -> tuple[float | None, float]:
    """(exact largest stable dt, Gershgorin dt) over the full team and the team without each
    of ``excluded_ids`` (the faulty robots). Exclusions only lower in-degrees, so the
    Gershgorin value holds for any roster. The exact value needs ``m`` dense eigensolves per
    roster; above :data:`EXACT_EIGEN_LIMIT` robots it is not computed (None), and for a
    ``dt`` at most the Gershgorin value (which guarantees stability) not above
    :data:`~swarmftc.core.errordynamics.DENSE_EIGEN_LIMIT` either."""
    m = topo.size
    full = topo.laplacian()
    gersh = ed.gershgorin_dt(full, ko)
    if m > EXACT_EIGEN_LIMIT or (dt is not None and dt <= gersh
                                 and m > ed.DENSE_EIGEN_LIMIT):
        return None, gersh
    lives = [np.ones(m, bool)]
    if m > 2:
        for rid in dict.fromkeys(excluded_ids):
            live = np.ones(m, bool)
            live[topo.position(rid)] = False
            lives.append(live)
    exact = min(ed.max_stable_dt(topo.laplacian(live), ko) for live in lives)
    return exact, gersh


def _check_dt(sc, topo) -> None:
    dt, ko, kc = sc.sim.dt, sc.gains.observer, sc.gains.control
    if dt > sc.sim.duration:
        raise ScenarioError(sc.source, "sim.dt", dt, f"at most sim.duration ({sc.sim.duration} s)")
    exact, gersh = stability_limits(topo, ko, [f.robot for f in sc.faults], dt)
    if exact is None and dt > gersh:
        raise ScenarioError(sc.source, "sim.dt", dt,
                            f"dt <= {gersh:.6g} s (dt k_o (d_max+1) <= 1) for a team of "
                            f"{topo.size} robots, or gains.observer <= {ko * gersh / dt:.4g}",
                            f"above {EXACT_EIGEN_LIMIT} robots only the Gershgorin bound is "
                            "checked (the exact limit needs m dense eigensolves of m x m)")
    if exact is not None and not dt < exact:
        raise ScenarioError(sc.source, "sim.dt", dt,
                            f"dt < {exact:.6g} s for a stable observer at k_o = {ko} "
                            f"(dt <= {gersh:.6g} s guarantees it: dt k_o (d_max+1) <= 1)",
                            "observer unstable: a spectral radius of I - dt k_o A_k is >= 1")
    if not dt * kc < 2.0:
        raise ScenarioError(sc.source, "sim.dt", dt, f"dt < {2.0 / kc:.6g} s (dt k_c < 2)",
                            "control loop unstable at this period")


def required_initial_bound(sc) -> float:
    """``||y~_k*(0)||`` can reach ``sqrt(m n) spread`` (every observer starts at the slot)."""
    return math.sqrt(len(sc.team.ids) * sc.team.dim) * sc.initial.spread


SEQUENTIAL_MAX_ROBOTS = 30   # largest team the sequential tests run for (m^4 n per period)


def _check_sequential(sc, lossy: bool) -> None:
    """The sequential tests need the exact residual model (module core.sequential)."""
    fdi = sc.fdi
    if fdi.test == "threshold":
        return
    key, value = "fdi.test", fdi.test
    why = None
    if fdi.thresholds != "statistical":
        why = "fdi.thresholds = 'statistical' (the tests start from its noise model)"
    elif lossy:
        why = "lossless links (a lost message changes the residual model at random)"
    elif sc.robot.model != "single_integrator" or sc.robot.plant != "kinematic":
        why = ("robot.model = 'single_integrator' with the kinematic plant (any other robot "
               "adds a model error the innovations would take for a fault)")
    elif fdi.model_error != 0.0 or sc.safety is not None:
        why = "fdi.model_error = 0 and no [safety] (both change the residual model)"
    elif len(sc.team.ids) > SEQUENTIAL_MAX_ROBOTS:
        why = (f"a team of at most {SEQUENTIAL_MAX_ROBOTS} robots (each observer runs m^2 "
               f"predictors of m states: this team has {len(sc.team.ids)})")
    elif fdi.test == "cusum" and fdi.design_fault is None and not any(
            f.kind == "constant" for f in sc.faults):
        key, value = "fdi.design_fault", None
        why = "the fault norm (m/s) the CUSUM is designed for"
    if why is not None:
        raise ScenarioError(sc.source, key, value, f"'threshold', or {why}"
                            if key == "fdi.test" else why)


def _check_fdi(sc, dim: int) -> None:
    fdi = sc.fdi
    lossy = sc.links.loss > 0 or any(e.loss > 0 for e in sc.links.lossy)
    _check_sequential(sc, lossy)
    if fdi.model_error != 0.0 and lossy and fdi.thresholds == "statistical":
        raise ScenarioError(sc.source, "fdi.model_error", fdi.model_error,
                            "0 with lossy links (the lossy-link design does not include a "
                            "model error yet)")
    if fdi.thresholds == "statistical" and sc.noise.std == 0:
        raise ScenarioError(sc.source, "noise.std", 0.0,
                            "std > 0 for statistical thresholds (or fdi.thresholds = 'paper' "
                            "or 'constant')", "no noise model to derive thresholds from")
    need = required_initial_bound(sc)
    if fdi.initial_error_bound != "auto" and fdi.initial_error_bound < need - 1e-12:
        raise ScenarioError(sc.source, "fdi.initial_error_bound", fdi.initial_error_bound,
                            f"at least sqrt(m n) * initial.spread = {need:.6g} m, or 'auto'",
                            "smaller than the initial estimation error can be")
    if fdi.max_detection_delay == "auto":
        sizes = [magnitude(f) for f in sc.faults if f.kind == "constant"]
        if fdi.design_fault is None and not sizes:
            raise ScenarioError(sc.source, "fdi.max_detection_delay", "auto",
                                "a number of seconds, or 'auto' with fdi.design_fault (m/s) "
                                "or a constant fault in [[faults]]",
                                "no fault size to compute the delay for")
