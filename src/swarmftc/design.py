"""Everything a team derives from its scenario before it moves: the shared design.

Every robot (and every backend) builds the same :class:`TeamDesign`: graph arrays, gains,
mission tables, and per roster (the team less the robots an observer has excluded) the
formation offsets and thresholds. ``Delta_d_max`` is given or computed here (eq. 36 for
``"paper"`` thresholds, the same argument with the thresholds in use otherwise).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from .core import errordynamics as ed
from .core import thresholds as th
from .core.envelope import Decay
from .errors import DesignError, ScenarioError
from .faults import magnitude
from .mission import centroid_table, formation_offsets
from .scenario import Scenario, as_scenario
from .topology import Topology
from .validation import required_initial_bound

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RosterPlan:
    """What an observer uses while its roster is ``live`` (m,) bool.

    offsets (m, n): ``xd_k = sigma_1d + offsets[k]``; steady (m, m) and decay
    (:class:`~swarmftc.core.envelope.Decay`, [step, observer, robot]): thresholds, steady
    NaN outside live x live. hold_steps: how long an
    observer that has just resized to this roster keeps its previous thresholds where they
    are larger (five time constants of the roster's slowest error mode), where the switch
    is not derived exactly (:meth:`TeamDesign.transition`).
    """

    live: np.ndarray
    offsets: np.ndarray
    steady: np.ndarray
    decay: Decay
    hold_steps: int = 0

    def thresholds_at(self, step: int, row: int) -> np.ndarray:
        return self.steady[row] + self.decay.row(step, row)


EXCESS_CHUNK = 4_000_000   # entries of a switch's terms compared at once


def _nbytes(value: tuple | None) -> int:
    """Bytes of the arrays in a switch's step-free part (:meth:`TeamDesign._transition_excess`)."""
    return 0 if value is None else sum(a.nbytes for a in value if isinstance(a, np.ndarray))


def _plan_nbytes(plan: RosterPlan) -> int:
    """Bytes of the arrays of a :class:`RosterPlan`."""
    return _nbytes((plan.live, plan.offsets, plan.steady)) + plan.decay.nbytes


def _excess_over(term: Decay, own: Decay, step: int, start: int, horizon: int) -> np.ndarray:
    """``max(0, sup_t (|term[t]| - |own[step + t]|))`` (m, m) over ``start <= t < horizon``:
    step by step (in chunks of :data:`EXCESS_CHUNK` entries) up to where both are in their
    geometric tails, then in closed form (their difference stays below its value there
    times the rates' ratio over the rest)."""
    m = term.shape[0]
    out = np.zeros((m, m))
    t = start
    stop = min(horizon, max(start, term.start, own.start - step))
    chunk = max(EXCESS_CHUNK // (m * m), 1)
    while t < stop:
        steps = np.arange(t, min(t + chunk, stop))
        diff = np.abs(term.series(steps)) - np.abs(own.series(steps + step))
        np.maximum(out, diff.max(axis=0), out=out)
        t = int(steps[-1]) + 1
    if t < horizon and t < term.end:
        left = np.abs(term.at(t))
        ratio = 1.0
        if own.start <= step + t and step + horizon <= own.end and own.rate > 0:
            ratio = max(1.0, (term.rate / own.rate) ** (horizon - t))
            left = left * ratio - np.abs(own.at(step + t))
        np.maximum(out, left, out=out)
    return out


class TeamDesign:
    """The design shared by all robots of a scenario (see module docstring)."""

    def __init__(self, scenario: Scenario | str | Path | Mapping):
        scenario = self.scenario = as_scenario(scenario)
        self.topology = Topology(tuple(scenario.team.ids), scenario.edges)
        self.ids = self.topology.ids
        self.m = self.topology.size
        self.dim = scenario.team.dim
        self.ko = scenario.gains.observer
        self.kc = scenario.gains.control
        self.dt = scenario.sim.dt
        self.n_steps = scenario.n_steps
        self.nbr_ptr, self.nbr_idx = self.topology.in_neighbours_csr()
        self.edge_loss = self._edge_loss()
        self.fault_positions = [self.topology.position(f.robot) for f in scenario.faults]
        times = np.arange(self.n_steps + 1) * self.dt
        self.centroid, self.centroid_rate = centroid_table(scenario.mission.centroid, times,
                                                           self.dim)
        fdi = scenario.fdi
        self.initial_error_bound = (required_initial_bound(scenario)
                                    if fdi.initial_error_bound == "auto"
                                    else float(fdi.initial_error_bound))
        self._plans: dict[frozenset[int], RosterPlan] = {}
        self.warnings: list[str] = []
        self._notes_cache: list[str] | None = None
        self._analysis: dict[frozenset[int], dict[str, np.ndarray]] = {}
        # the step-free part of each switch (:meth:`_transition_excess`), apart from the
        # rosters' analyses: a realtime robot derives one per robot before it starts
        # (:meth:`prepare_transitions`), more than PLAN_CACHE rosters would keep
        self._transitions: dict[tuple[frozenset[int], frozenset[int]], tuple | None] = {}
        self._lock = threading.RLock()   # plans may be prepared on another thread

    def _edge_loss(self) -> np.ndarray:
        """Loss probability of each in-link (nnz,), aligned with ``nbr_idx``."""
        links = self.scenario.links
        loss = np.full(len(self.nbr_idx), links.loss)
        pos = self.topology.position
        for entry in links.lossy:
            j, i = pos(entry.link[0]), pos(entry.link[1])
            row = self.nbr_idx[self.nbr_ptr[i]:self.nbr_ptr[i + 1]]
            loss[self.nbr_ptr[i] + int(np.flatnonzero(row == j)[0])] = entry.loss
        return loss

    @cached_property
    def command_limit(self) -> float:
        """``u_max`` (m/s): every command is limited to this norm, by every observer for
        every robot (eq. 12 then saturates). For unicycles with ``robot.limit_commands``,
        the clipping-free speed (MATH.md), so that no heading ever clips a wheel of a
        healthy robot and the applied input is the ``u_hat`` the observers assume; inf
        otherwise."""
        robot = self.scenario.robot
        if robot.model == "unicycle" and robot.limit_commands:
            from .plants.unicycle import clipping_free_speed

            return clipping_free_speed(robot)
        return math.inf

    @cached_property
    def detectors(self):
        """The sequential tests (:class:`~swarmftc.detectors.Detectors`; inactive for
        ``fdi.test = "threshold"``)."""
        from .detectors import Detectors

        return Detectors(self)

    @cached_property
    def model_error(self) -> float:
        """``fdi.model_error`` (m/s per axis): the std of the plant's velocity mismatch the
        statistical thresholds allow for (a number, or read from a ``swarmftc calibrate``
        file); 0 for an exact model."""
        value = self.scenario.fdi.model_error
        if isinstance(value, str):
            from .analysis.calibration import read_model_error

            return read_model_error(self.scenario, value)
        return float(value)

    @cached_property
    def safety_params(self) -> np.ndarray:
        """(2,) ``[safety]``'s ``min_distance`` (m) and ``gamma``; zeros without it
        (``Team.safety``)."""
        sf = self.scenario.safety
        return np.zeros(2) if sf is None else np.array([sf.min_distance, sf.gamma])

    @cached_property
    def link_loss(self) -> np.ndarray:
        """Loss probability of every link as (m, m) ``[receiver, sender]`` (0: no link)."""
        out = np.zeros((self.m, self.m))
        rows = np.repeat(np.arange(self.m), np.diff(self.nbr_ptr))
        out[rows, self.nbr_idx] = self.edge_loss
        return out

    # ------------------------------------------------------------------ rosters
    def _live(self, excluded: frozenset[int]) -> np.ndarray:
        live = np.ones(self.m, bool)
        live[list(excluded)] = False
        return live

    def analysis(self, excluded: frozenset[int] = frozenset()) -> dict[str, np.ndarray]:
        """Error-dynamics arrays of a roster (live x live): ``lap``, ``variance``, ``initial``."""
        with self._lock:
            return self._analysis_of(excluded)

    def _analysis_of(self, excluded: frozenset[int]) -> dict[str, np.ndarray]:
        if excluded in self._analysis:
            self._analysis[excluded] = self._analysis.pop(excluded)  # most recently used last
        else:
            if len(self._analysis) >= self.PLAN_CACHE:
                self._analysis.pop(next(iter(self._analysis)))
            lap = self.topology.laplacian(self._live(excluded))
            out: dict[str, np.ndarray] = {"lap": lap}
            if self.scenario.noise.std > 0:
                out["variance"] = ed.residual_variance(lap, self.ko, self.dt,
                                                       self.scenario.noise.std,
                                                       process=self.model_error * self.dt)
            # the full roster's term is whole (the delay bounds read it past the run); a
            # reduced roster starts mid-run, so rows past the run's last step are never read
            horizon = self.n_steps + 1 if excluded else None
            try:
                out["initial"] = ed.initial_response(lap, self.ko, self.dt, horizon=horizon,
                                                     span=self.n_steps + 1)
            except DesignError as exc:
                raise ScenarioError(self.scenario.source, "fdi.thresholds",
                                    self.scenario.fdi.thresholds,
                                    "'constant' for this team, or a better connected graph",
                                    str(exc)) from None
            if np.any(self.edge_loss > 0) and self.scenario.fdi.thresholds == "statistical":
                live = self._live(excluded)
                loss = self.link_loss[np.ix_(live, live)]
                try:
                    out["envelope"] = ed.lossy_initial_envelope(lap, loss, self.ko, self.dt,
                                                                out["initial"])
                except DesignError as exc:
                    raise ScenarioError(self.scenario.source, "links.loss",
                                        self.scenario.links.loss, "0 for a team this size",
                                        str(exc)) from None
                if self.scenario.noise.std > 0:
                    sc = self.scenario
                    _, moments = ed.lossy_moments(lap, loss, self.ko, self.dt, sc.noise.std)
                    out["lossy_steady"] = th.lossy_steady(lap, loss, moments, sc.noise.std,
                                                          sc.fdi.false_alarm_rate, self.dt,
                                                          self.dim)
            self._analysis[excluded] = out
        return self._analysis[excluded]

    def threshold_set(self, excluded: frozenset[int] = frozenset()) -> th.ThresholdSet:
        """Thresholds of the live robots of a roster, (m_live, m_live) as [observer, robot]."""
        fdi = self.scenario.fdi
        m_live = self.m - len(excluded)
        if fdi.thresholds == "constant":
            return th.constant(m_live, fdi.constant)
        a = self.analysis(excluded)
        if fdi.thresholds == "paper":
            return th.paper(a["lap"], self.ko, self.dt, fdi.noise_bound, self.initial_error_bound,
                            lam=self._lambda(excluded))
        return th.statistical(a["lap"], self.ko, self.dt, self.scenario.noise.std,
                              fdi.false_alarm_rate, self.dim, self.initial_error_bound,
                              variance=a["variance"], initial=a.get("envelope", a["initial"]),
                              steady=a.get("lossy_steady"))

    PLAN_CACHE = 32  # rosters kept; a run with many false exclusions must not hoard memory

    def plan(self, excluded: frozenset[int] = frozenset()) -> RosterPlan:
        """Offsets and full-size thresholds of the roster without ``excluded`` positions
        (thread-safe: a realtime robot prepares the next roster's plan on another thread)."""
        with self._lock:
            return self._plan_of(excluded)

    def _plan_of(self, excluded: frozenset[int]) -> RosterPlan:
        if excluded in self._plans:
            self._plans[excluded] = self._plans.pop(excluded)  # most recently used last
        else:
            if len(self._plans) >= self.PLAN_CACHE:
                self._plans.pop(next(iter(self._plans)))
                self._analysis = {k: v for k, v in self._analysis.items()
                                  if k in self._plans or not k}
            live = self._live(excluded)
            if excluded and not self.topology.is_strongly_connected(live):
                self._split(excluded, live)
                return self._plans[excluded]
            thr = self.threshold_set(excluded)
            pos = np.flatnonzero(live)
            steady = np.full((self.m, self.m), np.nan)
            steady[np.ix_(pos, pos)] = thr.steady
            decay = thr.decay.until(self.n_steps + 1)   # a run reads no row past its last step
            if excluded:
                decay = decay.embedded(pos, self.m)
            offsets = formation_offsets(self.scenario.mission.formation, live, self.dim)
            self._plans[excluded] = RosterPlan(live, offsets, steady, decay,
                                               self._hold_steps(excluded))
        return self._plans[excluded]

    def _split(self, excluded: frozenset[int], live: np.ndarray) -> None:
        """A roster that is no longer strongly connected: its observer cannot trust its
        residuals any more, so it makes no more decisions (infinite thresholds)."""
        gone = [self.ids[p] for p in sorted(excluded)]
        msg = (f"a roster without robots {gone} is not strongly connected: an observer with it "
               "makes no more FDI decisions")
        if msg not in self.warnings:
            self.warnings.append(msg)
            log.warning(msg)
        steady = np.where(np.outer(live, live), np.inf, np.nan)
        offsets = formation_offsets(self.scenario.mission.formation, live, self.dim)
        self._plans[excluded] = RosterPlan(live, offsets, steady, Decay.none(self.m))

    def transition(self, old: frozenset[int], new: frozenset[int], step: int,
                   row: int) -> tuple[np.ndarray, int, np.ndarray]:
        """What the observer at roster position ``row`` uses after the team drops robots
        at ``step`` (one step for all: :mod:`~swarmftc.core.agreement`), switching from the
        roster without ``old`` to the one without ``new``: thresholds (m,) it holds where
        they are above the new roster's, the step until which it holds them, and its row
        of steady thresholds (m,) from then on (the new roster's, or a little above).

        Statistical thresholds on lossless links: derived for the switch
        (:meth:`switch`). Otherwise (the paper's or constant thresholds, lossy links, a
        roster that is no longer strongly connected), the rule of
        :attr:`RosterPlan.hold_steps`: the old roster's thresholds at ``step`` for five
        time constants, then the new roster's."""
        before, after = self.plan(old), self.plan(new)
        switch = self.switch(old, new, step)
        if switch is None:
            return (before.thresholds_at(step, row), step + after.hold_steps,
                    after.steady[row].copy())
        held, settle, steady = switch
        out, row_steady = np.full(self.m, np.nan), after.steady[row].copy()
        if not after.live[row]:
            return out, step, row_steady
        live = np.flatnonzero(after.live)
        p = int(np.searchsorted(live, row))
        out[live] = held[p]
        row_steady[live] = steady[p]
        return out, step + settle, row_steady

    TRANSITION_MAX_M = 20   # largest roster whose switch variance is exact (m dense Lyapunov)
    SWITCH_TOLERANCE = 1e-3   # a switch's excess variance is held until under this of the new
    SWITCH_CACHE = 4          # switches kept (one per step of a batch's trials)

    def switch(self, old: frozenset[int], new: frozenset[int],
               step: int) -> tuple[np.ndarray, int, np.ndarray] | None:
        """A switch at ``step`` (see :meth:`transition`), for the new roster's live robots:
        the thresholds held (m_n, m_n) [observer, robot], the steps they are held and the
        steady thresholds (m_n, m_n) after; None where not derived.

        After the switch the residual is the sum of the new roster's stationary process,
        what the old roster's noise carried over (its variance exact up to
        :attr:`TRANSITION_MAX_M` robots, :func:`~swarmftc.core.errordynamics.transition_excess`,
        bounded above, :func:`~swarmftc.core.errordynamics.switch_excess_bound`) and the
        initial error as the old roster left it
        (:func:`~swarmftc.core.errordynamics.switched_initial_response`). The held
        thresholds are the new quantile times the largest standard deviation plus the
        largest initial-error part, until the transient has passed (the excess variance
        under :attr:`SWITCH_TOLERANCE` of the new one, or, above
        :attr:`TRANSITION_MAX_M`, the step from which its bound only decreases; the initial
        error's fast part gone); the steady thresholds after add what is left of both
        bounds then (the quantile times the deviation's bound, and where the initial
        error's part is above the new roster's own term, the difference)."""
        key = ("switch", old, new, int(step))
        if key in self._analysis:
            return self._analysis[key]
        result = None
        if self._derives_switch(old, new):
            a_old, a_new = self.analysis(old), self.analysis(new)
            live_old, live_new = self._live(old), self._live(new)
            keep = np.flatnonzero(live_new[live_old])
            m_n = len(keep)
            powers = a_old.get("powers")   # F^t 1 of the old roster, from checkpoints
            if powers is None:
                powers = a_old.setdefault("powers", ed.OnesPowers(a_old["lap"],
                                                                  self.dt * self.ko))
            initial_args = (a_old["lap"], a_new["lap"], keep, self.ko, self.dt, step)
            if self._transition_known(old, new):   # (else a thread: 0.1-0.2 ms more)
                initial = ed.switched_initial_response(*initial_args, powers=powers)
                var, steps, slow = self._transition_excess(old, new)
            else:   # the first switch between them: both at once, each on a core
                with ThreadPoolExecutor(1) as pool:   # (compiled, without the GIL)
                    later = pool.submit(ed.switched_initial_response, *initial_args,
                                        powers=powers)
                    var, steps, slow = self._transition_excess(old, new)
                    initial = later.result()
            q = th.chi_quantile(self.scenario.fdi.false_alarm_rate, self.dt, m_n, self.dim)
            factor = self.initial_error_bound / math.sqrt(self.m)   # ||e_k|| at t = 0
            fast = initial.end if initial.is_exact or initial.end <= initial.start else (
                initial.start)
            after = max(steps, fast)
            thr = self.threshold_set(new)
            own = thr.decay   # the new roster's own term, read at step + t
            extra = _excess_over(initial.scaled(factor), own, step, after,
                                 self.n_steps + 1 - step)
            held = q * np.sqrt(var) + factor * initial.peak()
            steady = thr.steady + q * slow + extra
            result = (np.maximum(held, steady), int(after), steady)
        with self._lock:
            switches = [k for k in self._analysis if isinstance(k, tuple) and k[0] == "switch"]
            for k in switches[: max(len(switches) - self.SWITCH_CACHE + 1, 0)]:
                self._analysis.pop(k, None)
            self._analysis[key] = result
        return result

    def _derives_switch(self, old: frozenset[int], new: frozenset[int]) -> bool:
        """Whether a switch from the roster without ``old`` to the one without ``new`` is
        derived (:meth:`switch`) rather than held by the rule of
        :attr:`RosterPlan.hold_steps`."""
        fdi = self.scenario.fdi
        connected = self.topology.is_strongly_connected   # (a split roster's error has
        # no stationary variance to carry over: its observers made no decisions)
        return bool(fdi.thresholds == "statistical" and not np.any(self.edge_loss > 0)
                    and self.scenario.noise.std > 0 and old <= new
                    and connected(self._live(old)) and connected(self._live(new)))

    def prepare_transitions(self, budget: float) -> int:
        """Derive, for at most ``budget`` s, the part of each switch out of the full roster
        to one without a single robot that does not depend on its step (the noise carried
        over, :meth:`switch`), and that roster's :meth:`plan` while the plan cache keeps
        room for one more (so that none is evicted) and the plans kept, with one more of
        the last one's size, stay within :attr:`PREPARED_PLANS_BUDGET` bytes (a plan of a
        100-robot team over 6,000 steps is about 70 MB), in roster order; returns how many
        switches are ready. A realtime robot does this before it starts: derived on its
        planner thread at an isolation, the switch held the GIL for about 15 ms (the
        paper's team, before its scan was compiled) and made the next periods start up to
        15 ms late; the plan took 2.5 ms of CPU and the switch's step-dependent part 1 ms
        (8 robots), in every robot at once (all isolate within a few periods), on a
        machine that runs the whole team."""
        end = time.monotonic() + budget
        done = 0
        for l in range(self.m):
            if time.monotonic() > end:
                break
            roster = frozenset({l})
            self._transition_excess(frozenset(), roster)
            done += 1
            with self._lock:
                sizes = [_plan_nbytes(p) for p in self._plans.values()]
                room = roster in self._plans or (
                    len(sizes) < self.PLAN_CACHE - 1
                    and sum(sizes) + (sizes[-1] if sizes else 0) <= self.PREPARED_PLANS_BUDGET)
            if room:
                self.plan(roster)
        return done

    PREPARED_PLANS_BUDGET = 64 << 20   # bytes of plans prepare_transitions may leave kept

    TRANSITION_BUDGET = 64 << 20   # bytes of switches' step-free parts kept (the oldest go)

    def _transition_known(self, old: frozenset[int], new: frozenset[int]) -> bool:
        """Whether the step-free part of the switch from ``old`` to ``new`` is derived."""
        return (old, new) in self._transitions

    def _transition_excess(self, old: frozenset[int], new: frozenset[int]):
        """(variance (m_n, m_n) after the switch at its largest, the steps
        after which its excess is negligible or bounded by the third item, a standard
        deviation (m_n, m_n)) or None where the switch is not derived (see
        :meth:`transition`): exact up to
        :attr:`TRANSITION_MAX_M` robots (:func:`~swarmftc.core.errordynamics.transition_excess`),
        an upper bound above (:func:`~swarmftc.core.errordynamics.switch_excess_bound`)."""
        key = (old, new)
        if key in self._transitions:
            return self._transitions[key]
        live_old, live_new = self._live(old), self._live(new)
        if not self._derives_switch(old, new):
            result = None
        else:
            a_old, a_new = self.analysis(old), self.analysis(new)
            keep = np.flatnonzero(live_new[live_old])
            args = (a_old["lap"], a_new["lap"], keep, self.ko, self.dt, self.scenario.noise.std)
            process = self.model_error * self.dt
            if live_old.sum() <= self.TRANSITION_MAX_M:
                excess, steps = ed.transition_excess(*args, process=process,
                                                     rtol=self.SWITCH_TOLERANCE)
                result = (a_new["variance"] + excess, int(steps),
                          np.zeros_like(excess))
            else:
                result = ed.switch_excess_bound(*args, a_new["variance"], process=process,
                                                rtol=self.SWITCH_TOLERANCE)
        with self._lock:   # the oldest go first; the newest is always kept
            self._transitions[key] = result
            while (len(self._transitions) > 1 and sum(map(_nbytes, self._transitions.values()))
                   > self.TRANSITION_BUDGET):
                del self._transitions[next(iter(self._transitions))]
        return result

    def _hold_steps(self, excluded: frozenset[int]) -> int:
        if not excluded or self.scenario.fdi.thresholds == "constant":
            return 0
        return math.ceil(5.0 / (self._lambda(excluded) * self.dt))

    def _lambda(self, excluded: frozenset[int] = frozenset()) -> float:
        """``k_o min_k min Re eig(A_k)`` (1/s) of a roster: exact, or a certified lower bound
        for a large team (:func:`~swarmftc.core.errordynamics.spectral_abscissa`)."""
        key = ("lambda", excluded)
        if key not in self._analysis:
            a = self.analysis(excluded)
            decay = a.get("initial")
            if (decay is not None and decay.rate > 0 and self.m > ed.DENSE_EIGEN_LIMIT
                    and ed.nonnegative_steps(a["lap"], self.ko, self.dt)):
                value = (1.0 - decay.rate) / self.dt   # rho(F) <= rate: a lower bound
            else:
                value = self.ko * ed.spectral_abscissa(a["lap"])
            with self._lock:
                self._analysis[key] = value
        return self._analysis[key]

    # ------------------------------------------------------------ initial state
    def initial_positions(self, rng: np.random.Generator) -> np.ndarray:
        """True start positions (m, n): the slots at t = 0 plus uniform +-spread per axis."""
        spread = self.scenario.initial.spread
        slots = self.centroid[0] + self.plan().offsets
        x = slots + rng.uniform(-spread, spread, size=(self.m, self.dim))
        if self.scenario.safety is not None:
            _separate(x, slots, spread, self.scenario.safety.min_distance, rng, self.scenario)
        return x

    def initial_estimate_row(self) -> np.ndarray:
        """Every observer's initial ``yh[i, :]`` (m, n): the planned slots at t = 0."""
        return self.centroid[0] + self.plan().offsets

    # ------------------------------------------------------- detection delay
    @cached_property
    def design_fault_size(self) -> float | None:
        fdi = self.scenario.fdi
        if fdi.design_fault is not None:
            return float(fdi.design_fault)
        sizes = [magnitude(f) for f in self.scenario.faults if f.kind == "constant"]
        return min(sizes) if sizes else None

    @property
    def delay_horizon_steps(self) -> int:
        """Steps a delay bound searches by default: ten times the run's length."""
        return 10 * (self.n_steps + 1)

    def delay_bound_steps(self, fault_size: float, start: int = 0,
                          max_steps: int | None = None,
                          robots: np.ndarray | None = None) -> np.ndarray:
        """Guaranteed isolation delay (steps) (m, m) [observer, robot] of a constant fault
        (inf: none within ``max_steps``, by default :attr:`delay_horizon_steps`); (m, r) for
        the robot positions ``robots`` only."""
        cap = self.delay_horizon_steps if max_steps is None else max_steps
        return th.detection_delay_steps(self.threshold_set(), self.analysis()["lap"], self.ko,
                                        self.dt, fault_size, start, cap, robots)

    @cached_property
    def paper_lambda(self) -> float:
        return self._lambda()

    @cached_property
    def max_detection_delay(self) -> tuple[float, str]:
        """(``Delta_d_max`` in s, where it comes from)."""
        fdi = self.scenario.fdi
        if fdi.max_detection_delay != "auto":
            return float(fdi.max_detection_delay), "given"
        size = self.design_fault_size
        assert size is not None  # guaranteed by validation
        if fdi.thresholds == "paper":
            value = th.paper_eq36(self.m, self.ko, self.paper_lambda, fdi.noise_bound,
                                  self.initial_error_bound, size)
            if math.isnan(value):
                raise ScenarioError(self.scenario.source, "fdi.max_detection_delay", "auto",
                                    "a number of seconds: eq. 36 has no solution for a fault "
                                    f"of {size:.4g} m/s (eq. 37 needs at least "
                                    f"{self.paper_eq37:.4g} m/s)", "no solution")
            return value, "eq. 36"
        steps = self.delay_bound_steps(size, 0)
        off = ~np.eye(self.m, dtype=bool)
        worst = float(np.max(steps[off]))
        if not math.isfinite(worst):
            smallest = self.min_detectable_fault
            if size <= smallest:
                why = (f"a fault of {size:.4g} m/s is not guaranteed detectable with these "
                       f"thresholds (needs more than {smallest:.4g} m/s)")
            else:   # detectable, but not within the steps the bound searches
                horizon = self.delay_horizon_steps * self.dt
                why = (f"a fault of {size:.4g} m/s is guaranteed detectable (above "
                       f"{smallest:.4g} m/s), but from t = 0, where the initial error's "
                       "thresholds are largest, its guaranteed isolation delay is longer "
                       f"than the {horizon:.4g} s this bound searches (10 x sim.duration)")
            raise ScenarioError(self.scenario.source, "fdi.max_detection_delay", "auto",
                                f"a number of seconds: {why}", "no bound")
        return worst * self.dt, "bound (t_f = 0, worst robot and observer)"

    @cached_property
    def grace_steps(self) -> int:
        """Grace time in steps (``recovery.strategy = "grace"``), or -1 for ``"exclude"``."""
        rec = self.scenario.recovery
        # a grace beyond the run ends after it, as one step past the end does (and fits the
        # kernels' int64)
        return min(round(rec.grace / self.dt), self.n_steps + 1) if rec.strategy == "grace" \
            else -1

    @cached_property
    def delay_steps(self) -> int:
        """``Delta_d_max`` in steps; one step past the run's end when it is longer than the
        run (no resize falls due within it either way; and it fits the kernels' int64)."""
        return min(math.ceil(self.max_detection_delay[0] / self.dt - 1e-9), self.n_steps + 1)

    @cached_property
    def paper_eq37(self) -> float:
        return th.paper_eq37(self.m, self.ko, self.paper_lambda, self.scenario.fdi.noise_bound)

    @cached_property
    def min_detectable_fault(self) -> float:
        """Smallest constant fault every other observer is guaranteed to isolate (m/s)."""
        mdf = th.min_detectable_fault(self.threshold_set(), self.ko)
        return float(np.max(mdf[~np.eye(self.m, dtype=bool)]))

    # ------------------------------------------------------------- report
    def report(self, information: bool = False) -> dict:
        """The analysis ``swarmftc check`` prints (no simulation):
        :func:`~swarmftc.design_report.design_report` (``information``: with the
        information bound on detection delay, a few seconds more; ``check`` asks for it)."""
        from .design_report import design_report

        return design_report(self, information=information)

    def notes(self) -> list[str]:
        """What the design implies for this scenario, in plain words (also in the summary)."""
        if self._notes_cache is None:
            self._notes_cache = self.report()["notes"]
        return list(self._notes_cache)


__all__ = ["DesignError", "RosterPlan", "TeamDesign"]


START_DRAWS = 1000  # draws per robot to find a start min_distance from the others


def _separate(x: np.ndarray, slots: np.ndarray, spread: float, gap: float,
              rng: np.random.Generator, sc) -> None:
    """Redraw (in place) each start position (m, n) closer than ``gap`` to an earlier
    robot's, so that a team with ``[safety]`` starts safe."""
    for i in range(1, len(x)):
        for _ in range(START_DRAWS):
            if np.min(np.linalg.norm(x[:i] - x[i], axis=1)) >= gap:
                break
            x[i] = slots[i] + rng.uniform(-spread, spread, size=x.shape[1])
        else:
            raise ScenarioError(sc.source, "initial.spread", spread,
                                f"a spread that leaves room for robots {gap} m apart "
                                f"(safety.min_distance)",
                                f"no start found for robot {sc.team.ids[i]}")
