"""The compiled core stays readable: no compiled function takes more than 12 parameters
(state travels in the named records of :mod:`swarmftc.core.records`)."""

from __future__ import annotations

import importlib
import inspect
import pkgutil

from numba.core.registry import CPUDispatcher

import swarmftc

LIMIT = 12


def compiled_functions():
    """Every numba-compiled function defined in the swarmftc package: (name, parameters)."""
    found = {}
    for info in pkgutil.walk_packages(swarmftc.__path__, "swarmftc."):
        try:
            module = importlib.import_module(info.name)
        except ImportError:  # an optional extra (Zenoh, Dask) that is not installed
            continue
        for obj in vars(module).values():
            if isinstance(obj, CPUDispatcher) and obj.py_func.__module__.startswith("swarmftc"):
                key = f"{obj.py_func.__module__}.{obj.py_func.__name__}"
                found[key] = len(inspect.signature(obj.py_func).parameters)
    return found


def test_no_compiled_function_takes_more_than_twelve_parameters():
    found = compiled_functions()
    assert len(found) > 20, found  # the scan found the core (not an empty package walk)
    assert "swarmftc.sim.engine._run_team" in found
    over = {k: v for k, v in found.items() if v > LIMIT}
    assert not over, over
