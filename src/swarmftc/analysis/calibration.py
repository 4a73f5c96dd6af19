"""Thresholds under model mismatch: measure a plant's excess over the design and widen the
statistical thresholds by a stated model-error term (``swarmftc calibrate``).

The statistical design (MATH.md) assumes ``x' = u`` exactly: without a fault ``y = x - U``
is constant and the residuals are linear in the measurement noise alone. On a physics
plant the robot moves by ``dt u + e`` in a period; ``e`` (the mismatch: the wheels' lag,
slip, the body's pitch) moves ``y`` and reaches every residual about that robot. Modelled
as white with per-axis std ``sigma_m dt`` (``fdi.model_error = sigma_m``, m/s), it adds
``(sigma_m dt)^2 sum_s (F_k^s e_k)_i^2`` to the residual variance ``S[i, k]``
(:func:`~swarmftc.core.errordynamics.residual_variance`), and the chi-square thresholds for
the stated false-alarm rate follow as before.

:func:`calibrate` runs fault-free trials on the scenario's plant with FDI decisions off
(so that no false alarm excludes a robot and changes the motion), measures after the
initial-error term has settled

- the mismatch ``e = x(t + dt) - x(t) - dt u(t)`` of every robot (its RMS per axis, m/s),
- every residual's per-axis variance against the design's, and

fits ``sigma_m`` as the smallest model error whose design variance covers the measured one
for every observer-robot pair whose variance it moves appreciably (relative sensitivity at
least ``INFORMATIVE`` of the largest; the own residuals, dominated by the raw measurement
noise, estimate it poorly). A plant's mismatch need not be white: a lag's errors largely
cancel from one period to the next, so the fitted value can be far below the RMS, which is
why the fit reads the residuals, not the mismatch. The result is a TOML file a scenario
names in ``fdi.model_error``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core import errordynamics as ed
from ..errors import ScenarioError
from ..scenario import as_scenario
from ..tomlfile import read_toml

NO_DECISIONS = 1e9   # m: a constant threshold no residual reaches (calibration runs)
INFORMATIVE = 0.25   # residuals whose variance a model error moves at least this share
                     # of the most sensitive one's (relative to their design variance)


@dataclass(frozen=True)
class Calibration:
    """What :func:`calibrate` measured and fitted (m/s unless said otherwise)."""

    scenario: str
    plant: str
    trials: int
    duration: float          # s per trial
    settle: float            # s: samples before this are not used
    mismatch_rms: float      # RMS per axis of the velocity mismatch e / dt
    excess_max: float        # largest measured / design residual std, without model error
    excess_median: float
    model_error: float       # fitted sigma_m
    covered_max: float       # largest measured / design residual std with it (<= 1)

    def to_toml(self) -> str:
        return (
            f"# swarmftc calibrate {self.scenario}: {self.trials} fault-free trials of "
            f"{self.duration:g} s on the {self.plant} plant, FDI decisions off, samples from "
            f"t = {self.settle:.3g} s.\n"
            "# A scenario uses it with [fdi] model_error = \"<this file>\".\n"
            "[fdi]\n"
            f"model_error = {self.model_error!r}   # m/s per axis\n\n"
            "[measured]\n"
            f"mismatch_rms = {self.mismatch_rms!r}   # m/s per axis: x(t+dt) - x(t) - dt u\n"
            f"excess_max = {self.excess_max!r}   # residual std / design std, no model error\n"
            f"excess_median = {self.excess_median!r}\n"
            f"covered_max = {self.covered_max!r}   # with model_error (<= 1, sampling error)\n"
            f"trials = {self.trials}\n"
            f"duration = {self.duration!r}   # s\n")


def calibrate(scenario, trials: int = 4, duration: float | None = None, seed: int = 1,
              progress=None, plant=None) -> Calibration:
    """Fault-free trials of ``scenario`` on its plant (``plant``: as for
    :func:`~swarmftc.simulate_batch`, default the scenario's), seeds ``seed, seed + 1,
    ...``, ``duration`` s each (default the scenario's); see the module docstring."""
    from ..design import TeamDesign
    from ..design_report import _settle_time
    from ..sim.batch import Trial, simulate_batch

    if trials < 1:
        raise ValueError(f"trials = {trials}: at least 1")
    scenario = as_scenario(scenario)
    design = TeamDesign(scenario.replace(fdi={"model_error": 0.0}))
    if scenario.fdi.thresholds != "statistical":
        raise ScenarioError(scenario.source, "fdi.thresholds", scenario.fdi.thresholds,
                            "'statistical' (calibration widens the statistical design)")
    settle = _settle_time(design, design.threshold_set())
    given = duration is not None
    duration = float(duration) if given else scenario.sim.duration
    if duration <= settle + 10.0:
        where, key = ("<command line>", "--duration") if given else (scenario.source,
                                                                     "sim.duration")
        raise ScenarioError(where, key, duration, f"more than {settle + 10.0:.3g} s (the "
                            f"design's settling time {settle:.3g} s plus 10 s of samples)",
                            "too short to measure the steady residuals")
    runs = scenario.replace(faults=[], fdi={"thresholds": "constant",
                                            "constant": NO_DECISIONS, "model_error": 0.0},
                            sim={"duration": duration, "record_every": 1,
                                 "record_estimates": False})
    results = simulate_batch(runs, [Trial(seed + t) for t in range(trials)],
                             residuals=True, progress=progress, plant=plant)
    dt, n = design.dt, design.dim
    first = math.ceil(settle / dt) + 1
    sq, count = 0.0, 0
    var = np.zeros((design.m, design.m))
    for res in results:
        e = res.x[first + 1:] - res.x[first:-1] - dt * res.u[first:-1]
        sq += float(np.sum(e * e))
        count += e.size
        var += np.mean(res.r_norm[first:] ** 2, axis=0) / n
    var /= len(results)
    lap = design.analysis()["lap"]
    std = scenario.noise.std
    s0 = design.analysis()["variance"]
    unit = ed.residual_variance(lap, design.ko, dt, std, process=dt) - s0  # per (m/s)^2
    # each residual's own estimate of sigma_m^2; the residuals a model error moves little
    # against their noise (the own ones: raw measurement noise) estimate it poorly
    each = (var - s0) / unit
    sensitivity = unit / s0
    informative = sensitivity >= INFORMATIVE * sensitivity.max()
    need = np.max(each[informative])
    model_error = math.sqrt(max(float(need), 0.0))
    s1 = ed.residual_variance(lap, design.ko, dt, std, process=model_error * dt)
    ratio0 = np.sqrt(var / s0)
    return Calibration(scenario.source, scenario.robot.plant, trials, duration, settle,
                       math.sqrt(sq / count) / dt, float(ratio0.max()),
                       float(np.median(ratio0)), model_error, float(np.sqrt(var / s1).max()))


def read_model_error(scenario, value: str) -> float:
    """``fdi.model_error`` from a calibration file (a path relative to the scenario file)."""
    base = Path(scenario.source).parent if scenario.source not in ("", "<dict>") \
        else Path.cwd()
    path = (base / value) if not Path(value).is_absolute() else Path(value)
    data = read_toml(path, "`swarmftc calibrate` file (or a number, m/s)", source=scenario.source,
                     key="fdi.model_error", value=value)
    got = data.get("fdi", {}).get("model_error") if isinstance(data.get("fdi"), dict) else None
    if not isinstance(got, (int, float)) or isinstance(got, bool) or not got >= 0 \
            or not math.isfinite(got):
        raise ScenarioError(str(path), "fdi.model_error", got,
                            "a finite number >= 0 (m/s), as `swarmftc calibrate` writes")
    return float(got)
