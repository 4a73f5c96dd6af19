"""Bad scenarios: one typed error naming the file, the key, the value and what is valid."""

from __future__ import annotations

import subprocess
import sys
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

import swarmftc
from conftest import PAPER, ROOT, base_dict
from swarmftc.cli import app

CASES = {
    # name: (mutation of the base dict, expected key, a fragment of the message)
    "unknown key": (lambda d: d["gains"].update(observr=5.0), "gains.observr", "unknown key"),
    "unknown section": (lambda d: d.update(extra={"a": 1}), "extra", "unknown key"),
    "missing key": (lambda d: d["gains"].pop("control"), "gains.control", "required"),
    "missing section": (lambda d: d.pop("sim"), "sim", "required"),
    "wrong type": (lambda d: d["gains"].update(observer="fast"), "gains.observer", "number"),
    "wrong vector length": (lambda d: d["faults"][0].update(value=[0.5, 0.5, 0.5]),
                            "faults[0].value", "vector of 2"),
    "centroid vector length": (lambda d: d["mission"]["centroid"].update(start=[0.0]),
                               "mission.centroid.start", "vector of 2"),
    "number as text": (lambda d: d["sim"].update(duration="120"), "sim.duration",
                       "valid number"),
    "boolean as integer": (lambda d: d["faults"][0].update(robot=True), "faults[0].robot",
                           "valid integer"),
    "unknown robot in fault": (lambda d: d["faults"][0].update(robot=9), "faults[0].robot",
                               "does not exist"),
    "unknown robot in edge": (lambda d: d["graph"]["edges"].append([1, 7]), "graph.edges[10]",
                              "does not exist"),
    "not strongly connected": (lambda d: d["graph"].update(edges=[[1, 2], [2, 3], [3, 4], [4, 5]]),
                               "graph.edges", "strongly connected"),
    "negative gain": (lambda d: d["gains"].update(observer=-1.0), "gains.observer",
                      "greater than 0"),
    "negative std": (lambda d: d["noise"].update(std=-0.1), "noise.std",
                     "greater than or equal to 0"),
    "dt too large": (lambda d: d["sim"].update(dt=0.5), "sim.dt", "dt <"),
    "fault after the end": (lambda d: d["faults"][0].update(start=50.0), "faults[0].start",
                            "before the end"),
    "fault end before start": (lambda d: d["faults"][0].update(end=10.0), "faults[0].end",
                               "after the fault's start"),
    "unknown fault kind": (lambda d: d["faults"][0].update(kind="wobble"), "faults[0].kind",
                           "'loss_of_effectiveness'"),
    "unknown centroid kind": (lambda d: d["mission"]["centroid"].update(kind="spiral"),
                              "mission.centroid.kind", "'line'"),
    "bad duty cycle": (lambda d: d["faults"][0].update(kind="intermittent", period=2.0, duty=1.5),
                       "faults[0].duty", "less than 1"),
    "ramp rate length": (lambda d: (d["faults"][0].pop("value"),
                                    d["faults"][0].update(kind="ramp", rate=[0.1])),
                         "faults[0].rate", "vector of 2"),
    "two faults that split the team": (  # each exclusion alone is fine, 2 and 3 together not
        lambda d: d["faults"].append({"robot": 3, "start": 5.0, "kind": "dead"}),
        "faults", "split the team"),
    "duplicate ids": (lambda d: d["team"].update(ids=[1, 2, 3, 3, 5]), "team.ids", "distinct"),
    "bad dim": (lambda d: d["team"].update(dim=4), "team.dim", "2 or 3"),
    "threshold mode": (lambda d: d["fdi"].update(thresholds="magic"), "fdi.thresholds",
                       "statistical"),
    "initial bound too small": (lambda d: d["fdi"].update(initial_error_bound=0.1),
                                "fdi.initial_error_bound", "at least"),
    "block of no period": (lambda d: d["fdi"].update(test="glr", block=0), "fdi.block",
                           "greater than or equal to 1"),
    "statistical without noise": (lambda d: d["noise"].update(std=0.0), "noise.std", "std > 0"),
    "auto delay without a fault size": (
        lambda d: (d.update(faults=[]), d["fdi"].update(max_detection_delay="auto")),
        "fdi.max_detection_delay", "design_fault"),
    "waypoints not increasing": (
        lambda d: d["mission"].update(centroid={"kind": "waypoints", "times": [0, 5, 5],
                                                "points": [[0, 0], [1, 0], [2, 0]]}),
        "mission.centroid.times", "increasing"),
    "nan value": (lambda d: d["noise"].update(std=float("nan")), "noise.std", "finite"),
    "loss of one": (lambda d: d.update(links={"loss": 1.0}), "links.loss", "less than 1"),
    "lossy link not an edge": (
        lambda d: d.update(links={"lossy": [{"link": [1, 4], "loss": 0.5}]}),
        "links.lossy[0].link", "an edge [j, i] of the graph"),
    "lossy link twice": (
        lambda d: d.update(links={"lossy": [{"link": [1, 2], "loss": 0.5},
                                            {"link": [1, 2], "loss": 0.1}]}),
        "links.lossy[1].link", "already given as links.lossy[0]"),
}



def _toml(data) -> str:
    """Minimal TOML writer for the test dicts (tables, arrays, scalars)."""

    def val(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v + '"'
        if isinstance(v, float) and v != v:
            return "nan"
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {val(x)}" for k, x in v.items()) + " }"
        return repr(v)

    lines = []
    for k, v in data.items():
        if not isinstance(v, (dict, list)) or (isinstance(v, list) and not v):
            lines.append(f"{k} = {val(v)}")
    for k, v in data.items():
        if isinstance(v, dict):
            lines.append(f"[{k}]")
            lines += [f"{kk} = {val(vv)}" for kk, vv in v.items()]
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            for item in v:
                lines.append(f"[[{k}]]")
                lines += [f"{kk} = {val(vv)}" for kk, vv in item.items()]
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_scenario_names_file_key_value(case, tmp_path):
    mutate, key, fragment = CASES[case]
    data = base_dict()
    mutate(data)
    path = tmp_path / "bad.toml"
    path.write_text(_toml(data))
    with pytest.raises(swarmftc.ScenarioError) as info:
        swarmftc.load_scenario(path)
    err = info.value
    assert err.key == key
    assert err.source == str(path)
    msg = str(err)
    assert msg.startswith(str(path)) and f"'{key}'" in msg
    assert fragment in msg, msg
    assert "\n" not in msg


@pytest.mark.parametrize("command", ["run", "check"])
@pytest.mark.parametrize("case", ["unknown key", "dt too large", "not strongly connected",
                                  "fault after the end", "wrong type"])
def test_cli_exits_2_with_one_message(command, case, tmp_path):
    mutate, key, _ = CASES[case]
    data = base_dict()
    mutate(data)
    path = tmp_path / "bad.toml"
    path.write_text(_toml(data))
    res = CliRunner().invoke(app, [command, str(path), *(["--out", str(tmp_path / "o")]
                                                         if command == "run" else [])])
    assert res.exit_code == 2
    text = res.output.strip()
    assert "Traceback" not in text
    assert key in text and str(path.name) in text


def test_missing_file_and_bad_toml(tmp_path):
    with pytest.raises(swarmftc.ScenarioError, match="no such file"):
        swarmftc.load_scenario(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    with pytest.raises(swarmftc.ScenarioError, match="not TOML at line 1") as exc:
        swarmftc.load_scenario(bad)
    assert exc.value.key == "name" and exc.value.source == str(bad)


def _resolve(data, dotted: str):
    """The value at ``faults[1].robot``-style ``dotted`` in parsed TOML ``data`` (a
    quoted part is one key)."""
    import re

    for part in re.findall(r'"[^"]*"|[^.]+', dotted):
        if part.startswith('"'):
            data = data[part[1:-1]]
            continue
        name, _, index = part.partition("[")
        data = data[name]
        if index:
            data = data[int(index.rstrip("]"))]
    return data


@pytest.mark.parametrize("name", ["paper.toml", "paper_unicycle.toml", "swarm_1000.toml",
                                  "sweeps/detectors.toml"])
def test_a_toml_syntax_error_names_the_key_written_on_its_line(name, tmp_path):
    """Every 'key = value' line of a shipped file, its value broken: the error names the
    line and the dotted key there, and that key (tables and [[array]] indices included)
    holds, in the intact file, exactly the value the line wrote."""
    import tomllib

    from swarmftc.sweep import load_sweep

    original = (ROOT / "scenarios" / name).read_text()
    intact = tomllib.loads(original)
    load = load_sweep if name.startswith("sweeps/") else swarmftc.load_scenario
    lines = original.splitlines()
    checked = 0
    for number, line in enumerate(lines, 1):
        if "=" not in line or line.lstrip().startswith(("#", "[")) or line[0].isspace():
            continue
        key, value = line.split("=", 1)
        try:
            written = tomllib.loads(line)
        except tomllib.TOMLDecodeError:   # the first line of a multi-line value
            written = None
        path = tmp_path / "broken.toml"
        path.write_text("\n".join([*lines[:number - 1], f"{key}= @", *lines[number:]]))
        with pytest.raises(swarmftc.ScenarioError) as exc:
            load(path)
        err = exc.value
        assert f"not TOML at line {number}," in err.problem and err.source == str(path)
        assert err.value == f"{key}= @".strip() and "\n" not in str(err)
        if written is not None:
            assert _resolve(intact, err.key) == next(iter(written.values()))
        checked += 1
    assert checked >= 5


@pytest.mark.parametrize("command", ["run", "check", "calibrate", "sweep"])
def test_a_directory_or_a_binary_file_is_refused_in_one_line(command, tmp_path):
    """A directory, a file that is not UTF-8 text, or an absent file given as the input
    file: exit status 2, one line naming it and what is wrong, no traceback."""
    binary = tmp_path / "scenario.toml"
    binary.write_bytes(b"name = 'x'\n\xff\xfe")
    for named, words in [(tmp_path, "is a directory"),
                         (binary, "not UTF-8 text (byte 0xff at offset 11)"),
                         (tmp_path / "absent.toml", "no such file")]:
        res = CliRunner().invoke(app, [command, str(named)])
        assert res.exit_code == 2, res.output
        text = res.output.strip()
        assert "Traceback" not in text and words in text and str(named) in text, text


def test_a_calibration_file_that_is_not_toml_names_the_scenario_key(tmp_path):
    data = base_dict()
    (tmp_path / "cal.toml").write_text("[fdi]\nmodel_error = 0.0.1\n")
    data["fdi"]["model_error"] = "cal.toml"
    path = tmp_path / "s.toml"
    path.write_text(_toml(data))
    with pytest.raises(swarmftc.ScenarioError) as exc:
        _ = swarmftc.TeamDesign(swarmftc.load_scenario(path)).model_error
    err = exc.value
    assert err.key == "fdi.model_error" and err.source == str(path)
    assert "cal.toml, line 2: " in err.problem and "not TOML" in err.problem


def test_real_process_exit_code_and_no_traceback(tmp_path):
    data = base_dict()
    data["sim"]["dt"] = 0.5
    path = tmp_path / "bad.toml"
    path.write_text(_toml(data))
    proc = subprocess.run([sys.executable, "-m", "swarmftc.cli", "check", str(path)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr + proc.stdout
    assert "sim.dt" in proc.stderr


def test_paper_file_and_dict_round_trip():
    sc = swarmftc.load_scenario(PAPER)
    again = swarmftc.scenario_from_dict(sc.model_dump())
    assert again.model_dump() == sc.model_dump()
    with pytest.raises(ValueError, match="frozen"):
        sc.name = "other"  # type: ignore[misc]


def test_every_example_scenario_and_sweep_loads():
    """Every file in scenarios/ validates (a sweep through its spec and every point)."""
    from conftest import ROOT
    from swarmftc.sweep.spec import load_sweep

    files = sorted((ROOT / "scenarios").glob("*.toml"))
    assert len(files) >= 8
    for path in files:
        if path.name.endswith(".calibration.toml"):
            continue
        swarmftc.TeamDesign(swarmftc.load_scenario(path))
    for path in sorted((ROOT / "scenarios" / "sweeps").glob("*.toml")):
        load_sweep(path)


def _leaf_tables(d, path=()):
    """(path, table) of every table in a scenario dict (lists of tables by index)."""
    if isinstance(d, dict):
        yield path, d
        for k, v in d.items():
            yield from _leaf_tables(v, (*path, k))
    elif isinstance(d, list):
        for q, v in enumerate(d):
            if isinstance(v, dict):
                yield from _leaf_tables(v, (*path, q))


def _misspell(name: str, how: int, at: int) -> str:
    at %= len(name)
    if how == 0:   # a letter dropped
        return name[:at] + name[at + 1:]
    if how == 1 and len(name) > 1:   # two neighbours swapped
        at = min(at, len(name) - 2)
        return name[:at] + name[at + 1] + name[at] + name[at + 2:]
    return name[:at] + "x" + name[at:]   # a letter added


@settings(max_examples=60, deadline=None)
@given(pick=st.integers(0, 10_000), how=st.integers(0, 2), at=st.integers(0, 50))
def test_a_misspelt_key_is_named_as_unknown_with_the_key_it_misspells(pick, how, at):
    """Any key of the base scenario, renamed by one typo (a letter dropped, swapped or
    added): the error is the unknown key, not the missing key it causes, and names the
    nearest valid key, which for keys of four letters or more is the key misspelt."""
    d = base_dict()
    keys = [(path, table, k) for path, table in _leaf_tables(d) for k in list(table)
            if k != "kind"]
    path, table, key = keys[pick % len(keys)]
    typo = _misspell(key, how, at)
    if typo in table or typo == key:
        return
    table[typo] = table.pop(key)
    with pytest.raises(swarmftc.ScenarioError) as err:
        swarmftc.scenario_from_dict(d, "s.toml")
    e = err.value
    assert e.problem == "unknown key" and e.key.endswith(typo), str(e)
    if len(key) >= 4:
        assert f"did you mean '{key}'?" in str(e), str(e)


def test_a_misspelt_sweep_key_is_named_with_the_key_it_misspells(tmp_path):
    from swarmftc.sweep.spec import sweep_from_dict

    base = tmp_path / "s.toml"
    base.write_text(PAPER.read_text())
    cases = [({"base": "s.toml", "trails": 5}, "trails", "trials"),
             ({"base": "s.toml", "axes": [{"key": "noise.std", "vals": [0.1]}]},
              "axes[0].vals", "values"),
             ({"base": "s.toml", "random": {"faults[0].start": {"unifrm": [40, 80]}}},
              "random.faults[0].start.unifrm", "uniform")]
    for data, key, meant in cases:
        with pytest.raises(swarmftc.ScenarioError) as err:
            sweep_from_dict(data, str(tmp_path / "w.toml"))
        assert err.value.key == key and err.value.problem == "unknown key"
        assert f"did you mean '{meant}'?" in str(err.value)


@pytest.mark.parametrize("index", [0, 1])
def test_an_unknown_key_of_a_fault_lists_the_keys_of_its_own_kind(index):
    """A ramp given a constant fault's ``value``, as the first fault or after a constant
    one: the valid keys are the ramp's (``rate``), not those of the list's first kind (a
    "did you mean 'value'" for the key ``value`` itself)."""
    d = base_dict()
    ramp = {"robot": 3, "start": 5.0, "kind": "ramp", "value": [0.002, 0.0]}
    if index == 0:
        d["faults"][0] = ramp
    else:
        d["faults"].append(ramp)
    with pytest.raises(swarmftc.ScenarioError) as err:
        swarmftc.scenario_from_dict(d, "s.toml")
    e = err.value
    assert e.problem == "unknown key" and e.key == f"faults[{index}].value", str(e)
    assert "rate" in str(e) and "did you mean 'value'" not in str(e), str(e)


def test_numpy_values_and_tuples_are_plain_values():
    """The schema is strict (no text for numbers), yet a scenario built in code may use
    numpy scalars and arrays and tuples: they read as the Python values they hold."""
    import numpy as np

    d = base_dict()
    d["faults"][0].update(robot=np.int64(3), start=np.float64(20.0), value=np.array([0.1, 0.2]))
    d["sim"]["duration"] = np.int32(40)
    d["team"]["ids"] = (1, 2, 3, 4, 5)
    sc = swarmftc.scenario_from_dict(d, "s.toml")
    assert sc.faults[0].robot == 3 and type(sc.faults[0].robot) is int
    assert sc.faults[0].value == [0.1, 0.2] and sc.sim.duration == 40.0
    assert sc.team.ids == [1, 2, 3, 4, 5]
    assert sc.replace(faults=[{"robot": 2, "start": 5.0, "kind": "constant",
                               "value": (0.5, 0.5)}]).faults[0].value == [0.5, 0.5]


def test_a_sweep_number_given_as_text_is_refused(tmp_path):
    from swarmftc.sweep.spec import sweep_from_dict

    (tmp_path / "s.toml").write_text(PAPER.read_text())
    with pytest.raises(swarmftc.ScenarioError) as err:
        sweep_from_dict({"base": "s.toml", "trials": "100"}, str(tmp_path / "w.toml"))
    assert err.value.key == "trials" and "valid integer" in str(err.value), str(err.value)
    spec = sweep_from_dict({"base": "s.toml", "trials": 100}, str(tmp_path / "w.toml"))
    assert spec.trials == 100


@pytest.mark.parametrize("command", ["run", "launch", "collect", "sweep", "calibrate",
                                     "report"])
def test_an_output_that_cannot_be_written_is_refused_before_any_work(command, tmp_path,
                                                                     monkeypatch):
    """--out naming a file (a directory for calibrate and report): exit status 2 and one
    line naming --out, before the simulation, processes, trials or sweep start."""
    import importlib

    def no_work(*args, **kwargs):
        raise AssertionError("started work with an output it cannot write")

    for module, name in [("swarmftc.simulate", "simulate"),
                         ("swarmftc.analysis.calibration", "calibrate"),
                         ("swarmftc.sweep.runner", "load_scenario"),
                         ("swarmftc.runtime.launch", "launch"),
                         ("swarmftc.runtime.collect", "collect"),
                         ("swarmftc.report", "write_report")]:
        monkeypatch.setattr(importlib.import_module(module), name, no_work)
    taken = tmp_path / "taken"
    taken.write_text("")
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "summary.json").write_text("{}")
    given = {"run": [str(PAPER)], "launch": [str(PAPER)], "collect": [str(tmp_path)],
             "sweep": [str(ROOT / "scenarios" / "sweeps" / "team_size.toml")],
             "calibrate": [str(PAPER)], "report": [str(run_dir)]}[command]
    out = str(tmp_path) if command in ("calibrate", "report") else str(taken)
    res = CliRunner().invoke(app, [command, *given, "--out", out])
    assert res.exit_code == 2, res.output
    assert f"key '--out' = '{out}'" in res.output and "Traceback" not in res.output


@pytest.mark.parametrize("option, value, words", [
    ("--workers", "0", "an integer >= 1"), ("--workers", "-2", "an integer >= 1"),
    ("--scheduler", "no-port-here", "missing port number")])
def test_sweep_options_out_of_range_are_one_line(option, value, words, tmp_path):
    res = CliRunner().invoke(app, ["sweep", str(ROOT / "scenarios" / "sweeps" /
                                                "team_size.toml"), option, value,
                                   "--out", str(tmp_path / "s")])
    assert res.exit_code == 2, res.output
    assert f"key '{option}'" in res.output and words in res.output
    assert not (tmp_path / "s" / "trials.parquet").exists()


def test_the_entry_points_take_a_scenario_its_path_or_its_mapping_and_name_anything_else():
    """simulate, simulate_batch, TeamDesign and calibrate accept the three forms of a
    scenario (the same design from each) and refuse another value in one typed line."""
    import tomllib

    from swarmftc.scenario import as_scenario

    data = tomllib.loads(PAPER.read_text())
    forms = [swarmftc.load_scenario(PAPER), PAPER, str(PAPER), data]
    designs = [swarmftc.TeamDesign(f) for f in forms]
    first = designs[0]
    for d in designs[1:]:
        assert d.scenario.model_dump(exclude={"source"}) == \
            first.scenario.model_dump(exclude={"source"})
        assert d.max_detection_delay == first.max_detection_delay
    assert as_scenario(forms[0]) is forms[0]
    for call in (swarmftc.simulate, swarmftc.TeamDesign, swarmftc.calibrate,
                 lambda s: swarmftc.simulate_batch(s, [swarmftc.Trial(seed=1)])):
        for bad in (None, 3, [data]):
            with pytest.raises(swarmftc.ScenarioError) as exc:
                call(bad)
            assert exc.value.key == "scenario" and "a mapping of scenario" in str(exc.value)


@pytest.mark.parametrize("trials, kwargs, key", [
    ([], {}, "trials"), ("12", {}, "trials"), ([1, 2], {}, "trials[0]"),
    ([swarmftc.Trial(seed=1), swarmftc.Trial(seed=-1)], {}, "trials[1].seed"),
    ([swarmftc.Trial(seed=1.5)], {}, "trials[0].seed"),
    ([swarmftc.Trial(seed=1)], {"record_every": 0}, "record_every"),
    ([swarmftc.Trial(seed=1)], {"record_every": 2.5}, "record_every")])
def test_a_batch_it_cannot_run_is_refused_naming_the_argument(trials, kwargs, key):
    with pytest.raises(swarmftc.ScenarioError) as exc:
        swarmftc.simulate_batch(PAPER, trials, **kwargs)
    assert exc.value.key == key and exc.value.source == "<call>"


@pytest.mark.parametrize("body, key, words", [
    ('[axes]\n"noise.std" = [0.1]', "axes", "[[axes]] tables"),
    ('[[axes]]\nkey = "noise.std"\nvalues = []', "axes[0].values", "at least 1 item"),
    ('[random]\n"faults[0].start" = { uniform = [5.0, 1.0] }', "random.faults[0].start.uniform",
     "low <= high"),
    ('[random]\n"faults[0].start" = { uniform = [1.0, inf] }',
     "random.faults[0].start.uniform[1]", "finite"),
    ('[random]\n"faults[0].start" = { choice = [] }', "random.faults[0].start.choice",
     "at least 1 item"),
    ('[random]\n"faults[0].start" = { choice = [1.0], uniform = [1.0, 2.0] }',
     "random.faults[0].start", "both forms given"),
    ('[random]\n"faults[0].start" = { uniformm = [1.0, 2.0] }',
     "random.faults[0].start.uniformm", "did you mean 'uniform'")])
def test_a_sweep_draw_or_axis_it_cannot_use_names_its_own_form(body, key, words, tmp_path):
    """A [random] draw's error comes from the form it is written in (an empty choice is
    not 'unknown key choice'), list positions read [i], a reversed or infinite uniform
    range is refused at load (not numpy's error mid-sweep), and a [axes] table says the
    [[axes]] form."""
    from swarmftc.sweep import load_sweep

    path = tmp_path / "sweep.toml"
    path.write_text(f'base = "{PAPER}"\ntrials = 2\n{body}\n')
    with pytest.raises(swarmftc.ScenarioError) as exc:
        load_sweep(path)
    assert exc.value.key == key and words in str(exc.value), str(exc.value)


def test_a_run_too_long_for_this_machine_is_refused_with_the_longest_that_fits(monkeypatch):
    """With 1 MiB of memory (patched), the per-step tables (5 floats a step in 2-D) fit
    half of it up to 13,106 steps: that run loads, one step more is refused naming
    sim.duration, the memory and the longest duration."""
    import swarmftc.validation as validation

    monkeypatch.setattr(validation, "physical_memory_bytes", lambda: 2**20)
    data = base_dict()
    dt = data["sim"]["dt"]
    longest = (2**19 // 40 - 1) * dt
    for fault in data["faults"]:
        fault["start"] = 1.0
    data["sim"]["duration"] = round(longest, 6)
    swarmftc.scenario_from_dict(data)
    data["sim"]["duration"] = round(longest + dt, 6)
    with pytest.raises(swarmftc.ScenarioError) as exc:
        swarmftc.scenario_from_dict(data)
    assert exc.value.key == "sim.duration" and f"at most {longest:.4g} s" in exc.value.valid
    assert "GiB of its 0.000977 GiB" in exc.value.problem


@pytest.mark.parametrize("std", [1e-100, 1e-13, 1e7, 1e200])
def test_noise_beyond_float64s_reach_is_refused_in_one_line(std):
    """noise.std far from 1 m either way made the design's Riccati equation fail (an
    ArithmeticError from SciPy) or overflow; now the key and the range are named."""
    data = base_dict()
    data["noise"]["std"] = std
    with pytest.raises(swarmftc.ScenarioError) as exc:
        swarmftc.scenario_from_dict(data)
    assert exc.value.key == "noise.std" and "1e-12 to 1e+06" in exc.value.valid
    data["noise"]["std"] = 1e-12
    swarmftc.TeamDesign(swarmftc.scenario_from_dict(data)).report(information=True)


@pytest.mark.parametrize("fault, field", [
    ({"kind": "constant"}, "value"), ({"kind": "stuck"}, "value"),
    ({"kind": "intermittent", "period": 1.0, "duty": 0.5}, "value"),
    ({"kind": "runaway", "time_constant": 1.0}, "value"), ({"kind": "ramp"}, "rate")])
def test_a_fault_beyond_float64s_reach_is_refused_in_one_line(fault, field):
    """A fault's value or rate of 1e300 was accepted and made the report's norms inf
    (numpy's overflow warnings, NaN from inf / inf); now the key and the range are named,
    and the largest accepted magnitude simulates to finite residuals without a warning."""
    data = base_dict(sim={"duration": 24.0, "dt": 0.01, "seed": 1})
    data["faults"] = [{"robot": 2, "start": 20.0, **fault, field: [1e300, 0.0]}]
    with pytest.raises(swarmftc.ScenarioError) as exc:
        swarmftc.scenario_from_dict(data)
    assert exc.value.key == f"faults[0].{field}" and "-1e+06 to 1e+06" in exc.value.valid
    data["faults"][0][field] = [-1e6, 1e6]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = swarmftc.simulate(data)
        s = res.summary()
    assert np.isfinite(res.x).all() and not np.isinf(res.r_norm).any()   # (NaN: excluded)
    assert {d["observer"] for d in s["detections"] if d["robot"] == 2} >= {1, 3, 4, 5}
    assert s["false_alarms"] == [] and s["final"]["team"] == [1, 3, 4, 5]


def test_a_stuck_wheel_beyond_float64s_reach_is_refused_in_one_line():
    data = base_dict(robot={"model": "unicycle"})
    data["faults"] = [{"robot": 2, "start": 20.0, "kind": "wheel_stuck", "wheel": "left",
                       "value": -1e7}]
    with pytest.raises(swarmftc.ScenarioError) as exc:
        swarmftc.scenario_from_dict(data)
    assert exc.value.key == "faults[0].value" and "(rad/s)" in exc.value.valid


@pytest.mark.parametrize("section, key", [("fdi", "max_detection_delay"),
                                          ("recovery", "grace")])
def test_a_delay_longer_than_any_run_runs_as_one_just_past_its_end(section, key):
    """Delta_d_max or a grace of 1e300 s (an int64 overflow in the compiled loop before):
    the run is the one with the delay just past its end, to the last value."""
    data = base_dict(recovery={"strategy": "grace", "grace": 1.0})
    data["sim"]["duration"] = 24.0
    data[section][key] = 1e300
    huge = swarmftc.simulate(data)
    data[section][key] = 24.0 + 0.01
    just_past = swarmftc.simulate(data)
    for name in ("x", "r_norm", "mu"):
        np.testing.assert_array_equal(getattr(huge, name), getattr(just_past, name))
    assert huge.isolations == just_past.isolations and huge.summary()["resizes"] == \
        just_past.summary()["resizes"]


def _key_paths(data, prefix=()):
    """Every key path of a parsed TOML mapping (list entries: the first three)."""
    items = data.items() if isinstance(data, dict) else \
        enumerate(data[:3]) if isinstance(data, list) else ()
    for key, value in items:
        yield (*prefix, key)
        yield from _key_paths(value, (*prefix, key))


JUNK = [None, -1, 0, 1, 10**9, 1e300, -1e300, 1e-300, float("nan"), float("inf"), "x", "",
        [], [[]], [1], [1, 2, 3], {}, True, [0.0, 0.0], [[1, 2]], "auto"]


@settings(max_examples=300, deadline=None)
@given(name=st.sampled_from(["paper.toml", "paper_unicycle.toml", "paper_ramp.toml"]),
       pick=st.integers(0, 10_000), junk=st.sampled_from(JUNK))
def test_any_one_key_set_to_junk_is_accepted_or_one_typed_error(name, pick, junk):
    """One key of a shipped scenario (any depth) replaced by a junk value: the scenario
    validates and its design reports, or a SwarmFTCError says why; never another
    exception (the class of input the fuzzers of docs/performance.md ran by thousands)."""
    import copy

    import tomllib

    data = tomllib.loads((ROOT / "scenarios" / name).read_text())
    paths = list(_key_paths(data))
    path = paths[pick % len(paths)]
    changed = copy.deepcopy(data)
    holder = changed
    for key in path[:-1]:
        holder = holder[key]
    holder[path[-1]] = copy.deepcopy(junk)
    try:
        swarmftc.TeamDesign(swarmftc.scenario_from_dict(changed)).report()
    except swarmftc.SwarmFTCError:
        pass
