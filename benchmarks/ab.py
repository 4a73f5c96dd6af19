"""Run one benchmark script against two builds of swarmftc, alternately, in one run.

    python benchmarks/ab.py --old ../old/src [--rounds 2] bench_sim.py [args...]

Each round runs the script once with ``PYTHONPATH`` at the old build's ``src`` and once at
this checkout's (the order alternates between rounds, so that a change in the machine's
load affects both). Every number the script prints is kept per line; the table shows, for
each printed line, the best value of each build (the smallest for a number followed by a
unit of time or memory, ``s``, ``ms``, ``MiB``; the largest otherwise: rates, speed-ups,
real-time factors) and new/old. The script itself is this checkout's, for both builds: the
benchmark is the same code, only the package under it differs. Keep the old build in a git
worktree (``git worktree add ../old <commit>``); its numba cache is its own.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
NEW_SRC = HERE.parent / "src"
NUMBER = re.compile(r"(?<![\w.=])([-+]?\d[\d,]*\.?\d*(?:[eE][-+]?\d+)?)\s*([A-Za-z/]*)")
LOWER = {"s", "ms", "us", "MiB", "GiB", "KiB"}  # units where smaller is better


def run(script: str, args: list[str], src: Path) -> list[str]:
    env = {**os.environ, "PYTHONPATH": str(src)}
    out = subprocess.run([sys.executable, str(HERE / script), *args], env=env, check=True,
                         capture_output=True, text=True).stdout
    return out.splitlines()


def numbers(line: str) -> list[tuple[float, bool]]:
    """Every number of a line with whether smaller is better (by the unit after it)."""
    return [(float(x.replace(",", "")), unit.split("/")[0] in LOWER)
            for x, unit in NUMBER.findall(line)]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--old", required=True, help="the old build's src directory")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("script")
    ap.add_argument("args", nargs=argparse.REMAINDER)
    a = ap.parse_args()
    builds = {"old": Path(a.old).resolve(), "new": NEW_SRC}
    outputs: dict[str, list[list[str]]] = {"old": [], "new": []}
    for r in range(a.rounds):
        order = ("old", "new") if r % 2 == 0 else ("new", "old")
        for name in order:
            print(f"round {r + 1}: {name} ({builds[name]})", file=sys.stderr, flush=True)
            outputs[name].append(run(a.script, a.args, builds[name]))
    print(f"{a.script} {' '.join(a.args)}: best of {a.rounds} rounds per build, "
          "alternating; new/old per printed number\n")
    for i, line in enumerate(outputs["new"][0]):
        vals = {k: [numbers(o[i]) if i < len(o) else [] for o in v] for k, v in outputs.items()}
        if not any(vals["new"]) or any(len(x) != len(vals["new"][0]) for v in vals.values()
                                       for x in v):
            print(line)
            continue
        best = {k: [(min if col[0][1] else max)(x for x, _ in col) for col in zip(*v)]
                for k, v in vals.items()}
        lower = [low for _, low in vals["new"][0]]
        pairs = [f"{o:g} -> {n:g} ({n / o:.3f}{', lower is better' if low else ''})"
                 if o else f"{o:g} -> {n:g}"
                 for o, n, low in zip(best["old"], best["new"], lower)]
        print(line)
        print("    old -> new (new/old): " + "; ".join(pairs))


if __name__ == "__main__":
    main()
