"""Outputs: summary contract, NetCDF round trip, figures, the CLI and the README example."""

from __future__ import annotations

import json
import os
import re

import numpy as np
import pytest
import xarray as xr
from typer.testing import CliRunner

import swarmftc
from conftest import PAPER, ROOT
from swarmftc.cli import app

SUMMARY_KEYS = {"scenario", "robots", "faults", "detections", "false_alarms", "exclusions",
                "max_detection_delay", "final"}


def test_summary_contract(paper_result):
    s = paper_result.summary()
    assert SUMMARY_KEYS <= set(s)
    assert s["scenario"] == "paper" and s["robots"] == [1, 2, 3, 4, 5]
    assert s["faults"][0] | {"robot": 2, "start": 60.0} == s["faults"][0]
    assert set(s["max_detection_delay"]) >= {"used", "measured"}
    assert set(s["final"]) == {"team", "centroid_error", "formation_error", "estimation_error"}
    for d in s["detections"]:
        assert set(d) == {"observer", "robot", "time"}
    json.dumps(s)  # serialisable


def test_netcdf_round_trip(paper_result, tmp_path):
    path = paper_result.to_netcdf(tmp_path / "ts.nc")
    ds = xr.open_dataset(path, engine="scipy")
    assert set(ds.dims) == {"time", "observer", "robot", "axis"}
    assert ds.sizes["time"] == 12001 and ds.sizes["observer"] == 5
    np.testing.assert_allclose(ds["position"].values, paper_result.x)
    np.testing.assert_allclose(ds["residual_norm"].values, paper_result.r_norm)
    np.testing.assert_allclose(ds["threshold"].values, paper_result.mu)
    assert "estimate" in ds and ds["position"].attrs["units"] == "m"
    roster = ds["roster"].sel(time=100.0).values
    assert roster[:, 1].tolist() == [0, 1, 0, 0, 0]    # only robot 2 itself still tracks 2
    assert json.loads(ds.attrs["summary"])["exclusions"][0]["robot"] == 2
    ds.close()


def test_cli_run_writes_everything(tmp_path):
    out = tmp_path / "paper"
    res = CliRunner().invoke(app, ["run", str(PAPER), "--out", str(out)])
    assert res.exit_code == 0, res.output
    for name in ["summary.json", "timeseries.nc", "fig1_residuals.png", "fig1_residuals.svg",
                 "fig2_trajectories.png", "fig2_trajectories.svg", "fig3_errors.png",
                 "fig3_errors.svg"]:
        assert (out / name).stat().st_size > 1000, name
    s = json.loads((out / "summary.json").read_text())
    assert s["exclusions"][0]["robot"] == 2
    assert "exclusion" in res.output and "isolation" in res.output


def test_cli_check_prints_the_analysis():
    res = CliRunner().invoke(app, ["check", str(PAPER)])
    assert res.exit_code == 0, res.output
    for fragment in ["strongly connected", "largest stable dt", "Delta_d_max",
                     "eq. 36", "eq. 37", "guaranteed isolation within"]:
        assert fragment in " ".join(res.output.split()), fragment
    res = CliRunner().invoke(app, ["check", str(PAPER), "--json"])
    rep = json.loads(res.output)
    assert rep["max_detection_delay"]["used"] == 6.0
    assert rep["max_detection_delay"]["eq36"] == pytest.approx(6.4, abs=0.1)
    assert all(rep["graph"]["exclusion_keeps_team_connected"].values())
    assert rep["stability"]["max_stable_dt"] == pytest.approx(0.115, abs=1e-3)


def test_cli_threshold_override(tmp_path):
    res = CliRunner().invoke(app, ["run", str(PAPER), "--out", str(tmp_path),
                                   "--thresholds", "paper", "--no-figures", "--quiet"])
    assert res.exit_code == 0, res.output
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["thresholds"] == "paper" and len(s["false_alarms"]) > 0


def test_readme_example_runs(tmp_path, capsys):
    text = (ROOT / "README.md").read_text()
    code = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    assert len(code.strip().splitlines()) <= 12
    cwd = os.getcwd()
    os.chdir(ROOT)
    try:
        exec(compile(code, "README.md", "exec"), {})
    finally:
        os.chdir(cwd)
    assert "'robot': 2" in capsys.readouterr().out
    assert (ROOT / "out" / "example" / "fig1_residuals.png").exists()


def test_public_api_is_explicit():
    assert set(swarmftc.__all__) >= {"load_scenario", "simulate", "Result", "RobotNode",
                                     "TeamDesign", "ScenarioError", "analysis"}
    for name in swarmftc.__all__:
        assert hasattr(swarmftc, name)
