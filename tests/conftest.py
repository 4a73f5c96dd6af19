"""Shared fixtures: the paper scenario and small valid scenarios to vary."""

from __future__ import annotations

import copy
import importlib
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import swarmftc

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper.toml"
BENCH_COLD = ROOT / "benchmarks" / "bench_cold.py"
WARM_MIN_TESTS = 100   # a run of at least this many tests first fills numba's cache
WARM_TIMEOUT = 1200    # s for the warm-up's processes


def benchmark_module(name: str):
    """The script ``benchmarks/<name>.py`` imported as a module (its ``main`` not run)."""
    sys.path.insert(0, str(BENCH_COLD.parent))
    try:
        return importlib.import_module(name)
    finally:
        sys.path.remove(str(BENCH_COLD.parent))


def pytest_collection_finish(session):
    """Before a run of many tests (the suite), compile the kernels most tests share in two
    processes at once: ``bench_cold``'s first uses, split as its ``WARM_PARTS``, into the
    checkout's numba cache (the tests then load them; serially, the first test to use each
    kernel compiles it, one core idle). A cache already filled takes seconds.
    ``SWARMFTC_TEST_WARM=0`` skips it. A part that fails is reported and the tests run on:
    each compiles what it needs, and the failure shows in the tests that share it."""
    if (len(session.items) < WARM_MIN_TESTS or session.config.option.collectonly
            or os.environ.get("SWARMFTC_TEST_WARM") == "0"):
        return
    parts = benchmark_module("bench_cold").WARM_PARTS
    started = time.monotonic()
    procs = [subprocess.Popen([sys.executable, str(BENCH_COLD), "--stages", "--only", part],
                              cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              text=True) for part in parts]
    lines = []
    for part, proc in zip(parts, procs):
        try:
            out, _ = proc.communicate(timeout=WARM_TIMEOUT)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
        if proc.returncode == 0:   # its last line: the part's total
            lines.append(f"  stages {part}: " + " ".join(out.strip().splitlines()[-1].split()))
        else:
            lines.append(f"  stages {part}: FAILED (exit {proc.returncode}):")
            lines += ["    " + line for line in out[-3000:].splitlines()]
    session.config._swarmftc_warm = (time.monotonic() - started, lines)


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    """The warm-up's wall time and each part's total (or its failure's output)."""
    warm = getattr(config, "_swarmftc_warm", None)
    if warm is not None:
        terminalreporter.write_sep("-", f"numba warm-up before the tests: {warm[0]:.1f} s "
                                   "(two processes at once)")
        for line in warm[1]:
            terminalreporter.write_line(line)


def interrupted_command(args: list[str], started, wait: float = 240.0) -> tuple[int, str]:
    """``swarmftc ARGS`` in a process, sent SIGINT once ``started()`` holds (or after
    ``wait`` s); its exit status and its output."""
    import signal

    proc = subprocess.Popen([sys.executable, "-m", "swarmftc.cli", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + wait
    while not started() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    text = proc.communicate(timeout=120)[0]   # (a full pipe never stalls it)
    return proc.returncode, text


def ring_with_chords(ids: list[int]) -> list[list[int]]:
    """Directed ring ids[p] -> ids[p+1] plus chords ids[p] -> ids[p+2]: survives any exclusion."""
    m = len(ids)
    edges = [[ids[p], ids[(p + 1) % m]] for p in range(m)]
    if m > 3:
        edges += [[ids[p], ids[(p + 2) % m]] for p in range(m)]
    else:
        edges += [[ids[(p + 1) % m], ids[p]] for p in range(m)]
    return edges


def base_dict(m: int = 5, dim: int = 2, **sections) -> dict:
    """A small valid scenario (paper-like, shorter) as a dict; ``sections`` are merged in."""
    ids = list(range(1, m + 1))
    data = {
        "name": "test",
        "team": {"ids": ids, "dim": dim},
        "graph": {"edges": ring_with_chords(ids)},
        "gains": {"observer": 5.0, "control": 3.0},
        "noise": {"std": 0.03},
        "mission": {
            "centroid": {"kind": "line", "start": [0.0] * dim,
                         "velocity": [0.02] + [0.0] * (dim - 1)},
            "formation": {"kind": "polygon", "radius": 0.3},
        },
        "initial": {"spread": 0.5},
        "faults": [{"robot": 2, "start": 20.0, "kind": "constant",
                    "value": [0.5, 0.5] + [0.0] * (dim - 2)}],
        "fdi": {"thresholds": "statistical", "max_detection_delay": 3.0},
        "sim": {"duration": 40.0, "dt": 0.01, "seed": 1},
    }
    for key, value in sections.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key] = {**data[key], **value}
        else:
            data[key] = value
    return copy.deepcopy(data)


@pytest.fixture(scope="session")
def paper_scenario() -> swarmftc.Scenario:
    return swarmftc.load_scenario(PAPER)


@pytest.fixture(scope="session")
def paper_result(paper_scenario) -> swarmftc.Result:
    return swarmftc.simulate(paper_scenario)


def shortened(path, duration: float = 12.0, fault_start: float = 3.0) -> swarmftc.Scenario:
    """A shipped scenario (``scenarios/paper.toml`` by default) cut to ``duration`` s, robot
    2 faulty with [0.5, 0.5] m/s from ``fault_start`` s (excluded about 7 s later)."""
    sc = swarmftc.load_scenario(path)
    return sc.replace(sim={"duration": duration}, faults=[
        {"robot": 2, "start": fault_start, "kind": "constant", "value": [0.5, 0.5]}])


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


# CI runs a fixed set of examples (reproducible); locally HYPOTHESIS_PROFILE=explore runs more.
from hypothesis import settings as _settings  # noqa: E402

_settings.register_profile("ci", derandomize=True, max_examples=12, print_blob=True)
_settings.register_profile("explore", max_examples=150, print_blob=True)
_settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


def lossy_grace_dict(duration: float = 30.0, first: float = 12.0,
                     second: float = 18.0) -> dict:
    """Six robots, 10 % message loss, grace recovery: robot 2's transient fault at ``first``
    (0.3 s long) and robot 4's lasting one at ``second``."""
    return base_dict(6, sim={"duration": duration}, links={"loss": 0.1},
                     recovery={"strategy": "grace", "grace": 0.5},
                     faults=[{"robot": 2, "start": first, "end": first + 0.3,
                              "kind": "constant", "value": [0.5, 0.5]},
                             {"robot": 4, "start": second, "kind": "constant",
                              "value": [-0.4, 0.3]}])


def copy_checkout(dest: Path, skip: tuple[str, ...] = (), compiled: bool = False) -> int:
    """Copy into ``dest`` what git tracks or would (less paths starting with ``skip``), file
    times kept; with ``compiled``, also the checkout's numba caches
    (``src/**/__pycache__/*.nbi``, ``*.nbc``). numba keys each cache on its source file's
    time and size, both kept, so the copy loads what the suite has compiled instead of
    compiling it again (every kernel's cold compile is already every CI run's first use of
    it, and ``bench_cold``'s). Returns how many cache files were copied."""
    names = subprocess.run(["git", "ls-files", "-z", "--cached", "--others",
                            "--exclude-standard"], cwd=ROOT, capture_output=True,
                           check=True).stdout.decode().split("\0")
    files = [ROOT / name for name in filter(None, names) if not name.startswith(skip)]
    caches = list((ROOT / "src").rglob("__pycache__/*.nb[ic]")) if compiled else []
    for src in files + caches:
        if src.is_file():
            target = dest / src.relative_to(ROOT)
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, target)
    return len(caches)
