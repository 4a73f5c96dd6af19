"""The plant interface: what the simulators and the plant process need of a robot model."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar

import numpy as np


class Plant(ABC):
    """The robots' physics for B trials of one team (B = 1 for one run or the plant process).

    A plant owns the robots' physical state. Each control period the loops hand it the
    commands the robots apply, ``u`` (B, m, n) m/s, and the fault effects on them, ``gain``
    (B, m) and ``bias`` (B, m, n) m/s (eq. 1 with a fault: ``gain u + bias`` is what the
    actuators deliver), and it advances by one period ``design.dt`` (in as many sub-steps
    as it likes). :attr:`positions` (B, m, n) m are the controlled points' true positions:
    the scheme measures them (plus the scenario's noise) and runs on them.

    ``compiled = True`` marks the plants the compiled loops step inline, the single
    integrator and the kinematic unicycle (:mod:`swarmftc.plants.inline`, by their
    ``inline_model`` code): the simulators then keep their state in their own arrays and
    create no plant object. Every other plant runs from Python between periods: the
    simulators stop after each period and call :meth:`step`.

    Subclasses are built as ``Plant(design, x0, seeds)`` with x0 (B, m, n) the start
    positions and seeds (B,) each trial's seed (for a plant's own random start state; None:
    the scenario's ``sim.seed``).
    """

    compiled: ClassVar[bool] = False
    inline_model: ClassVar[int] = -1
    #: the attributes (arrays) that are the whole physical state, for :meth:`state` and
    #: :meth:`restore` (a restarted plant process resumes from them); None: not kept
    STATE: ClassVar[tuple[str, ...] | None] = None

    def __init__(self, design, x0: np.ndarray, seeds=None):
        self.design = design
        self.dt = design.dt

    @property
    @abstractmethod
    def positions(self) -> np.ndarray:
        """(B, m, n) m: the controlled points' true positions now."""

    @abstractmethod
    def step(self, u: np.ndarray, gain: np.ndarray, bias: np.ndarray,
             active: np.ndarray | None = None) -> None:
        """Advance one period: u (B, m, n) m/s, gain (B, m), bias (B, m, n) m/s. ``active``
        (B, m) bool, if given: only those robots advance (the realtime plant process steps
        each robot with its own commands as they arrive); the others keep their state.
        A plant with wheels also takes ``wheels=(gain, bias)``, (B, m, 2) each: the wheel
        faults' effects (:func:`~swarmftc.faults.wheel_effect`), passed only in runs that
        have wheel faults."""

    def state(self) -> dict[str, np.ndarray]:
        """A copy of the physical state (:attr:`STATE`), for :meth:`restore`."""
        if self.STATE is None:
            raise NotImplementedError(f"{type(self).__name__} keeps no restorable state")
        return {name: np.array(getattr(self, name)) for name in self.STATE}

    def restore(self, state: dict[str, np.ndarray]) -> None:
        """Set the physical state to one :meth:`state` returned (arrays copied in place)."""
        if self.STATE is None:
            raise NotImplementedError(f"{type(self).__name__} keeps no restorable state")
        for name in self.STATE:
            getattr(self, name)[...] = state[name]

