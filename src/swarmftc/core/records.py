"""Named state records of the compiled loops (namedtuples of arrays, compiled by numba).

One trial of a team of ``m`` robots in ``n`` axes, with roster positions as indices. The
batch loops hold the same records with a leading trial axis ``(B, ...)``; the SIMD lanes
(:mod:`swarmftc.sim.lanes`) hold the per-robot state with a trailing lane axis
``(..., L)`` and the per-trial outputs as ``(L, ...)``, blocks first. :func:`take` gives
one trial's (or block's) record from a batch's. A :class:`~swarmftc.robot.RobotNode` holds
its own observer row as a team of one slot (leading axis of length 1).

Records change only in their arrays' contents: the tuples themselves are immutable, so a
scalar that a loop updates lives in a small array (``Schedule.due``, ``Events.count``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba.core import types
from numba.extending import overload

PREFIX = 3  # channels of the sequential tests' prefix sums: sum e, sum u e, sum e^2


class PlantState(NamedTuple):
    """The robots' physical state as the loops' inline plants hold it (``Team.model``).

    x (m, n) m: each robot's (control point's) true position. heading (m,) rad: each
    unicycle's heading (zeros for single integrators). clipped (m,) int64: periods in which
    a unicycle's wheel was clipped. last (m, n) m: the positions of the previous period
    (the velocities the safety filter senses; (m, 0) without ``[safety]``). avoidance
    (m, 2) int64: periods in which a robot's safety filter changed its command, and those
    in which its constraints had no common point.
    """

    x: np.ndarray
    heading: np.ndarray
    clipped: np.ndarray
    last: np.ndarray
    avoidance: np.ndarray


class Observers(NamedTuple):
    """The observers' state (MATH.md's coordinates), by observer slot.

    yh (m, m, n) m: estimates ``yh[i, k]`` of ``y_k = x_k - int u_k`` as [observer, robot,
        axis]; yh_next (m, m, n): the next period's (the loops swap the two).
    ui (m, m, n) m: integral of each observer's estimate of each robot's input.
    U (m, n) m: integral of each robot's applied input. u (m, n) m/s: the command applied
        this period. meas (m, n) m: this period's position measurements.
    rn (m, m) m: this period's residual norms ``||r[i, k]||`` (NaN off the roster).
    """

    yh: np.ndarray
    yh_next: np.ndarray
    ui: np.ndarray
    U: np.ndarray
    u: np.ndarray
    meas: np.ndarray
    rn: np.ndarray


class Heard(NamedTuple):
    """The estimate rows the observers read in a period, by observer slot.

    yh (P, m, n) m: estimate rows; slot ``i`` reads its own row ``yh[i]`` and its
    in-neighbours' messages, the rows ``rows[ptr[i]:ptr[i + 1]]``, whose roster positions
    are ``cols[ptr[i]:ptr[i + 1]]`` (an in-neighbour is heard only while the observer
    tracks it). sends (P, m) bool: which components each row carries. ptr (slots + 1,),
    rows, cols (E,) int64: CSR, the links that delivered this period.
    """

    yh: np.ndarray
    sends: np.ndarray
    ptr: np.ndarray
    rows: np.ndarray
    cols: np.ndarray


class Rosters(NamedTuple):
    """Who tracks whom, what the messages carry, and each observer's thresholds in use.

    track (m, m) bool: observer i still tracks robot k. sent (m, m) bool: the rosters the
        messages of the previous period carried, as [sender, robot].
    pending (P, 2) int64: (observer, robot) resizes that reach the messages after this
        period (-1: unused row). out (m,) bool: excluded by the team (applies no input).
    pid (m,) int64: each observer's roster plan (row of :class:`Plans`).
    steady (m, m) m: each observer's own row of steady thresholds.
    hold (m, m) m, hold_until (m,) step: thresholds an observer keeps after a resize where
        they are larger, until that step.
    """

    track: np.ndarray
    sent: np.ndarray
    pending: np.ndarray
    out: np.ndarray
    pid: np.ndarray
    steady: np.ndarray
    hold: np.ndarray
    hold_until: np.ndarray


class Sequential(NamedTuple):
    """The sequential tests' state (:mod:`swarmftc.core.sequential`), by observer slot;
    arrays of no entries where the scenario uses the threshold test.

    zh (m, m, m, n) m: each observer's predictor of each residual's error state, as
        [observer, robot, state, axis]. total (m, m, n) m: ``sum x_u e_u`` of the
        innovations since the test started; power (m, m, 2): ``x_u`` (the slow mode's
        regressor) and ``sum x_u^2``; count (m, m) int64: how many, per test (a test restarts
        after an isolation). sums (m, m, R, RING, 3, n): the normalised innovations'
        prefix sums ``sum e``, ``sum u e`` and ``sum e^2``, at level ``r`` of ``R`` those of
        every ``2^r``-th sample, the last ``RING``
        (:func:`~swarmftc.core.sequential.lag_grid`).
    arm_at (m,) int64: step from which the test decides (before: the thresholds).
    stat (m, m): the statistic (log likelihood ratio), the largest of ``held``; limit
        (m, m): its threshold per robot, of each observer's roster (inf: off it).
    held (m, m, R): per stride level, the largest statistic of its lags at their last test
        (a lag of stride ``2^r`` is tested every ``2^r`` samples; -inf before any).
    acc (m, m, n) m: each residual's sum over the block so far (a sample is the sum of
        ``block`` residuals, :class:`Detector`).
    """

    zh: np.ndarray
    total: np.ndarray
    power: np.ndarray
    count: np.ndarray
    sums: np.ndarray
    arm_at: np.ndarray
    stat: np.ndarray
    limit: np.ndarray
    held: np.ndarray
    acc: np.ndarray


def new_sequential(lead: tuple[int, ...], m: int = 0, levels: int = 0, dim: int = 0,
                   arm_at: int = 0, ring: int = 0) -> Sequential:
    """Sequential-test state for observers of shape ``lead`` (leading axes, then observer)
    of a team of ``m`` robots in ``dim`` axes, prefix sums at ``levels`` strides of
    ``ring`` slots each; ``dim = 0``: none (the threshold test)."""
    m = m if dim else 0
    return Sequential(np.zeros((*lead, m, m, dim)), np.zeros((*lead, m, dim)),
                      np.zeros((*lead, m, 2)), np.zeros((*lead, m), dtype=np.int64),
                      np.zeros((*lead, m, levels if dim else 0, ring, PREFIX, dim)),
                      np.full(lead, arm_at, dtype=np.int64), np.zeros((*lead, m)),
                      np.full((*lead, m), np.inf),
                      np.full((*lead, m, levels if dim else 0), -np.inf),
                      np.zeros((*lead, m, dim)))


class Schedule(NamedTuple):
    """The FDI schedule (eq. 25, 29 and the grace strategy), as [observer, robot].

    suspect (m, m) bool: isolated, not cleared. cond_prev (m, m) bool: eq. 25's condition
        at the previous period. resize_at, decide_at (m, m) int64: step of the scheduled
        resize and grace decision (-1: none).
    due (2,) int64: the trial's next resize step and next grace decision step (largest
        int64: none); a loop stops at a due resize, which Python applies.
    seq_*: the sequential tests' state, the fields of a :class:`Sequential` (flat: numba's
    parallel loops take no record inside a record).
    """

    suspect: np.ndarray
    cond_prev: np.ndarray
    resize_at: np.ndarray
    decide_at: np.ndarray
    due: np.ndarray
    seq_zh: np.ndarray
    seq_total: np.ndarray
    seq_power: np.ndarray
    seq_count: np.ndarray
    seq_sums: np.ndarray
    seq_arm_at: np.ndarray
    seq_stat: np.ndarray
    seq_limit: np.ndarray
    seq_held: np.ndarray
    seq_acc: np.ndarray


class Detector(NamedTuple):
    """The sequential tests' constants (:mod:`swarmftc.core.sequential`) per roster plan;
    arrays of no entries for the threshold test (``kind`` 0).

    kind: 0 threshold, 1 cusum, 2 glr. design: cusum's fault norm (m/s). block: steps per
    sample (a sample is the sum of ``block`` consecutive residuals). sparse: the predictors
    apply ``F_k`` through the graph ``block`` times (with ``deg``), not ``lift`` (the
    cheaper, :class:`~swarmftc.detectors.Detectors`). lags (G,), stride (G,)
    int64: the lags tested (samples) and every how many samples. groups (Q, 2) int64: the
    lag groups an energy bound may skip, [first, end) indices into ``lags``
    (:func:`~swarmftc.core.sequential.energy_groups`). deg (P, m): each roster's
    in-degrees. lift (P, m, m, m): each roster's
    ``F_k^block`` [robot, row, column]; out (P, m, m, m): each residual's output row over a
    block [observer, robot, state]; gain (P, m, m, m): each residual's predictor gain
    [observer, robot, state]; inv_std (P, m, m) 1/m: its innovations'
    ``1 / sqrt(S)`` (0 off the roster); fit (P, m, m, 2): the signature ``p + q j`` per m/s;
    mode (P, m, m): each predictor's slowest mode;
    curv (P, m, m, G): ``C`` per lag; gate (P, m, m, G): ``1 / |D|^2`` at which a lag's
    simple bound reaches the threshold (:func:`~swarmftc.core.sequential.sequential_row`);
    energy (P, m, m, Q): per group, the bound on ``|D|^2 gate`` per unit of the window's
    energy (:func:`~swarmftc.core.sequential.group_bounds`);
    alpha, beta (P, m, m, G, J): glr's per-scale factors;
    limit (P, m): the log threshold per robot (inf off the roster).
    """

    kind: int
    design: float
    block: int
    sparse: bool
    lags: np.ndarray
    stride: np.ndarray
    groups: np.ndarray
    deg: np.ndarray
    lift: np.ndarray
    out: np.ndarray
    gain: np.ndarray
    inv_std: np.ndarray
    fit: np.ndarray
    mode: np.ndarray
    curv: np.ndarray
    gate: np.ndarray
    energy: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    limit: np.ndarray


def no_detector(plans: int, m: int) -> Detector:
    """The threshold test's (empty) :class:`Detector` for ``plans`` plans of ``m`` robots."""
    z = np.zeros((plans, 0, 0, 0))
    return Detector(0, 0.0, 1, False, np.zeros(0, dtype=np.int64),
                    np.zeros(0, dtype=np.int64), np.zeros((0, 2), dtype=np.int64),
                    np.zeros((plans, 0)), z, z, z,
                    np.zeros((plans, 0, 0)), z, np.zeros((plans, 0, 0)), z, z, z,
                    np.zeros((plans, 0, 0, 0, 0)),
                    np.zeros((plans, 0, 0, 0, 0)), np.full((plans, m), np.inf))


class Plans(NamedTuple):
    """The roster plans in use, stacked by plan id (shared by every trial of a batch).

    offsets (P, m, n) m: formation offsets, ``xd_k = sigma_1d + offsets[k]``.
    decay (R, m, m), table_rows (P, 2) int64 (first row, count), tail_base (P, m, m) m,
        tail_rate (P,), tail_span (P, 2) int64 (start, end steps): each plan's decaying
        threshold term [observer, robot] as a :class:`~swarmftc.core.envelope.Decay` (its
        table ``decay[first:first + count]``, base, rate, start and end). The tables are
        stored one after another, each at its own length (:func:`stack_plans`).
    det_*: the sequential tests' constants, the fields of a :class:`Detector` (flat, as
    in :class:`Schedule`).
    """

    offsets: np.ndarray
    decay: np.ndarray
    table_rows: np.ndarray
    tail_base: np.ndarray
    tail_rate: np.ndarray
    tail_span: np.ndarray
    det_kind: int
    det_design: float
    det_block: int
    det_sparse: bool
    det_lags: np.ndarray
    det_stride: np.ndarray
    det_groups: np.ndarray
    det_deg: np.ndarray
    det_lift: np.ndarray
    det_out: np.ndarray
    det_gain: np.ndarray
    det_inv_std: np.ndarray
    det_fit: np.ndarray
    det_mode: np.ndarray
    det_curv: np.ndarray
    det_gate: np.ndarray
    det_energy: np.ndarray
    det_alpha: np.ndarray
    det_beta: np.ndarray
    det_limit: np.ndarray


def stack_plans(offsets: list[np.ndarray], decays: list, det: Detector | None = None) -> Plans:
    """:class:`Plans` of rosters with formation offsets (m, n) and decaying terms
    (:class:`~swarmftc.core.envelope.Decay`) each; the tables one after another at their own
    lengths (a table of no rows takes one row of zeros: what
    :func:`~swarmftc.core.envelope.decay_at` reads past a table is its last row)."""
    m = decays[0].shape[0]
    counts = np.array([max(len(d.table), 1) for d in decays], dtype=np.int64)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    table = np.zeros((int(counts.sum()), m, m))
    for v, d in enumerate(decays):
        if len(d.table):
            table[first[v]: first[v] + len(d.table)] = d.table
    return Plans(np.stack(offsets), table, np.stack([first, counts], axis=1),
                 np.stack([d.base for d in decays]),
                 np.array([d.rate for d in decays], dtype=float),
                 np.array([[d.start, d.end] for d in decays], dtype=np.int64),
                 *(no_detector(len(decays), m) if det is None else det))


class Team(NamedTuple):
    """What every robot shares and nothing changes: graph, links, mission, gains, delays.

    ptr (m + 1,), idx (E,) int64: in-neighbours as CSR (robot i hears idx[ptr[i]:ptr[i+1]]).
    edge_loss (E,): each in-link's message-loss probability; lossy: any of them > 0.
    centroid, centroid_rate (T, n): desired centroid (m) and its rate (m/s) per step.
    ko, kc (1/s): observer and control gains; dt (s): control period.
    delay_steps: ``Delta_d_max`` in steps; grace_steps: grace time in steps (-1: exclude).
    integrate: the loop steps the plant inline (False: a plant outside the loop steps the
        robots between periods). model: which inline plant (:mod:`swarmftc.plants.inline`:
        0 single integrator, 1 unicycle); geometry (4,): a unicycle's control offset m,
        wheel radius m, wheel base m and max wheel speed rad/s.
    u_max (m/s): the command limit, ``||u_hat|| <= u_max`` (inf: none).
    safety (2,): the safety filter's ``min_distance`` m and ``gamma`` (zeros: no filter;
    :mod:`swarmftc.core.safety`).
    """

    ptr: np.ndarray
    idx: np.ndarray
    edge_loss: np.ndarray
    lossy: bool
    centroid: np.ndarray
    centroid_rate: np.ndarray
    ko: float
    kc: float
    dt: float
    delay_steps: int
    grace_steps: int
    integrate: bool
    u_max: float
    model: int
    geometry: np.ndarray
    safety: np.ndarray


class Inputs(NamedTuple):
    """One trial's exogenous inputs of a chunk of steps from ``first``.

    noise (K, m, n) m: measurement noise; gain (K, m) and bias (K, m, n) m/s: fault
    effects on the applied input; seed: the trial's seed (lost messages). wheel_gain,
    wheel_bias (K, m, 2) (rad/s): a unicycle's wheel faults (left, right;
    :func:`~swarmftc.faults.wheel_effect`), (0, m, 2) for plants without wheels.
    """

    first: int
    noise: np.ndarray
    gain: np.ndarray
    bias: np.ndarray
    seed: int
    wheel_gain: np.ndarray
    wheel_bias: np.ndarray


class Recording(NamedTuple):
    """Recorder buffers (:class:`~swarmftc.sim.recorder.Recorder`), sampled at steps
    ``0, every, 2 every, ...`` and ``last``.

    x, u (R, m, n): positions (m) and commands (m/s); rn, mu (R or 0, m, c) m: residual
    norms and thresholds of the robots at positions ``cols`` (c,) (a batch: (B, c)); est
    (R, m) m: each
    observer's worst estimation error; xh (R or 0, m, m, n) m: estimates; heading
    (R or 0, m) rad: unicycles' headings; stat, stat_limit (R or 0, m, c): the sequential
    test's statistic and its threshold (log-likelihood ratios; NaN while the thresholds
    decide), recorded for the sequential tests only.
    """

    every: int
    last: int
    x: np.ndarray
    u: np.ndarray
    rn: np.ndarray
    mu: np.ndarray
    est: np.ndarray
    xh: np.ndarray
    heading: np.ndarray
    stat: np.ndarray
    stat_limit: np.ndarray
    cols: np.ndarray


class Events(NamedTuple):
    """FDI events: rows (E, 4) int64 of (step, observer, robot, kind) by roster position
    (kind: ``ISOLATED`` or ``CLEARED``); count (1,): rows written."""

    rows: np.ndarray
    count: np.ndarray


class Scratch(NamedTuple):
    """Per-period working arrays; rows by thread where observers run in parallel.

    mu (threads, m) m: one observer's thresholds. acc (threads, m, n), cnt (threads, m):
    neighbour sums and counts (eq. 14). heard (E,) and heard_ptr (m + 1,) int64: the
    in-links whose messages arrived this period, as CSR (lossy links). scale (threads, m):
    each command's factor under the command limit (ones without one).
    xd (P, m, n) m: desired positions of each plan's roster; xd_dot (m, n) m/s: their rate.
    n_iso, n_clr (m,) int64 and iso, clr (m, m) int64: each observer's isolated and
    cleared robots this period; due (m,) int64: the earliest resize step each observer
    scheduled this period (-1: none).
    """

    mu: np.ndarray
    acc: np.ndarray
    cnt: np.ndarray
    heard: np.ndarray
    heard_ptr: np.ndarray
    scale: np.ndarray
    xd: np.ndarray
    xd_dot: np.ndarray
    n_iso: np.ndarray
    n_clr: np.ndarray
    iso: np.ndarray
    clr: np.ndarray
    due: np.ndarray
    sensed: np.ndarray
    present: np.ndarray
    trusted: np.ndarray
    ca: np.ndarray
    cb: np.ndarray


def take(record, b):
    """Trial (or block) ``b`` of a batch record: every array field indexed by ``b``, a
    record field taken the same way, scalars as they are (compiled code; this Python
    version does the same)."""
    return type(record)(*(f[b] if isinstance(f, np.ndarray) else f for f in record))


@overload(take, inline="always")
def _take(record, b):  # pragma: no cover - compiled
    cls = record.instance_class
    parts = [f"record.{f}[b]" if isinstance(t, types.Array) else f"record.{f}"
             for f, t in zip(record.fields, record.types)]
    scope = {"cls": cls}
    exec(f"def impl(record, b):\n    return cls({', '.join(parts)})", scope)
    return scope["impl"]


NO_STEP = np.iinfo(np.int64).max  # no resize or decision due


class CompiledEntry:
    """A compiled function's machine-code entry for one fixed set of argument types,
    called without the dispatcher's per-call type resolution (which costs about 2 us per
    namedtuple record: a robot's period takes seven). Built from the first call's
    arguments; every later call must pass arguments of exactly those types (the records a
    :class:`~swarmftc.robot.RobotNode` builds the same way every period).
    ``check=True`` verifies that on every call (for tests; slow)."""

    def __init__(self, dispatcher, args: tuple, check: bool = False):
        self.dispatcher = dispatcher
        self.signature = self._types(args)
        dispatcher.compile(self.signature)
        self._entry = dispatcher.overloads[self.signature].entry_point
        self.check = check

    def _types(self, args: tuple) -> tuple:
        return tuple(self.dispatcher.typeof_pyval(a) for a in args)

    def __call__(self, *args):
        if self.check and self._types(args) != self.signature:
            raise TypeError(f"{self.dispatcher.__name__}: argument types changed from "
                            f"{self.signature} to {self._types(args)}")
        return self._entry(*args)


def new_schedule(shape: tuple[int, ...], due_shape: tuple[int, ...] | None = None,
                 seq: Sequential | None = None) -> Schedule:
    """An empty FDI schedule with [observer, robot] arrays of ``shape`` (nothing suspected
    or scheduled); ``due`` (..., 2) per trial, of ``due_shape`` (default: shape[:-2]);
    ``seq``: the sequential tests' state (default: none)."""
    due = (shape[:-2] if due_shape is None else due_shape) + (2,)
    if seq is None:
        seq = new_sequential(shape[:-1])
    return Schedule(np.zeros(shape, dtype=np.bool_), np.zeros(shape, dtype=np.bool_),
                    np.full(shape, -1, dtype=np.int64), np.full(shape, -1, dtype=np.int64),
                    np.full(due, NO_STEP, dtype=np.int64), *seq)


def wheel_geometry(robot) -> np.ndarray:
    """(4,) of a scenario's ``[robot]``: control offset m, wheel radius m, wheel base m,
    max wheel speed rad/s (``Team.geometry``)."""
    return np.array([robot.control_offset, robot.wheel_radius, robot.wheel_base,
                     robot.max_wheel_speed], dtype=float)


def team_record(design, integrate: bool = True, model: int = 0) -> Team:
    """The :class:`~swarmftc.core.records.Team` constants of a design, for the inline
    plant ``model`` (:mod:`swarmftc.plants.inline`)."""
    d, geometry = design, wheel_geometry(design.scenario.robot)
    return Team(d.nbr_ptr, d.nbr_idx, d.edge_loss, bool(np.any(d.edge_loss > 0)), d.centroid,
                d.centroid_rate, d.ko, d.kc, d.dt, d.delay_steps, d.grace_steps, integrate,
                d.command_limit, int(model), geometry, d.safety_params)


def new_scratch(design, plans: int, threads: int = 1,
                trials: tuple[int, ...] = ()) -> Scratch:
    """Scratch of ``trials`` (shape of the leading axes) trials for ``plans`` roster plans
    and ``threads`` threads per trial."""
    m, n, b = design.m, design.dim, trials
    links = len(design.nbr_idx)
    return Scratch(np.empty((*b, threads, m)), np.empty((*b, threads, m, n)),
                   np.empty((*b, threads, m)), np.zeros((*b, links), dtype=np.int64),
                   np.zeros((*b, m + 1), dtype=np.int64), np.ones((*b, threads, m)),
                   np.empty((*b, plans, m, n)), np.empty((*b, m, n)),
                   np.zeros((*b, m), dtype=np.int64), np.zeros((*b, m), dtype=np.int64),
                   np.zeros((*b, m, m), dtype=np.int64), np.zeros((*b, m, m), dtype=np.int64),
                   np.full((*b, m), -1, dtype=np.int64), np.zeros((*b, 2, m, n)),
                   np.ones((*b, m), dtype=np.bool_), np.ones((*b, m), dtype=np.bool_),
                   np.zeros((*b, m, n)), np.zeros((*b, m)))
