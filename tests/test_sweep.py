"""Sweeps: determinism over workers and chunking, resume, failed units, bad files."""

from __future__ import annotations

import json

import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

import swarmftc
from conftest import base_dict
from swarmftc.cli import app
from swarmftc.sweep import load_sweep, run_sweep
from test_scenario_errors import _toml


@pytest.fixture
def sweep_file(tmp_path):
    data = base_dict(sim={"duration": 30.0, "dt": 0.01, "seed": 0})
    (tmp_path / "base.toml").write_text(_toml(data))
    (tmp_path / "sweep.toml").write_text(
        'base = "base.toml"\ntrials = 6\nseed = 7\nchunk = 3\nrecord_every = 50\n'
        '[[axes]]\nkey = "faults[0].value"\nvalues = [[0.01, 0.0], [0.4, 0.4]]\n'
        '[random]\n"faults[0].robot" = { choice = [1, 3, 5] }\n'
        '"faults[0].start" = { uniform = [15.0, 20.0] }\n')
    return tmp_path / "sweep.toml"


def _dying_unit(spec_json, scenario_json, point, overrides, first, count, threads=None):
    """A sweep unit (as a pool runs it) whose process is killed: always for point 1's
    second chunk, once (a marker file in $KILLED_ONCE_DIR) for point 0's first, which
    first sleeps $KILLED_ONCE_DELAY s (so that it is caught in the pools point 1 breaks
    before it ever dies)."""
    import os
    import signal
    import time
    from pathlib import Path

    once = Path(os.environ["KILLED_ONCE_DIR"]) / "killed-once"
    if (point, first) == (0, 0):
        time.sleep(float(os.environ["KILLED_ONCE_DELAY"]))
    if (point, first) == (1, 3) or ((point, first) == (0, 0) and not once.exists()):
        if (point, first) == (0, 0):
            once.write_text("")
        os.kill(os.getpid(), signal.SIGKILL)
    return [{"point": point, "trial": first + k, "status": "ok"} for k in range(count)]


def _rows(out):
    """Rows sorted by (point, trial), NaN as None so that equal rows compare equal."""
    rows = pq.read_table(out / "trials.parquet").to_pylist()
    rows = [{k: (None if isinstance(v, float) and v != v else v) for k, v in r.items()}
            for r in rows]
    return sorted(rows, key=lambda r: (r["point"], r["trial"]))


def test_same_rows_whatever_workers_and_chunking(sweep_file, tmp_path):
    spec = load_sweep(sweep_file)
    one = run_sweep(spec, tmp_path / "a", workers=1)
    run_sweep(spec, tmp_path / "b", workers=2)
    run_sweep(spec.model_copy(update={"chunk": 4}), tmp_path / "c", workers=1)
    a, b, c = _rows(tmp_path / "a"), _rows(tmp_path / "b"), _rows(tmp_path / "c")
    assert len(a) == 12 and a == b == c
    # the draws did vary per trial, and the big fault is found everywhere
    assert len({r["fault_robot"] for r in a}) > 1 and len({r["fault_start"] for r in a}) == 12
    big = one["points"][1]
    assert big["detection_probability"] == 1.0 and big["failed"] == 0
    assert big["delay_max"]["max"] < 1.0
    small = one["points"][0]
    assert small["detection_probability"] < 1.0   # 0.01 m/s is under what can be isolated
    for name in ["detection_probability.png", "detection_delay.png", "false_alarm_rate.png",
                 "summary.json"]:
        assert (tmp_path / "a" / name).exists()


def test_resume_finishes_only_what_is_missing(sweep_file, tmp_path):
    spec = load_sweep(sweep_file)
    out = tmp_path / "s"
    run_sweep(spec, out, workers=1)
    before = _rows(out)
    parts = sorted((out / "parts").glob("*.parquet"))
    assert len(parts) == 4
    parts[1].unlink()
    stamp = parts[0].stat().st_mtime_ns
    with pytest.raises(swarmftc.ScenarioError, match="--resume"):
        run_sweep(spec, out, workers=1)
    run_sweep(spec, out, workers=1, resume=True)
    assert parts[0].stat().st_mtime_ns == stamp          # done units are not rerun
    assert _rows(out) == before


@pytest.mark.parametrize("delay", [0.0, 2.0])
def test_a_killed_worker_costs_only_the_unit_that_killed_it(sweep_file, tmp_path,
                                                             monkeypatch, delay):
    """SIGKILL in a pool worker (the OOM killer, a crash): the pool is rebuilt and every
    other unit finishes; a unit killed once (point 0's first) runs again and gives its
    rows, also when it was caught in two broken pools before it ever ran and its one
    death comes when it runs alone (``delay``: in CI it was then recorded as lost); the
    unit that kills every process it runs in is recorded as lost, by itself."""
    from swarmftc.sweep.points import grid, point_scenario
    from swarmftc.sweep.runner import _run_pool

    monkeypatch.setenv("KILLED_ONCE_DIR", str(tmp_path))   # the spawned workers' too
    monkeypatch.setenv("KILLED_ONCE_DELAY", str(delay))
    spec = load_sweep(sweep_file)
    points = grid(spec)
    base = swarmftc.load_scenario(spec.base_path)
    jobs = [(spec.model_dump_json(), point_scenario(base, points[p], spec.source)
             .model_dump_json(), p, points[p], first, 3)
            for p in range(len(points)) for first in (0, 3)]
    rows = {}
    _run_pool(jobs, 2, lambda job, r: rows.setdefault((job[2], job[4]), r),
              unit=_dying_unit)
    assert sorted(rows) == [(0, 0), (0, 3), (1, 0), (1, 3)]
    assert all(r["status"] == "ok" for key in [(0, 0), (0, 3), (1, 0)] for r in rows[key])
    lost = rows[1, 3]
    assert [r["trial"] for r in lost] == [3, 4, 5] and len({r["seed"] for r in lost}) == 3
    assert all("worker process died running it" in r["status"] for r in lost)
    assert (tmp_path / "killed-once").exists()


def test_resume_extends_a_sweep_and_refuses_one_whose_points_changed(sweep_file, tmp_path):
    """More trials and one more axis value, resumed: the finished units are kept and the
    rows equal a fresh sweep of the extended file. A point's value, the seed or the base
    scenario changed since: refused, naming the key and the sweep's own value (the rows
    of the old point would be reported under the new one)."""
    spec = load_sweep(sweep_file)
    out = tmp_path / "s"
    run_sweep(spec, out, workers=1)
    kept = {p.name: p.stat().st_mtime_ns for p in (out / "parts").glob("*.parquet")}
    axis = spec.axes[0].model_copy(update={"values": [*spec.axes[0].values, [0.2, 0.2]]})
    more = spec.model_copy(update={"trials": 9, "axes": [axis]})
    run_sweep(more, out, workers=1, resume=True)
    assert all((out / "parts" / name).stat().st_mtime_ns == stamp
               for name, stamp in kept.items())
    run_sweep(more, tmp_path / "fresh", workers=1)
    assert _rows(out) == _rows(tmp_path / "fresh") and len(_rows(out)) == 27
    moved = spec.axes[0].model_copy(update={"values": [[0.02, 0.0], [0.4, 0.4]]})
    for changed, key, valid in [(spec.model_copy(update={"axes": [moved]}),
                                 "faults[0].value", "[0.01, 0.0] at point 0"),
                                (spec.model_copy(update={"seed": 8}), "seed", "7, as in")]:
        with pytest.raises(swarmftc.ScenarioError) as exc:
            run_sweep(changed, out, workers=1, resume=True)
        assert exc.value.key == key and valid in exc.value.valid, str(exc.value)
    base = sweep_file.parent / "base.toml"
    base.write_text(base.read_text().replace("std = 0.03", "std = 0.031"))
    with pytest.raises(swarmftc.ScenarioError) as exc:
        run_sweep(load_sweep(sweep_file), out, workers=1, resume=True)
    assert exc.value.key == "base" and "the base scenario was edited" in exc.value.problem


def test_a_failing_unit_is_rows_with_its_reason(sweep_file, tmp_path, monkeypatch):
    import swarmftc.sim.batch as batch

    real = batch.simulate_batch

    def flaky(scenario, trials, **kw):
        if trials[0].faults[0]["value"] == [0.01, 0.0]:
            raise FloatingPointError("numerical blow-up")
        return real(scenario, trials, **kw)

    monkeypatch.setattr(batch, "simulate_batch", flaky)
    summary = run_sweep(load_sweep(sweep_file), tmp_path / "f", workers=1)
    rows = _rows(tmp_path / "f")
    assert [r["status"] for r in rows[:6]] == ["error: FloatingPointError: numerical blow-up"] * 6
    assert all(r["status"] == "ok" for r in rows[6:])
    assert summary["points"][0]["failed"] == 6 and summary["points"][1]["failed"] == 0


@pytest.mark.parametrize("text,key", [
    ('base = "base.toml"\ntrials = 2\ntrails = 3\n', "trails"),
    ('base = "base.toml"\n', "trials"),
    ('base = "nope.toml"\ntrials = 2\n', "base"),
    ('base = "base.toml"\ntrials = 2\n[random]\n"gains.observer" = { uniform = [1, 2] }\n',
     "random.gains.observer"),
    ('base = "base.toml"\ntrials = 0\n', "trials"),
])
def test_bad_sweep_files(sweep_file, text, key):
    path = sweep_file.parent / "bad.toml"
    path.write_text(text)
    with pytest.raises(swarmftc.ScenarioError) as info:
        load_sweep(path)
    assert info.value.key == key and str(path) in str(info.value)


def test_bad_axis_value_names_the_point(sweep_file, tmp_path):
    path = sweep_file.parent / "badaxis.toml"
    path.write_text('base = "base.toml"\ntrials = 2\n[[axes]]\nkey = "gains.observer"\n'
                    'values = [5.0, -1.0]\n')
    with pytest.raises(swarmftc.ScenarioError, match=r"gains\.observer"):
        run_sweep(load_sweep(path), tmp_path / "x")


def test_cli_sweep(sweep_file, tmp_path):
    res = CliRunner().invoke(app, ["sweep", str(sweep_file), "--out", str(tmp_path / "o"),
                                   "--workers", "1"])
    assert res.exit_code == 0, res.output
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert len(summary["points"]) == 2


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def dask_cluster(tmp_path):
    """A real Dask scheduler and two worker processes on loopback, stopped afterwards."""
    import os
    import shutil
    import subprocess
    import sys
    import time

    pytest.importorskip("distributed")
    dask_cli = shutil.which("dask", path=os.path.dirname(sys.executable)) or shutil.which("dask")
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "NUMBA_NUM_THREADS": "1"}
    procs = [subprocess.Popen([dask_cli, "scheduler", "--host", "127.0.0.1", "--port",
                               str(port), "--no-dashboard", "--no-show"], env=env,
                              cwd=tmp_path, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)]
    try:
        from distributed import Client

        deadline = time.monotonic() + 60
        while True:
            try:
                client = Client(address, timeout="2s")
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
        for _ in range(2):
            procs.append(subprocess.Popen(
                [dask_cli, "worker", address, "--nthreads", "1", "--nworkers", "1",
                 "--no-dashboard", "--host", "127.0.0.1"], env=env, cwd=tmp_path,
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        client.wait_for_workers(2, timeout=120)
        client.close()
        yield address
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


def test_dask_cluster_gives_the_same_rows(sweep_file, tmp_path, dask_cluster):
    spec = load_sweep(sweep_file)
    run_sweep(spec, tmp_path / "local", workers=1)
    run_sweep(spec, tmp_path / "dask", scheduler=dask_cluster)
    assert _rows(tmp_path / "dask") == _rows(tmp_path / "local")


def test_unreachable_scheduler_is_a_clear_error(sweep_file, tmp_path):
    pytest.importorskip("distributed")
    with pytest.raises(swarmftc.ScenarioError, match="--scheduler"):
        run_sweep(load_sweep(sweep_file), tmp_path / "x",
                  scheduler=f"tcp://127.0.0.1:{_free_port()}", connect_timeout=2.0)


def test_summary_is_strict_json(sweep_file, tmp_path):
    run_sweep(load_sweep(sweep_file), tmp_path / "j", workers=1)
    text = (tmp_path / "j" / "summary.json").read_text()
    json.loads(text, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}"))


def test_ctrl_c_keeps_the_finished_units_and_says_how_to_continue(sweep_file, tmp_path):
    """SIGINT to `swarmftc sweep` once a unit is written: exit status 130, one line with the
    units kept and the --resume command, no traceback, no worker left; resuming gives the
    rows of an uninterrupted sweep."""
    from conftest import interrupted_command

    out = tmp_path / "s"
    code, text = interrupted_command(
        ["sweep", str(sweep_file), "--out", str(out), "--workers", "1", "--quiet"],
        lambda: bool(list((out / "parts").glob("point*.parquet"))))
    if code == 0:
        pytest.skip("the sweep finished before the interrupt reached it")
    assert code == 130, text
    assert "finished units are kept in" in text and "--resume` continues" in text, text
    assert "Traceback" not in text
    run_sweep(load_sweep(sweep_file), out, workers=1, resume=True)
    run_sweep(load_sweep(sweep_file), tmp_path / "whole", workers=1)
    assert _rows(out) == _rows(tmp_path / "whole")
