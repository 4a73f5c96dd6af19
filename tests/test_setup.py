"""Set-up covers every command (issue 16, item 1).

``make run`` installs every extra, so that every command the README shows works after it:
one test builds a fresh ``make run`` environment from a copy of the repository (with the
checkout's compiled kernels: the suite compiles each of them cold already) and runs each
README command's ``--help`` and a short real invocation there. Without an extra (``pip
install swarmftc`` alone), a command that needs one ends with one line naming the extra and
exits 2: tested by hiding the extra's modules from the import system.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import copy_checkout
from swarmftc.errors import MissingExtra
from swarmftc.extras import EXTRAS, missing, require

ROOT = Path(__file__).resolve().parents[1]

# what each README command is run with in the fresh environment (besides --help)
COMMANDS = ("run", "check", "sweep", "launch", "collect", "calibrate", "plant", "robot",
            "router", "report")

BLOCKER = '''
import os, sys
_BLOCK = set(os.environ.get("SWARMFTC_TEST_BLOCK", "").split(","))


class _Blocker:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in _BLOCK:
            raise ModuleNotFoundError(f"No module named {name!r} (hidden by the test)")
        return None


sys.meta_path.insert(0, _Blocker())
'''


def readme_commands() -> set[str]:
    """The ``swarmftc <command>`` names the README shows."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    return set(re.findall(r"(?<![\w./-])swarmftc (\w+)", text)) - {"is", "and"}


def test_readme_commands_are_all_exercised():
    shown = readme_commands()
    assert shown, "the README shows no swarmftc command"
    assert shown <= set(COMMANDS), f"README commands not covered here: {shown - set(COMMANDS)}"


def test_extras_of_make_run_are_all_installed_here():
    for extra in EXTRAS:
        assert missing(extra) == [], extra
        require(extra, "this test")


def _without(tmp_path: Path, modules: str, *args: str) -> subprocess.CompletedProcess:
    (tmp_path / "sitecustomize.py").write_text(BLOCKER)
    env = dict(os.environ, SWARMFTC_TEST_BLOCK=modules,
               PYTHONPATH=os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")]))
    return subprocess.run([sys.executable, "-m", "swarmftc.cli", *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("command, modules, extra", [
    (["launch", "scenarios/paper.toml", "--out", "{tmp}/l"], "zenoh,cryptography", "runtime"),
    (["launch", "scenarios/paper.toml", "--out", "{tmp}/l"], "cryptography", "runtime"),
    (["robot", "--scenario", "scenarios/paper.toml", "--id", "1", "--connect",
      "tcp/127.0.0.1:1"], "zenoh", "runtime"),
    (["plant", "--scenario", "scenarios/paper.toml", "--connect", "tcp/127.0.0.1:1"],
     "zenoh,cryptography", "runtime"),
    (["router", "--listen", "tcp/127.0.0.1:1"], "zenoh", "runtime"),
    (["sweep", "scenarios/sweeps/link_loss.toml", "--out", "{tmp}/s", "--scheduler",
      "tcp://127.0.0.1:1"], "distributed,dask", "dask"),
    (["run", "scenarios/paper_mujoco.toml", "--out", "{tmp}/m"], "mujoco", "physics"),
    (["run", "scenarios/paper.toml", "--out", "{tmp}/l", "--animate"], "av", "video"),
    (["report", "{tmp}"], "plotly", "report"),
    (["run", "scenarios/paper.toml", "--out", "{tmp}/l", "--mcap"], "rosbags", "mcap"),
    (["launch", "scenarios/paper.toml", "--out", "{tmp}/l", "--foxglove", "8765"],
     "foxglove", "foxglove"),
])
def test_a_missing_extra_ends_in_one_line_and_exit_2(tmp_path, command, modules, extra):
    args = [a.format(tmp=tmp_path) for a in command]
    proc = _without(tmp_path, modules, *args)
    assert proc.returncode == 2, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert f"pip install 'swarmftc[{extra}]'" in lines[0]
    assert not (tmp_path / "l").exists() and not (tmp_path / "s").exists()


def test_missing_extra_from_python_is_an_import_error():
    err = MissingExtra("runtime", "swarmftc.runtime", ["eclipse-zenoh"])
    assert isinstance(err, ImportError) and err.exit_code == 2
    assert str(err).startswith("swarmftc.runtime needs the 'runtime' extra")
    with pytest.raises(KeyError):
        missing("no-such-extra")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _short_scenario(repo: Path) -> Path:
    """The paper's scenario shortened to 5 s, robot 2 faulty from 2 s."""
    text = (repo / "scenarios" / "paper.toml").read_text()
    text = text.replace("duration = 120.0", "duration = 5.0").replace("start = 60.0",
                                                                     "start = 2.0")
    path = repo / "scenarios" / "short.toml"
    path.write_text(text)
    return path


@pytest.mark.skipif(shutil.which("make") is None or shutil.which("git") is None
                    or not (ROOT / ".git").exists(),
                    reason="needs make and a git checkout (the copy: what git tracks or would)")
def test_every_readme_command_works_after_make_run(tmp_path):
    repo = tmp_path / "repo"
    kernels = copy_checkout(repo, compiled=True)
    base = getattr(sys, "_base_executable", None) or shutil.which("python3")
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH")}
    env["PATH"] = os.pathsep.join(p for p in env.get("PATH", "").split(os.pathsep)
                                  if not p.startswith(str(ROOT / ".venv")))
    started = time.monotonic()
    made = subprocess.run(["make", "run", f"PYTHON={base}"], cwd=repo, env=env,
                          capture_output=True, text=True, timeout=1800)
    assert made.returncode == 0, made.stdout[-3000:] + made.stderr[-3000:]
    print(f"make run in a fresh copy ({kernels} compiled-kernel cache files copied): "
          f"{time.monotonic() - started:.0f} s")
    assert (repo / "out" / "paper" / "summary.json").exists()
    exe = repo / ".venv" / "bin" / "swarmftc"

    def sh(*args, timeout=600):
        proc = subprocess.run([str(exe), *map(str, args)], cwd=repo, env=env,
                              capture_output=True, text=True, timeout=timeout)
        print(f"exit {proc.returncode}: swarmftc {' '.join(map(str, args))}")
        assert proc.returncode == 0, f"swarmftc {' '.join(map(str, args))}:\n" \
                                     f"{proc.stdout[-2000:]}{proc.stderr[-3000:]}"
        assert "Traceback" not in proc.stderr
        return proc.stdout

    for command in COMMANDS:
        assert "Usage" in sh(command, "--help"), command

    short = _short_scenario(repo)
    assert "strongly connected" in sh("check", short)
    sh("run", short, "--out", "out/short", "--quiet", "--animate", "--mcap")
    assert (repo / "out" / "short" / "animation.mp4").stat().st_size > 10_000
    assert (repo / "out" / "short" / "run.mcap").stat().st_size > 10_000
    sh("launch", short, "--out", "out/launch", "--quiet", "--no-figures", "--animate",
       "--mcap")   # plant + robots
    for name in ("summary.json", "animation.mp4", "run.mcap"):
        assert (repo / "out" / "launch" / name).exists(), name
    sh("collect", "out/launch/runtime", "--out", "out/collect", "--quiet", "--no-figures")
    assert (repo / "out" / "collect" / "summary.json").exists()
    sh("calibrate", short, "--trials", "1", "--duration", "20", "--out", "out/cal.toml")
    assert "model_error" in (repo / "out" / "cal.toml").read_text()
    sweep = repo / "scenarios" / "sweeps" / "short.toml"
    sweep.write_text('base = "../short.toml"\ntrials = 2\nseed = 1\n\n[[axes]]\n'
                     'key = "links.loss"\nvalues = [0.0, 0.1]\n')
    sh("sweep", sweep, "--out", "out/sweep", "--workers", "1", "--quiet")
    assert (repo / "out" / "sweep" / "summary.json").exists()
    for done in ("out/short", "out/sweep"):
        sh("report", done)
        assert (repo / done / "report.html").stat().st_size > 1_000_000

    port = _free_port()
    router = subprocess.Popen([str(exe), "router", "--listen", f"tcp/127.0.0.1:{port}"],
                              cwd=repo, env=env, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            assert router.poll() is None, router.stderr.read()
            time.sleep(0.2)
        else:
            pytest.fail("the router never listened")
    finally:
        router.send_signal(signal.SIGTERM)
        assert router.wait(timeout=30) == 0, router.stderr.read()

    example = re.search(r"```python\n(.*?)```", (repo / "README.md").read_text(), re.S)
    assert example, "README has no Python example"
    proc = subprocess.run([str(repo / ".venv" / "bin" / "python"), "-c", example.group(1)],
                          cwd=repo, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (repo / "out" / "example" / "timeseries.nc").exists()


def _pins() -> dict[str, str]:
    """constraints.txt's ``name == version`` pins, names normalised (PEP 503)."""
    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name

    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        req = Requirement(line)
        (spec,) = req.specifier
        assert spec.operator == "==" and str(req.marker) == 'python_version == "3.11"', line
        pins[canonicalize_name(req.name)] = spec.version
    return pins


def test_constraints_pin_every_requirement_within_its_range():
    """Every requirement of pyproject.toml (the package's and every extra's) has a pin in
    constraints.txt that its range allows: what ``make`` installs on CI's Python."""
    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name

    try:
        import tomllib
    except ModuleNotFoundError:   # Python 3.10
        import tomli as tomllib
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = [*project["dependencies"], *(r for extra in project["optional-dependencies"].values()
                                        for r in extra)]
    pins = _pins()
    env = {"python_version": "3.11", "extra": ""}
    for text in reqs:
        req = Requirement(text)
        if req.marker is not None and not req.marker.evaluate(env):
            continue
        name = canonicalize_name(req.name)
        assert name in pins, f"constraints.txt: no pin for {text!r}"
        assert req.specifier.contains(pins[name], prereleases=True), (text, pins[name])


@pytest.mark.skipif(sys.version_info[:2] != (3, 11) or Path(sys.prefix) != ROOT / ".venv",
                    reason="make's .venv on CPython 3.11 (where the constraints apply)")
def test_make_installed_the_pinned_versions():
    from importlib.metadata import distributions

    from packaging.utils import canonicalize_name

    pins = _pins()
    installed = {canonicalize_name(d.metadata["Name"]): d.version for d in distributions()}
    wrong = {name: (installed[name], pin) for name, pin in pins.items()
             if name in installed and installed[name] != pin}
    assert not wrong, f"installed vs constraints.txt: {wrong} (make test reinstalls)"
