"""Monte Carlo sweeps: a grid of scenario variations, many trials each, run in parallel."""

from .runner import run_sweep
from .spec import SweepSpec, load_sweep

__all__ = ["SweepSpec", "load_sweep", "run_sweep"]
