"""What a process imports: a robot's and the plant's only what they use (a restarted plant
on a loaded machine is back sooner: ``benchmarks/bench_hosts.py --load``), and every public
name, imported on first use (:mod:`swarmftc.lazy`), is the object its module defines."""

from __future__ import annotations

import importlib
import json
import subprocess
import sys

import pytest

import swarmftc
from conftest import PAPER

# imported by the figures, the sweep's statistics, the lossy links' thresholds and the
# graph helpers: none of it is a robot's or the plant's work
UNUSED_BY_THE_RUNTIME = ("matplotlib", "scipy.stats", "scipy.optimize", "networkx",
                         "pandas", "pyarrow", "xarray", "swarmftc.analysis.figures",
                         "swarmftc.sweep")


def test_a_robots_and_the_plants_process_import_only_what_they_use():
    code = f"""
import json, sys
from swarmftc.runtime import plant_proc, robot_proc
from swarmftc import TeamDesign, load_scenario
from swarmftc.robot import RobotNode
design = TeamDesign(load_scenario({str(PAPER)!r}))
RobotNode(design, 1)
plant_proc.PlantInputs(design)
print(json.dumps([m for m in {UNUSED_BY_THE_RUNTIME!r} if m in sys.modules]))
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert json.loads(proc.stdout.strip().splitlines()[-1]) == []


@pytest.mark.parametrize("package", ["swarmftc", "swarmftc.analysis"])
def test_every_public_name_is_its_modules_object(package):
    mod = importlib.import_module(package)
    for name in mod.__all__:
        value = getattr(mod, name)
        assert name in dir(mod)
        home = getattr(value, "__module__", None)
        if home is not None and not isinstance(value, type(swarmftc)):
            assert getattr(importlib.import_module(home), name) is value, name
    with pytest.raises(AttributeError, match="has no attribute 'no_such_name'"):
        mod.no_such_name  # noqa: B018


def test_the_simulate_function_stays_the_packages_simulate():
    import swarmftc.simulate  # the module of the same name, imported again

    assert callable(swarmftc.simulate) and swarmftc.simulate.__name__ == "simulate"
    assert isinstance(swarmftc.plants, type(swarmftc))
    assert isinstance(swarmftc.analysis, type(swarmftc))
