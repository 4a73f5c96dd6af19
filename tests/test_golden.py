"""Bit-for-bit outputs fixed before the compiled core was restructured (issue 11).

Each case's digest is a SHA-256 over its ``summary.json`` text and the bytes of every
variable of its ``timeseries.nc`` as written by :meth:`Result.to_netcdf` (read back, so
that the NetCDF writer's own header bytes do not matter). The digests were taken on the
code before the records / step-order / plant refactor; any change to any number any
command produces changes them. If a later change *means* to change numbers, regenerate
them with ``python tests/test_golden.py`` and say why in the commit.
"""

from __future__ import annotations

import hashlib
import json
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
    data["sim"] = {**data["sim"], "duration": 1.5, "record_every": 10}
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
    'f2b78bc194f981440315e237',
    '1c9fb4cd7945d183f427bf32',
    '359ed9eaf7f8acc4681fe8b3',
    '8a3a399f1c3c4cff478bf5a5',
    '60b4e8d4f4afbf8a2b466ec9',
    '3dd6bb25d258eff3fded9cda',
    'db225918338f8aad0c733a28',
    '67f21f0ceffcd84d00158187',
    '03f58eebbbd312f2cd07b046',
    '899f09aeb8e020a8cbce8be3',
]
GOLDEN = {
    'batch_lanes': BATCH,
    'batch_loops': BATCH,
    'large_threads': ['e2f55bda541572f593d31f35'],
    'large_threads_lossy': ['aaf0cce9d1bc5b890dec15c9'],
    'lossy_grace': ['320e39b44405db4fa7e6cc9f'],
    'lossy_grace_nodes': ['70570e500a2577ef9bbd26a4'],
    'paper': ['2c0f8e278544009d0a73ac99'],
    'short': ['c2cde0f32c1e5478c6f3037f'],
    'short_nodes': ['d5eafbba5ff8fe86ebc157d6'],
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_outputs_unchanged(case):
    got = [digest(r) for r in CASES[case]()]
    assert got == GOLDEN[case]


if __name__ == "__main__":  # print the digests (to regenerate GOLDEN)
    sys.path.insert(0, str(Path(__file__).parent))
    for name in sorted(CASES):
        print(f"    {name!r}: {[digest(r) for r in CASES[name]()]!r},")
