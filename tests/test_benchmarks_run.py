"""The benchmark scripts run (tiny sizes; no timing is asserted: that is their job)."""

from __future__ import annotations

import subprocess
import sys

from conftest import ROOT


def test_bench_sim_runs():
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_sim.py"), "--quick"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    for fragment in ["steps/s", "speed-up", "real-time factor", "step / copyto", "peak memory"]:
        assert fragment in proc.stdout


def test_bench_sweep_runs():
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_sweep.py"),
                           "--trials", "8"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    for fragment in ["batched", "one by one", "local pool", "Dask"]:
        assert fragment in proc.stdout
