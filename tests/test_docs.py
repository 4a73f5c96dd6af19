"""The documentation (issue 17): the site builds with warnings as errors, the tutorial's
commands and code run as written, the generated references cover every command, option
and scenario key, and the README stays short."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import copy_checkout
from swarmftc.reference import (
    _meanings,
    cli_commands,
    cli_reference,
    documented,
    scenario_keys,
    scenario_reference,
)

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
BIN = Path(sys.executable).parent


def _blocks(page: Path) -> list[tuple[str, str]]:
    """(language, code) of every fenced block of ``page``, in order."""
    return re.findall(r"^```(\w+)\n(.*?)^```", page.read_text(), re.S | re.M)


def test_readme_is_short_and_links_into_the_site():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 160
    for target in re.findall(r"\]\((docs/[^)#]+)", readme):
        assert (ROOT / target).exists(), target


def test_every_command_and_option_is_in_the_cli_reference():
    page = cli_reference()
    readme = (ROOT / "README.md").read_text() + (DOCS / "index.md").read_text()
    shown = set(re.findall(r"(?<![\w./-])swarmftc (\w+)", readme)) - {"is", "and"}
    commands = cli_commands()
    assert shown <= set(commands), shown - set(commands)
    for name, options in commands.items():
        assert f"## `swarmftc {name}`" in page, name
        section = page.split(f"## `swarmftc {name}`")[1].split("\n## ")[0]
        for opt in options:
            if opt == "--crash-at":   # hidden: for tests of crashes
                continue
            assert f"`{opt}`" in section, (name, opt)


def test_every_scenario_key_has_a_meaning():
    meanings = _meanings((DOCS / "howto" / "scenarios.md").read_text())
    keys = scenario_keys()
    assert {"team.ids", "fdi.thresholds", "sim.dt", "faults[].value", "links.loss"} <= {
        k["key"] for k in keys}
    missing = [k["key"] for k in keys if documented(k["key"], meanings) is None]
    assert missing == [], f"scenario keys without a line in docs/howto/scenarios.md: {missing}"
    page = scenario_reference((DOCS / "howto" / "scenarios.md").read_text())
    for k in keys:
        assert f"| `{k['key']}` |" in page


def test_site_builds_with_warnings_as_errors(tmp_path):
    pytest.importorskip("mkdocs")
    pytest.importorskip("mkdocstrings")
    started = time.monotonic()
    proc = subprocess.run([str(BIN / "mkdocs"), "build", "--strict", "--site-dir",
                           str(tmp_path / "site")], cwd=ROOT, capture_output=True, text=True,
                          timeout=600, env=dict(os.environ, NO_MKDOCS_2_WARNING="1"))
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    pages = list((tmp_path / "site").rglob("index.html"))
    print(f"mkdocs build: {time.monotonic() - started:.1f} s, {len(pages)} pages")
    assert len(pages) >= 14
    cli = (tmp_path / "site" / "reference" / "cli" / "index.html").read_text()
    assert "swarmftc launch" in cli and "--foxglove" in cli
    api = (tmp_path / "site" / "reference" / "api" / "index.html").read_text()
    assert "simulate" in api and "write_report" in api


@pytest.mark.skipif(shutil.which("git") is None or not (ROOT / ".git").exists(),
                    reason="needs a git checkout")
def test_the_tutorial_runs_as_written(tmp_path):
    blocks = _blocks(DOCS / "tutorial.md")
    assert len(blocks) >= 6
    repo = tmp_path / "repo"
    copy_checkout(repo, skip=("docs/", "tests/"))
    (repo / "out").mkdir()
    env = dict(os.environ, PATH=f"{BIN}{os.pathsep}{os.environ['PATH']}")
    ran = 0
    for lang, code in blocks:
        if lang == "bash" and code.strip().startswith("make "):
            continue   # the set-up itself: tests/test_setup.py builds a fresh environment
        cmd = ["bash", "-euo", "pipefail", "-c", code] if lang == "bash" else \
            [sys.executable, "-c", code]
        started = time.monotonic()
        proc = subprocess.run(cmd, cwd=repo, env=env, capture_output=True, text=True,
                              timeout=900)
        assert proc.returncode == 0, f"{lang} block:\n{code}\n{proc.stdout[-2000:]}" \
                                     f"{proc.stderr[-3000:]}"
        assert "Traceback" not in proc.stderr
        print(f"{time.monotonic() - started:6.1f} s  {code.strip().splitlines()[0]}")
        ran += 1
    assert ran == len(blocks) - 1
    for made in ("out/quick/report.html", "out/quick/animation.mp4", "out/loss/report.html",
                 "out/launch/run.mcap", "out/launch/summary.json"):
        assert (repo / made).exists(), made
