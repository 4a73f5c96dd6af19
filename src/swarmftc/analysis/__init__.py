"""Metrics and figures of a :class:`~swarmftc.sim.result.Result` (the paper's Figs. 1-3, and a
sequential test's statistic),
and the calibration of thresholds on a plant (:func:`calibrate`)."""

from .calibration import Calibration, calibrate
from .figures import (
    plot_errors,
    plot_residuals,
    plot_test_statistic,
    plot_trajectories,
    save_figures,
)
from .metrics import team_errors

__all__ = ["Calibration", "calibrate", "plot_errors", "plot_residuals", "plot_test_statistic",
           "plot_trajectories", "save_figures", "team_errors"]
