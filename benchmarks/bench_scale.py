"""Swarm scale (issue 14): the statistical design, ``check`` and ``run`` at N = 100 to 1,000.

For each N, a random survivable graph with mean in-degree 3 (``graph.kind = "random"``),
the paper's gains, noise and fault (robot 2, [0.5, 0.5] m/s) at half time, statistical
thresholds at 1e-3 false alarms per robot-hour. Prints per N:

- the graph (edges, mean and largest in-degree);
- ``check``: scenario + design + the report ``swarmftc check`` prints, time and peak RSS,
  the guaranteed isolation delay of the fault and ``Delta_d_max``;
- ``run``: ``swarmftc.simulate`` end to end (design included), time and peak RSS;
- the loop alone: steps per second, and one step's time over one ``numpy.copyto`` of the
  (N, N, n) estimate array, repeated (from the cache where it fits) and from memory
  (``bench_sim.step_and_copy_times``), measured alternately in the same process
  (target <= 3);
- the measured isolation delays: first and last healthy observer to isolate robot 2, how
  many did before the run ended, false alarms, who was excluded.

Each N runs in two child processes of its own (``check``, ``run``), so that each peak RSS
is that process's own, after a third, untimed, that runs the same size for 3 s with a
resize (it compiles what the other two run: into an empty numba cache that takes far
longer than the design; ``--no-warm`` skips it).

    python benchmarks/bench_scale.py                    # N = 100, 300, 1000, 60 s runs
    python benchmarks/bench_scale.py --sizes 100 --duration 30
    python benchmarks/bench_scale.py --quick            # tiny: checks that it runs
    python benchmarks/bench_scale.py --false-alarm-hours 100 --sizes   # FA rate, N = 300
    python benchmarks/bench_scale.py --resize           # Delta_d_max 3 s: a resize inside

``--resize`` runs each N with ``Delta_d_max = 3 s`` instead, so that robot 2 is dropped
inside the run, and prints who was excluded, the false alarms and what the switch costs.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

import numpy as np


def scenario_dict(m: int, duration: float) -> dict:
    return {
        "name": f"scale-{m}", "team": {"size": m, "dim": 2},
        "graph": {"kind": "random", "mean_in_degree": 3.0, "survivable": True, "seed": 0},
        "gains": {"observer": 5.0, "control": 3.0}, "noise": {"std": 0.03},
        "mission": {"centroid": {"kind": "line", "start": [0.0, 0.0], "velocity": [0.02, 0.0]},
                    "formation": {"kind": "polygon", "radius": 0.3 * max(1.0, m / 5)}},
        "initial": {"spread": 0.1},
        "faults": [{"robot": 2, "start": duration / 2, "kind": "constant",
                    "value": [0.5, 0.5]}],
        "fdi": {"thresholds": "statistical", "false_alarm_rate": 1e-3},
        "sim": {"duration": duration, "dt": 0.01, "record_every": 10},
    }


def peak_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def child_check(m: int, duration: float) -> dict:
    import swarmftc
    from swarmftc.design import TeamDesign

    t0 = time.perf_counter()
    sc = swarmftc.scenario_from_dict(scenario_dict(m, duration))
    rep = TeamDesign(sc).report()
    indeg = np.array(list(rep["graph"]["in_degrees"].values()))
    return {"seconds": time.perf_counter() - t0, "peak_mib": peak_mib(),
            "edges": rep["graph"]["edges"], "mean_in": float(indeg.mean()),
            "max_in": int(indeg.max()), "bound": rep["faults"][0]["guaranteed_isolation_delay"],
            "delta_d_max": rep["max_detection_delay"]["used"]}


def child_warm(m: int, duration: float) -> dict:
    """A short run of N = m with ``Delta_d_max = 0.5 s`` (robot 2 dropped inside it),
    ``check``'s report included: it compiles what the timed children of that size run,
    resizes too, so that an empty numba cache (a fresh install, or kernels just edited) is
    not timed as design."""
    import swarmftc
    from swarmftc.design import TeamDesign
    from swarmftc.sim.engine import simulate_team

    t0 = time.perf_counter()
    data = scenario_dict(m, duration)
    data["fdi"]["max_detection_delay"] = 0.5
    design = TeamDesign(swarmftc.scenario_from_dict(data))
    design.report()
    simulate_team(design)   # the run on the same design: it is not derived twice
    return {"seconds": time.perf_counter() - t0}


def child_run(m: int, duration: float) -> dict:
    import swarmftc
    from bench_sim import step_and_copy_times  # (benchmarks/ is the script's path)
    from swarmftc.design import TeamDesign
    from swarmftc.sim.engine import TeamRunner

    t0 = time.perf_counter()
    res = swarmftc.simulate(swarmftc.scenario_from_dict(scenario_dict(m, duration)))
    seconds = time.perf_counter() - t0
    s = res.summary()
    peak = peak_mib()
    first = {}
    for d in s["detections"]:
        if d["robot"] == 2 and d["observer"] != 2:
            first.setdefault(d["observer"], d["time"])
    start = duration / 2
    delays = sorted(t - start for t in first.values())
    # the loop alone, and one step over one copyto of the estimate array, alternately
    design = TeamDesign(swarmftc.scenario_from_dict(scenario_dict(m, duration)))
    steps, copies, cold = step_and_copy_times(TeamRunner(design), 20, 20, 6)
    return {"seconds": seconds, "peak_mib": peak, "steps_per_s": 1.0 / min(steps),
            "step_over_copy": min(steps) / min(copies),
            "step_over_copy_from_memory": min(steps) / min(cold),
            "step_over_copy_median": float(np.median(np.array(steps) / np.array(copies))),
            "isolated_by": len(delays), "healthy": m - 1,
            "first_delay": delays[0] if delays else None,
            "last_delay": delays[-1] if delays else None,
            "false_alarms": len(s["false_alarms"]), "final_team_size": len(s["final"]["team"])}


def child_resize(m: int, duration: float) -> dict:
    """The run with ``Delta_d_max = 3 s``, so that robot 2 is dropped inside it: who is
    excluded, false alarms, and what the switch costs (``TeamDesign.switch``: the time to
    derive it, how long its thresholds are held, and how far the steady thresholds after
    it are above the new roster's)."""
    import swarmftc
    from swarmftc.design import TeamDesign

    data = scenario_dict(m, duration)
    data["fdi"]["max_detection_delay"] = 3.0
    sc = swarmftc.scenario_from_dict(data)
    t0 = time.perf_counter()
    res = swarmftc.simulate(sc)
    seconds = time.perf_counter() - t0
    s = res.summary()
    out = {"seconds": seconds, "peak_mib": peak_mib(), "false_alarms": len(s["false_alarms"]),
           "excluded": [e["robot"] for e in s["exclusions"]]}
    if res.resizes:
        step = res.resizes[0][0]
        d = TeamDesign(sc)
        gone = frozenset({d.ids.index(2)})
        new = d.plan(gone)
        d.plan(frozenset())
        t0 = time.perf_counter()
        held, settle, steady = d.switch(frozenset(), gone, step)
        live = np.flatnonzero(new.live)
        base = new.steady[np.ix_(live, live)]
        ratio = steady / base
        out.update(switch_seconds=time.perf_counter() - t0, at=step * d.dt,
                   held_s=float(settle * d.dt), held_over_new=float((held / base).max()),
                   steady_median=float(np.median(ratio)), steady_max=float(ratio.max()),
                   above_10=float((ratio > 1.1).mean()))
    return out


def _seconds(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f} s"


def false_alarm_hours(m: int, robot_hours: float) -> None:
    """A fault-free run of ``robot_hours`` robot-hours at N = m: false alarms against the
    design rate's Poisson 95 % interval."""
    from scipy import stats

    import swarmftc

    duration = robot_hours * 3600.0 / m
    data = scenario_dict(m, duration)
    data["faults"] = []
    data["fdi"]["max_detection_delay"] = 3.0
    data["sim"]["record_every"] = 1000
    t0 = time.perf_counter()
    res = swarmftc.simulate(swarmftc.scenario_from_dict(data))
    count = len(res.summary()["false_alarms"])
    hours = m * duration / 3600.0
    expect = 1e-3 * hours
    lo, hi = (int(stats.poisson.ppf(q, expect)) for q in (0.025, 0.975))
    print(f"false alarms, N = {m}, fault-free {duration:.0f} s = {hours:.1f} robot-hours "
          f"({time.perf_counter() - t0:.0f} s): {count}; design rate 1e-3 per robot-hour "
          f"expects {expect:.3g}, 95 % interval [{lo}, {hi}] -> "
          f"{'inside' if lo <= count <= hi else 'OUTSIDE'}")


def _child(kind: str, m: int, duration: float) -> dict:
    """One measurement in a process of its own (its own peak RSS)."""
    proc = subprocess.run([sys.executable, __file__, "--child", kind, "--sizes", str(m),
                           "--duration", str(duration)], capture_output=True, text=True)
    if proc.returncode != 0:
        print(f"N = {m}: {kind} failed:\n{proc.stderr[-3000:]}")
        sys.exit(1)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="*", default=[100, 300, 1000])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--false-alarm-hours", type=float, default=0.0, metavar="H",
                    help="also a fault-free run of H robot-hours at N = 300 (100: 20 min)")
    ap.add_argument("--resize", action="store_true",
                    help="only the runs with Delta_d_max = 3 s (robot 2 dropped inside them)")
    ap.add_argument("--no-warm", action="store_true",
                    help="skip the short untimed run per size that compiles the kernels first")
    ap.add_argument("--child", choices=["check", "run", "resize", "warm"])
    args = ap.parse_args()
    if args.child:
        fn = {"check": child_check, "run": child_run, "resize": child_resize,
              "warm": child_warm}[args.child]
        print(json.dumps(fn(args.sizes[0], args.duration)))
        return
    if args.false_alarm_hours:
        false_alarm_hours(12 if args.quick else 300, args.false_alarm_hours)
    quick = ([12, 60], 12.0 if args.resize else 6.0)   # a resize needs 6 s + Delta_d_max
    sizes, duration = quick if args.quick else (args.sizes, args.duration)
    print("swarmftc scale benchmark (2 cores; random survivable graph, mean in-degree 3; "
          f"{duration:g} s at 100 Hz, fault on robot 2 at {duration / 2:g} s)"
          + (" -- QUICK: sizes too small to mean anything" if args.quick else "") + "\n")
    if args.resize:
        for m in sizes:
            r = _child("resize", m, duration)
            line = (f"N = {m}, Delta_d_max 3 s: run {r['seconds']:.1f} s, peak RSS "
                    f"{r['peak_mib']:.0f} MiB; excluded {r['excluded']}, false alarms "
                    f"{r['false_alarms']}")
            if "switch_seconds" in r:
                line += (f"\n  switch at {r['at']:.2f} s: derived in {r['switch_seconds']:.2f} s,"
                         f" held {r['held_s']:.1f} s (held / new thresholds up to "
                         f"{r['held_over_new']:.3g}); steady after / new: median "
                         f"{r['steady_median']:.3f}, max {r['steady_max']:.3g}, "
                         f"{100 * r['above_10']:.1f} % of pairs > 1.1")
            print(line + "\n")
        return
    for m in sizes:
        if not args.no_warm:
            w = _child("warm", m, 3.0)
            print(f"N = {m}: warm-up, untimed in what follows (a 3 s run with a resize; it "
                  f"compiles into an empty numba cache): {w['seconds']:.1f} s")
        out = {}
        for kind in ("check", "run"):
            out[kind] = _child(kind, m, duration)
        c, r = out["check"], out["run"]
        print(f"N = {m}: {c['edges']} edges, mean in-degree {c['mean_in']:.2f}, "
              f"largest {c['max_in']}")
        print(f"  check: {c['seconds']:7.1f} s, peak RSS {c['peak_mib']:7.0f} MiB;  "
              f"guaranteed isolation of the fault within {c['bound']} s, "
              f"Delta_d_max {c['delta_d_max']:.4g} s")
        print(f"  run (design included): {r['seconds']:7.1f} s, peak RSS "
              f"{r['peak_mib']:7.0f} MiB")
        print(f"  loop: {r['steps_per_s']:8.1f} steps/s; step / copyto of the ({m}, {m}, 2) "
              f"estimates: best {r['step_over_copy']:.2f}, median "
              f"{r['step_over_copy_median']:.2f}; from memory: best "
              f"{r['step_over_copy_from_memory']:.2f} (target <= 3)")
        print(f"  isolated by {r['isolated_by']} of {r['healthy']} healthy robots: first "
              f"after {_seconds(r['first_delay'])}, last after {_seconds(r['last_delay'])}; "
              f"false alarms {r['false_alarms']}; final team {r['final_team_size']}\n")


if __name__ == "__main__":
    main()
