"""Thresholds under model mismatch (swarmftc calibrate): a plant whose mismatch is known is
calibrated back to it, and a scenario reads the file."""

from __future__ import annotations

import numpy as np
import pytest

import swarmftc
from conftest import base_dict
from swarmftc.analysis.calibration import calibrate
from swarmftc.design import TeamDesign
from swarmftc.errors import ScenarioError
from swarmftc.plants import SingleIntegrator

MISMATCH = 0.05  # m/s per axis, white


class NoisyIntegrator(SingleIntegrator):
    """Single integrators that move by ``dt (u + w)``, ``w`` white with std MISMATCH per
    axis (seeded), stepped from Python: a plant whose model error is known exactly."""

    compiled = False

    def __init__(self, design, x0, seeds=None):
        super().__init__(design, x0, seeds)
        self.rng = np.random.default_rng([0 if seeds is None else int(seeds[0]), 7])

    def step(self, u, gain, bias, active=None, **_):
        before = self.x.copy()
        super().step(u, gain, bias, active)
        self.x += self.dt * MISMATCH * self.rng.standard_normal(self.x.shape)
        if active is not None:
            self.x[~active] = before[~active]


def _scenario(**fdi):
    return swarmftc.scenario_from_dict(base_dict(sim={"duration": 140.0}, faults=[],
                                                 fdi={"max_detection_delay": 6.0, **fdi}))


def test_white_mismatch_is_recovered_and_covered():
    """The fit returns the injected std (white: the fitted and the RMS agree), and the
    design with it covers every residual's measured variance."""
    cal = calibrate(_scenario(), trials=3, plant=NoisyIntegrator)
    assert cal.mismatch_rms == pytest.approx(MISMATCH, rel=0.02)
    assert cal.model_error == pytest.approx(MISMATCH, rel=0.1)
    assert cal.excess_max > 1.2              # the uncalibrated design is exceeded
    assert cal.covered_max < 1.03


def test_exact_plant_needs_almost_no_model_error():
    """The exact plant, as long a calibration: what is fitted is sampling error (the largest
    of 20 pairs' estimates, so biased up: on the safe side), well under the noisy plant's."""
    cal = calibrate(_scenario(), trials=3)
    assert cal.mismatch_rms < 1e-12 and cal.model_error < 0.4 * MISMATCH
    assert 0.97 < cal.excess_median < 1.03 and cal.covered_max < 1.03


def test_a_scenario_reads_its_calibration_file(tmp_path):
    cal = calibrate(_scenario(), trials=1, duration=40.0, plant=NoisyIntegrator)
    (tmp_path / "cal.toml").write_text(cal.to_toml())
    data = base_dict(fdi={"model_error": "cal.toml"})
    path = tmp_path / "sc.toml"
    from test_scenario_errors import _toml

    path.write_text(_toml(data))
    design = TeamDesign(swarmftc.load_scenario(path))
    assert design.model_error == cal.model_error
    plain = TeamDesign(swarmftc.scenario_from_dict(base_dict()))
    assert np.all(design.threshold_set().steady > plain.threshold_set().steady)


@pytest.mark.parametrize(("value", "problem"), [("missing.toml", "no such file"),
                                                ("bad.toml", "model_error")])
def test_bad_calibration_files_are_named(tmp_path, value, problem):
    (tmp_path / "bad.toml").write_text("[fdi]\nmodel_error = -1.0\n")
    data = base_dict(fdi={"model_error": value})
    path = tmp_path / "sc.toml"
    from test_scenario_errors import _toml

    path.write_text(_toml(data))
    with pytest.raises(ScenarioError) as err:
        _ = TeamDesign(swarmftc.load_scenario(path)).model_error
    assert err.value.key == "fdi.model_error" and problem in str(err.value)


def test_model_error_with_lossy_links_is_refused():
    with pytest.raises(ScenarioError) as err:
        swarmftc.scenario_from_dict(base_dict(fdi={"model_error": 0.01}, links={"loss": 0.1}))
    assert err.value.key == "fdi.model_error"


def test_calibrate_command_writes_the_file(tmp_path):
    from typer.testing import CliRunner

    from swarmftc.cli import app
    from test_scenario_errors import _toml

    path = tmp_path / "team.toml"
    path.write_text(_toml(base_dict(sim={"duration": 30.0}, faults=[],
                                    fdi={"max_detection_delay": 6.0})))
    res = CliRunner().invoke(app, ["calibrate", str(path), "--trials", "1"])
    assert res.exit_code == 0, res.output
    out = tmp_path / "team.calibration.toml"
    assert "model_error" in res.output and out.exists()
    assert TeamDesign(swarmftc.load_scenario(path).replace(
        fdi={"model_error": str(out)})).model_error >= 0.0
    bad = CliRunner().invoke(app, ["calibrate", str(path), "--duration", "5"])
    assert bad.exit_code == 2 and "duration" in bad.output
