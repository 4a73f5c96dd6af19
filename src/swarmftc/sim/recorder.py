"""Buffers for the time series every backend records (one layout, one Result)."""

from __future__ import annotations

import numpy as np


class Recorder:
    """Recorded samples at steps ``0, every, 2 every, ...`` and the last step.

    x (R, m, n) positions; r_norm, mu (R, m, c) residual norms and thresholds as
    [observer, robot], for the robots at roster positions ``columns`` (c,) (every robot
    unless given); xh (R, m, m, n) estimates (empty if not recorded); est_err (R, m)
    each observer's worst position-estimate error over its roster; u (R, m, n) commands;
    heading (R, m) rad: each unicycle's heading (empty for robots without one);
    stat, stat_limit (R, m, c) as r_norm: the sequential test's statistic (``fdi.test``
    "cusum" or "glr": :func:`~swarmftc.core.sequential.sequential_row`) and its threshold
    ``log A``, both log-likelihood ratios, NaN while the thresholds decide (empty unless
    ``statistics``). Every entry is written by the backend (NaN where a quantity does not
    exist). Residuals and estimates can be left out (empty arrays), as batches of trials
    do.
    """

    def __init__(self, n_steps: int, every: int, m: int, n: int, estimates: bool,
                 residuals: bool = True, headings: bool = False,
                 columns: np.ndarray | None = None, statistics: bool = False):
        self.every = every
        self.columns = (np.arange(m) if columns is None
                        else np.asarray(columns, dtype=np.int64))
        c = len(self.columns)
        steps = np.arange(0, n_steps + 1, every)
        if steps[-1] != n_steps:  # the last step is always recorded
            steps = np.append(steps, n_steps)
        self.steps = steps
        count = len(steps)
        self.x = np.empty((count, m, n))
        self.u = np.empty((count, m, n))
        self.r_norm = np.empty((count if residuals else 0, m, c))
        self.mu = np.empty((count if residuals else 0, m, c))
        self.est_err = np.empty((count, m))
        self.xh = np.empty((count if estimates else 0, m, m, n))
        self.heading = np.empty((count if headings else 0, m))
        rows = count if residuals and statistics else 0
        self.stat = np.empty((rows, m, c))
        self.stat_limit = np.empty((rows, m, c))
