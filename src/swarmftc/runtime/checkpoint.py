"""What a restarted realtime plant process resumes from (``--clock realtime``).

The plant is the robots' physics and their position sensors; if its process dies, the
robots run on without measurements (their periods decide nothing) and their commands go
unheard. Started again with the same command line, the plant finds its checkpoint in its
``--out`` directory and resumes: the physical state, each robot's next step to integrate,
the run's clock ``t0`` and the robots' start nonces. Each robot re-sends the commands of
the steps the plant has not acknowledged (a measurement of step ``q`` acknowledges the
commands before ``q``), so the plant integrates every robot's commands again from the
checkpoint on, in order, with the same noise: the replayed motion is the motion the
robots already saw, bit for bit.

Files in the plant's directory while a run goes on: ``plant.x.npy`` and ``plant.u.npy``
(memory-mapped records, true positions and applied commands, (steps, m, n); the operating
system keeps what was written even if the process is killed) and
``plant.checkpoint.npz`` (rewritten atomically every :data:`EVERY` s). A plant that ends
normally writes ``plant.npz`` and removes them.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from ..errors import GaveUp

CHECKPOINT = "plant.checkpoint.npz"
RECORDS = ("plant.x.npy", "plant.u.npy")
EVERY = 0.1    # s between checkpoints
GRACE = 60.0   # s after a run's last step within which its plant may still resume


class PlantRecord:
    """The realtime plant's records ``xs`` (positions) and ``us`` (commands), each
    (steps, m, n), memory-mapped in ``out_dir``, and its checkpoint (:meth:`save`)."""

    def __init__(self, out_dir: str | Path, shape: tuple[int, int, int], resume: bool):
        self.dir = Path(out_dir)
        mode = "r+" if resume else "w+"
        self.xs, self.us = (np.lib.format.open_memmap(self.dir / name, mode=mode,
                                                      dtype=np.float64, shape=shape)
                            for name in RECORDS)
        if not resume:
            self.xs[...] = np.nan
            self.us[...] = 0.0
        self._saved = -np.inf

    def save(self, tick: int, k: np.ndarray, vel: np.ndarray, state, t0: float,
             nonces: dict, scenario_json: str, force: bool = False) -> None:
        """Write the checkpoint (at most every :data:`EVERY` s unless ``force``): the
        tick, each robot's next step ``k`` (m,), velocities ``vel`` (m, n), the plant's
        physical ``state`` (:meth:`~swarmftc.plants.Plant.state`: the dict, or the method,
        called only when a checkpoint is written), ``t0`` and ``nonces``."""
        now = time.monotonic()
        if not force and now - self._saved < EVERY:
            return
        self._saved = now   # (the records need no flush: a killed process's pages stay)
        if callable(state):
            state = state()
        tmp = self.dir / (CHECKPOINT + ".tmp.npz")
        np.savez(tmp, tick=tick, k=k, vel=vel, t0=t0, nonces=json.dumps(nonces),
                 scenario_json=scenario_json, state_names=json.dumps(sorted(state)),
                 **{f"state_{name}": value for name, value in state.items()})
        os.replace(tmp, self.dir / CHECKPOINT)

    def close(self) -> None:
        """The run ended and ``plant.npz`` is written: remove the checkpoint and records."""
        del self.xs, self.us
        for name in (CHECKPOINT, *RECORDS):
            (self.dir / name).unlink(missing_ok=True)


def find_checkpoint(out_dir: str | Path, scenario_json: str, run_length: float) -> dict | None:
    """The checkpoint of an unfinished run in ``out_dir`` to resume, or None if there is
    none. Raises :class:`~swarmftc.errors.GaveUp` if there is one that cannot be resumed:
    another scenario's, or one whose run (``run_length`` s) ended over :data:`GRACE` s ago
    (remove the file or choose another ``--out``)."""
    path = Path(out_dir) / CHECKPOINT
    if not path.exists():
        return None
    try:
        with np.load(path) as z:
            data = {name: z[name] for name in z.files}
    except (OSError, ValueError) as exc:
        raise GaveUp(f"plant: unreadable checkpoint {path} ({exc}); remove it to start a "
                     "new run") from None
    if str(data["scenario_json"]) != scenario_json:
        raise GaveUp(f"plant: {path} is the checkpoint of another scenario's run; remove it "
                     "or choose another --out to start a new run")
    t0 = float(data["t0"])
    if time.time() > t0 + run_length + GRACE:
        raise GaveUp(f"plant: {path} is the checkpoint of a run that ended "
                     f"{time.time() - t0 - run_length:.0f} s ago; remove it or choose another "
                     "--out to start a new run")
    names = json.loads(str(data["state_names"]))
    return {"tick": int(data["tick"]), "k": data["k"].astype(np.int64),
            "vel": data["vel"], "t0": t0, "nonces": json.loads(str(data["nonces"])),
            "state": {name: data[f"state_{name}"] for name in names}}
