"""Bit-for-bit outputs fixed before the compiled core was restructured (issue 11).

Each case's digest is a SHA-256 over its ``summary.json`` text and the bytes of every
variable of its ``timeseries.nc`` as written by :meth:`Result.to_netcdf` (read back, so
that the NetCDF writer's own header bytes do not matter). The digests were taken on the
code before the records / step-order / plant refactor; any change to any number any
command produces changes them. If a later change *means* to change numbers, regenerate
them with ``python tests/test_golden.py`` and say why in the commit. (Regenerated once:
issue 13, when every robot came to drop an isolated robot at the step the team agrees on,
``core.agreement``, instead of at its own detection time plus ``Delta_d_max``, and held
the thresholds derived for that switch, ``TeamDesign.transition``; and again in issue 14,
when the switch's held thresholds took the initial error as the old roster left it,
``errordynamics.switched_initial_response``, instead of the old roster's term at the
switch: thresholds during the hold changed by at most 1.6e-7 m, 2e-5 relative; every
summary the same. And on 2026-12-24, when ``errordynamics.transition_excess`` scanned
until its excess is certified to stay small rather than to the first step where it is:
the largest excess of a residual of the paper's team rose by 1.7e-10 m^2, its held
thresholds by at most 6.3e-7 m, 7e-7 relative; every summary the same.)

The cases run in a process of their own with OpenBLAS's Haswell kernels
(``OPENBLAS_CORETYPE``, :data:`CORETYPE`): the design's linear algebra (numpy's and scipy's
OpenBLAS) rounds differently with the kernels it picks for other processors (its AVX-512
ones, on a Zen 4 machine: every run with a derived switch then differs in its last bits),
and the digests are of our code's numbers, not of the machine's BLAS.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

import swarmftc
from conftest import PAPER, base_dict, lossy_grace_dict, ring_with_chords
from swarmftc import Trial, simulate_batch


def digest(result: swarmftc.Result) -> str:
    """SHA-256 of the summary and of every array of the written NetCDF file."""
    import xarray as xr

    if isinstance(result, _Raw):
        h = hashlib.sha256()
        for part in result.parts:
            h.update(np.ascontiguousarray(part).tobytes())
        return h.hexdigest()[:24]
    h = hashlib.sha256(json.dumps(result.summary(), sort_keys=True).encode())
    with tempfile.TemporaryDirectory() as tmp:
        path = result.to_netcdf(Path(tmp) / "timeseries.nc")
        with xr.open_dataset(path, engine="scipy") as ds:
            for name in sorted(ds.variables):
                h.update(name.encode())
                h.update(np.ascontiguousarray(ds[name].values).tobytes())
    return h.hexdigest()[:24]


def _lossy_grace() -> swarmftc.Scenario:
    return swarmftc.scenario_from_dict(lossy_grace_dict())


def _large(**sections) -> swarmftc.Scenario:
    """A team large enough for the threaded per-observer loop (PARALLEL_FROM robots)."""
    data = base_dict(256, initial={"spread": 0.0}, **sections,
                     fdi={"thresholds": "constant", "constant": 0.2,
                          "max_detection_delay": 0.5},
                     faults=[{"robot": 2, "start": 0.5, "kind": "constant",
                              "value": [0.5, 0.5]}])
    data["mission"]["formation"]["radius"] = 15.0
    data["sim"] = {**data["sim"], "duration": 1.5, "record_every": 10,
                   "record_residuals": "all"}   # every column, as the digests were made
    data["graph"] = {"edges": ring_with_chords(data["team"]["ids"])}
    return swarmftc.scenario_from_dict(data)


class _Raw:
    """The recorded arrays and events of a run whose summary cannot be made (its design
    analysis is too large: issue 14), digested by :func:`digest` as they are."""

    def __init__(self, runner):
        rec = runner.rec[0]
        self.parts = [rec.x, rec.u, rec.r_norm, rec.mu, rec.est_err,
                      np.array(runner.events[0]), np.array(runner.resizes[0])]


def _large_run(**sections) -> _Raw:
    from swarmftc.design import TeamDesign
    from swarmftc.sim.engine import TeamRunner

    runner = TeamRunner(TeamDesign(_large(**sections)))
    runner.run()
    return _Raw(runner)


def _batch(lanes: bool) -> list[swarmftc.Result]:
    sc = swarmftc.scenario_from_dict(base_dict())
    trials = [Trial(seed=100 + b, faults=None if b % 3 else (
        {"robot": 1 + b % 5, "start": 15.0 + b, "kind": "constant", "value": [0.3, -0.2]},))
        for b in range(10)]
    return simulate_batch(sc, trials, record_every=7, lanes=lanes)


CASES = {
    "paper": lambda: [swarmftc.simulate(swarmftc.load_scenario(PAPER))],
    "short_nodes": lambda: [swarmftc.simulate(
        swarmftc.scenario_from_dict(base_dict(sim={"duration": 30.0})), backend="nodes")],
    "short": lambda: [swarmftc.simulate(swarmftc.scenario_from_dict(base_dict()))],
    "large_threads": lambda: [_large_run()],
    "large_threads_lossy": lambda: [_large_run(links={"loss": 0.2})],
    "lossy_grace": lambda: [swarmftc.simulate(_lossy_grace())],
    "lossy_grace_nodes": lambda: [swarmftc.simulate(_lossy_grace(), backend="nodes")],
    "batch_lanes": lambda: _batch(True),
    "batch_loops": lambda: _batch(False),
}

BATCH = [  # trial by trial; the lanes and the per-trial loops give the same numbers
    'dad20ff61cc0a012df5fcb2c',
    'cf16aff8916d2e3c616a0c29',
    '42ab7440fc2f07882a843f29',
    'b652c45fd0f44bfd8d4e454e',
    '6715b06f35ba4d735258d6a8',
    'c702b1832f04edbc63da0618',
    '1c447824f9f9d77619df2215',
    '8826a8f1a3cdf63116f6ad7d',
    '4f1343b929ddb402757a7b7b',
    '2cf69c73cc8add60881c343a',
]
GOLDEN = {
    'batch_lanes': BATCH,
    'batch_loops': BATCH,
    'large_threads': ['e2f55bda541572f593d31f35'],
    'large_threads_lossy': ['aaf0cce9d1bc5b890dec15c9'],
    'lossy_grace': ['f9c0528615208bbe4cf11fb7'],
    'lossy_grace_nodes': ['6e3c119fdb0af391a012e3ca'],
    'paper': ['9ae0ae861876f6ed8450a4d7'],
    'short': ['234cb2d3a33508874827dfc5'],
    'short_nodes': ['74cd7d2e9c395cecf1ed66ac'],
}


CORETYPE = "Haswell"   # OpenBLAS's AVX2 kernels: the digests' (any x86-64 machine has them)


@pytest.fixture(scope="module")
def digests() -> dict[str, list[str]]:
    """Every case's digests, computed by this file run as a script with
    ``OPENBLAS_CORETYPE`` set (it must be set before OpenBLAS loads)."""
    env = {**os.environ, "OPENBLAS_CORETYPE": CORETYPE}
    proc = subprocess.run([sys.executable, __file__, "--json"], env=env, capture_output=True,
                          text=True, timeout=1800)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("case", sorted(CASES))
def test_outputs_unchanged(case, digests):
    assert digests[case] == GOLDEN[case]


if __name__ == "__main__":  # print the digests: --json for the test, else to regenerate
    # GOLDEN (run as OPENBLAS_CORETYPE=Haswell python tests/test_golden.py)
    sys.path.insert(0, str(Path(__file__).parent))
    if os.environ.get("OPENBLAS_CORETYPE") != CORETYPE:
        sys.exit(f"set OPENBLAS_CORETYPE={CORETYPE}: the digests are taken with its kernels")
    got = {name: [digest(r) for r in CASES[name]()] for name in sorted(CASES)}
    if "--json" in sys.argv:
        print(json.dumps(got))
    else:
        for name, value in got.items():
            print(f"    {name!r}: {value!r},")
