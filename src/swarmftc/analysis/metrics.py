"""Task and estimation errors of the live team over time (m)."""

from __future__ import annotations

import itertools

import numpy as np

from ..mission import task_errors


def live_masks(result) -> np.ndarray:
    """(R, m) bool: robots still in the team at each recorded time (excluded from ``t_r`` on)."""
    steps = result.steps
    live = np.ones((len(steps), result.m), dtype=bool)
    for ex in result.exclusions_steps:
        live[steps >= ex["step"], ex["position"]] = False
    return live


def team_errors(result) -> dict[str, np.ndarray]:
    """Per recorded time: ``centroid`` ``||sigma_1d - sigma_1(x)||``, ``formation``
    ``||sigma_2d - sigma_2(x)||`` over the live team, and ``estimation`` ``max_i ||xh_i - x||``
    over live observers (each over its own roster). Arrays (R,), m."""
    design = result.design
    live = live_masks(result)
    n_rec = len(result.steps)
    cen, form, est = np.empty(n_rec), np.empty(n_rec), np.empty(n_rec)
    change = np.flatnonzero(np.any(live[1:] != live[:-1], axis=1)) + 1
    bounds = [0, *change.tolist(), n_rec]
    for a, b in itertools.pairwise(bounds):
        mask = live[a]
        if not mask.any():  # every robot excluded: no team left to measure
            cen[a:b] = form[a:b] = est[a:b] = np.nan
            continue
        excluded = frozenset(np.flatnonzero(~mask).tolist())
        offsets = design.plan(excluded).offsets[mask]
        cen[a:b], form[a:b] = task_errors(result.x[a:b][:, mask],
                                          design.centroid[result.steps[a:b]], offsets)
        est[a:b] = np.nanmax(result.est_err[a:b][:, mask], axis=1)
    return {"centroid": cen, "formation": form, "estimation": est}
