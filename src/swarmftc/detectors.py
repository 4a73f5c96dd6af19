"""The sequential tests a team's design derives (``fdi.test = "cusum" | "glr"``;
:mod:`swarmftc.core.sequential`): per roster, every residual's predictor, its fault
signature and the tests' thresholds, stacked for the compiled loops as a
:class:`~swarmftc.core.records.Detector`, and the step from which they decide.
"""

from __future__ import annotations

import numpy as np

from .core import sequential as sq
from .core.records import Detector, Schedule, Sequential, new_sequential, no_detector

KINDS = {"threshold": 0, "cusum": 1, "glr": 2}
DENSE_COST = 0.5   # a dense F_k^b takes m^2 operations per residual, b products through
#                    the graph b (mean in-degree + 3) m; the dense ones vectorise, about
#                    twice as fast per operation (30 robots, 2026-12-24)


def sparse_products(m: int, links: int, block: int) -> bool:
    """Whether a team of ``m`` robots with ``links`` in-links applies ``F_k^block`` to its
    predictors as ``block`` products through the graph: where that is cheaper than one
    dense product, ``block (links / m + 3) m < DENSE_COST m^2`` (large teams, short
    blocks)."""
    return block * (links / m + 3) * m < DENSE_COST * m * m


class Detectors:
    """The sequential tests of a :class:`~swarmftc.design.TeamDesign` (one per design)."""

    def __init__(self, design):
        self.design = design
        fdi = design.scenario.fdi
        self.test = fdi.test
        self.kind = KINDS[fdi.test]
        self.block = int(fdi.block)   # steps per sample: the tests run on block sums
        self.window = max(1, round(fdi.window / (design.dt * self.block)))   # samples
        self.lags, self.stride = sq.lag_grid(self.window)
        self.nu = float(design.design_fault_size or 0.0) if self.kind == 1 else 0.0
        self._rows: dict[frozenset[int], dict] = {}
        self._groups: np.ndarray | None = None

    @property
    def active(self) -> bool:
        return self.kind > 0

    def rows(self, excluded: frozenset[int]) -> dict:
        """The roster's :func:`~swarmftc.core.sequential.roster_detector` rows (cached),
        with ``energy``: its :func:`~swarmftc.core.sequential.group_bounds`."""
        if excluded not in self._rows:
            d = self.design
            a = d.analysis(excluded)
            live = np.flatnonzero(d._live(excluded))
            rows = sq.roster_detector(
                a["lap"], live, d.m, d.ko, d.dt, d.scenario.noise.std, a["variance"],
                self.test, self.lags, d.scenario.fdi.false_alarm_rate, d.dim, self.nu,
                self.block)
            if self._groups is None:   # the full roster's rows come first (groups)
                full = rows if not excluded else self.rows(frozenset())
                self._groups = sq.energy_groups(self.lags, self.stride, full["curv"],
                                                full["gate"], d.dim)
            rows["energy"] = sq.group_bounds(rows["curv"], rows["gate"], self._groups)
            self._rows[excluded] = rows
        return self._rows[excluded]

    @property
    def groups(self) -> np.ndarray:
        """The lag groups (Q, 2) an energy bound may skip
        (:func:`~swarmftc.core.sequential.energy_groups`, of the full roster)."""
        self.rows(frozenset())
        return self._groups

    def stacked(self, keys: list[frozenset[int]]) -> Detector:
        """The :class:`~swarmftc.core.records.Detector` of the rosters ``keys`` (plan ids)."""
        if not self.active:
            return no_detector(len(keys), self.design.m)
        rows = [self.rows(k) for k in keys]
        fields = ("deg", "lift", "out", "gain", "inv_std", "fit", "mode", "curv", "gate", "energy",
                  "alpha", "beta", "limit")
        # C order whatever the rows' (the lag columns are fancy-indexed): one type
        # signature of the compiled loops for every test, so one compilation
        arrays = {f: np.ascontiguousarray(np.stack([r[f] for r in rows])) for f in fields}
        d = self.design
        sparse = sparse_products(d.m, len(d.nbr_idx), self.block)
        return Detector(self.kind, self.nu, self.block, sparse, self.lags, self.stride,
                        self.groups, **arrays)

    def settle_steps(self, excluded: frozenset[int] = frozenset()) -> int:
        """Steps the roster's predictors take to settle (``settle`` samples, and the rest
        of a block for a predictor that starts inside one)."""
        return self.rows(excluded)["settle"] * self.block + self.block - 1

    def arm_step(self) -> int:
        """Step from which the full roster's tests decide: once its initial error is
        negligible, then after the predictors' own transients (``settle``)."""
        d = self.design
        std = np.sqrt(d.analysis()["variance"])
        return sq.arm_step(d.plan().decay, std, d.n_steps) + self.settle_steps()

    def rearm_step(self, excluded: frozenset[int], start: int) -> int:
        """Step from which the tests of the roster without ``excluded``, whose predictors
        start at step ``start``, decide: once those have settled."""
        return start + self.settle_steps(excluded)

    def state(self, lead: tuple[int, ...]) -> Sequential:
        """Fresh per-observer state for observers of shape ``lead`` (..., m)."""
        d = self.design
        if not self.active:
            return new_sequential(lead)
        seq = new_sequential(lead, d.m, sq.ring_levels(self.stride), d.dim, self.arm_step(),
                             sq.RING)
        seq.limit[...] = self.rows(frozenset())["limit"]
        return seq

    def restart(self, fdi: Schedule, slot: int, excluded: frozenset[int], step: int,
                until: int) -> None:
        """Observer ``slot`` of the schedule ``fdi`` (one trial's) switched at ``step`` to
        the roster without ``excluded``: its predictors and every robot's test start again
        (:func:`~swarmftc.core.sequential.restart_test`, as after an isolation), and it
        decides from ``until`` (the switch's transient over) or once the predictors have
        settled, if later."""
        if not self.active:
            return
        fdi.seq_zh[slot] = 0.0   # restart_test for every robot (numpy: ``fdi`` may be views)
        fdi.seq_count[slot] = 0
        fdi.seq_stat[slot] = -np.inf
        fdi.seq_total[slot] = 0.0
        fdi.seq_power[slot] = 0.0
        fdi.seq_sums[slot] = 0.0
        fdi.seq_held[slot] = -np.inf
        fdi.seq_acc[slot] = 0.0
        fdi.seq_limit[slot] = self.rows(excluded)["limit"]
        fdi.seq_arm_at[slot] = max(int(until), self.rearm_step(excluded, int(step)))

    def expected_delay(self, norm: float, max_samples: int = 100_000) -> float | None:
        """Delay (s) at which the noise-free path of the test in use crosses its threshold
        for a constant fault of norm ``norm`` (m/s), at the last observer of the full
        roster (the statistic's mean path: ``D = norm C``, the signature's own fit); None
        beyond ``max_samples``. Noise spreads the measured delays around it (for cusum
        below about half its design size it is no guide: there the noise, not the mean,
        carries the statistic across)."""
        if not self.active:
            return None
        rows = self.rows(frozenset())
        fit = rows["fit"]
        live = rows["inv_std"] > 0
        lags = np.arange(1, max_samples + 1)
        worst = 0.0
        for i, k in zip(*np.nonzero(live)):
            if i == k:
                continue
            curv = sq.signature_curvature(fit[i, k], lags)
            stat = sq.log_ratio((norm * curv) ** 2, curv, self.test, self.design.dim, self.nu)
            hit = np.flatnonzero(stat >= rows["limit"][k])
            if not len(hit):
                return None
            p, q = fit[i, k]
            lead = max(0.0, -p / q) if q > 0 else 0.0  # where the signature starts
            worst = max(worst, (hit[0] + 1 + lead) * self.block * self.design.dt)
        return worst
