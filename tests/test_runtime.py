"""The distributed runtime with real processes: a plant and one process per robot over
Zenoh on loopback (explicit endpoints, no multicast), lock-step clock."""

from __future__ import annotations

import json

import numpy as np
import pytest

import swarmftc
from conftest import base_dict
from test_scenario_errors import _toml

pytest.importorskip("zenoh")


def test_lockstep_processes_reproduce_the_simulation(tmp_path):
    data = base_dict(sim={"duration": 20.0, "dt": 0.01, "seed": 4})
    data["graph"] = {"kind": "ring_chords"}
    data["faults"][0]["start"] = 12.0
    path = tmp_path / "short.toml"
    path.write_text(_toml(data))
    from swarmftc.runtime.launch import launch

    remote = launch(path, tmp_path / "out")
    local = swarmftc.simulate(swarmftc.load_scenario(path))
    for name in ["x", "u", "r_norm", "mu", "xh"]:
        np.testing.assert_allclose(getattr(remote, name), getattr(local, name), atol=1e-9,
                                   rtol=0, equal_nan=True, err_msg=name)
    a, b = remote.summary(), local.summary()
    assert a["detections"] == b["detections"] and a["exclusions"] == b["exclusions"]
    assert a["resizes"] == b["resizes"] and a["final"]["team"] == [1, 3, 4, 5]
    assert a["backend"] == "zenoh-lockstep"
    work = tmp_path / "out" / "runtime"
    for rid in [1, 2, 3, 4, 5]:
        log = np.load(work / f"robot-{rid}.npz")
        assert int(log["late"]) == 0 and json.loads(str(log["dropped"])) == {}
    assert int(np.load(work / "plant.npz")["missing"]) == 0
