"""The benchmark scripts run (tiny sizes; no timing is asserted: that is their job)."""

from __future__ import annotations

import subprocess
import sys

from conftest import ROOT, benchmark_module


def test_bench_sim_runs():
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_sim.py"), "--quick"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    for fragment in ["steps/s", "speed-up", "real-time factor", "step / copyto",
                     "from memory", "peak memory"]:
        assert fragment in proc.stdout


def test_bench_sweep_runs():
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_sweep.py"),
                           "--trials", "8", "--test-trials", "4"], capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    for fragment in ["batched", "one by one", "local pool", "Dask", "per-trial loops",
                     "cusum", "glr", "block 4, lanes", "median delay"]:
        assert fragment in proc.stdout


def test_bench_plants_runs():
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_plants.py"),
                           "--quick"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    for fragment in ["lanes (default)", "per-trial loops", "unicycle, inline",
                     "stepped from Python", "trial-steps/s"]:
        assert fragment in proc.stdout


def test_bench_runtime_runs():
    import pytest

    pytest.importorskip("zenoh")
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_runtime.py"),
                           "--robots", "4", "--duration", "4", "--rate", "50"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    for fragment in ["missed periods per robot", "latency", "age at use", "CPU per robot",
                     "peak RSS", "isolated by"]:
        assert fragment in proc.stdout


def test_bench_scale_runs():
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_scale.py"),
                           "--quick"], capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    for fragment in ["warm-up, untimed", "mean in-degree", "check:", "run (design included)",
                     "steps/s", "step / copyto", "from memory", "isolated by"]:
        assert fragment in proc.stdout


def test_bench_scale_resize_runs():
    """``--resize``: robot 2 dropped inside the run, the switch derived and reported."""
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_scale.py"),
                           "--quick", "--resize"], capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    for fragment in ["N = 12, Delta_d_max 3 s", "N = 60, Delta_d_max 3 s", "excluded [2]",
                     "switch at", "held", "steady after / new"]:
        assert fragment in proc.stdout


def test_bench_cold_runs():
    """``--warm``: the stages on the checkout's cache (the fresh-cache run compiles every
    kernel again: minutes, the benchmark's own job)."""
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_cold.py"),
                           "--warm"], capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    for fragment in ["one run of the paper scenario", "SIMD lanes", "per-trial loops",
                     "cusum", "glr", "launch's kernels", "total", "process wall time"]:
        assert fragment in proc.stdout


def test_the_suites_warm_up_runs_every_first_use_once():
    """``bench_cold.WARM_PARTS`` (the suite's warm-up, tests/conftest.py) covers each of
    ``USES`` in exactly one part, the SIMD lanes' uses (the lanes, cusum, glr) in one: a
    test on the residuals loads what the lanes compiled only in the process that did."""
    cold = benchmark_module("bench_cold")
    parts = [[int(x) for x in part.split(",")] for part in cold.WARM_PARTS]
    assert sorted(x for part in parts for x in part) == list(range(1, len(cold.USES) + 1))
    lanes = {n for n, label in enumerate(cold.USES, 1)
             if "SIMD lanes" in label or "fdi.test" in label}
    assert len(lanes) == 3 and any(lanes <= set(part) for part in parts)
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_cold.py"),
                           "--stages", "--only", "8"], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode != 0 and f"valid are 1-{len(cold.USES)}" in proc.stderr


def test_bench_step_order_runs():
    """The minimal kernel's orders and layouts are checked equal inside the script."""
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_step_order.py"),
                           "--quick"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    for fragment in ["from memory", "the simulator's step", "observer by observer",
                     "rows as streams", "passes that vectorise", "float32 state",
                     "tiles of 32 columns", "column-major", "copies (target <= 3)"]:
        assert fragment in proc.stdout
