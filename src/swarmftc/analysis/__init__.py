"""Metrics and figures of a :class:`~swarmftc.sim.result.Result` (the paper's Figs. 1-3, and a
sequential test's statistic),
and the calibration of thresholds on a plant (:func:`calibrate`). Each name is imported on
first use (:mod:`swarmftc.lazy`): the figures' matplotlib only when a figure is drawn."""

from typing import TYPE_CHECKING

from ..lazy import lazy_names

if TYPE_CHECKING:
    from .calibration import Calibration, calibrate
    from .figures import (
        plot_errors,
        plot_residuals,
        plot_test_statistic,
        plot_trajectories,
        save_figures,
    )
    from .metrics import team_errors

__getattr__, __dir__ = lazy_names(__name__, globals(), {
    "Calibration": ".calibration", "calibrate": ".calibration", "plot_errors": ".figures",
    "plot_residuals": ".figures", "plot_test_statistic": ".figures",
    "plot_trajectories": ".figures", "save_figures": ".figures", "team_errors": ".metrics"})

__all__ = ["Calibration", "calibrate", "plot_errors", "plot_residuals", "plot_test_statistic",
           "plot_trajectories", "save_figures", "team_errors"]
