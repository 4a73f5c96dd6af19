"""Typed errors. Every input problem names where it is, what was given and what is valid."""

from __future__ import annotations

from typing import Any


class SwarmFTCError(Exception):
    """Base class of every error swarmftc raises on purpose."""


class ScenarioError(SwarmFTCError, ValueError):
    """A scenario (file or mapping) is invalid.

    Attributes name the ``source`` (file path or ``"<dict>"``), the dotted ``key``
    (``"gains.observer"``, ``"faults[0].robot"``), the offending ``value`` and what
    would be ``valid``. ``str(err)`` is one line a user can act on.
    """

    def __init__(self, source: str, key: str, value: Any, valid: str, problem: str = ""):
        self.source = source
        self.key = key
        self.value = value
        self.valid = valid
        self.problem = problem
        shown = _short(value)
        what = f": {problem}" if problem else ""
        super().__init__(f"{source}: key '{key}' = {shown}{what}; valid: {valid}")


class GaveUp(SwarmFTCError, RuntimeError):
    """A runtime process gave up: no peers, no start signal, no measurement within its
    timeout. It has written its log first; the command says why in one line and exits with
    :attr:`exit_code` (4; 2 is bad input)."""

    exit_code = 4


class MissingExtra(SwarmFTCError, ImportError):
    """A command needs an optional dependency ("extra") that is not installed. One line
    names the extra, what needs it and the install command; exit status 2."""

    exit_code = 2

    def __init__(self, extra: str, needed_by: str, absent: list[str]):
        self.extra = extra
        self.needed_by = needed_by
        self.absent = list(absent)
        super().__init__(
            f"{needed_by} needs the '{extra}' extra, which is not installed (missing: "
            f"{', '.join(self.absent)}): pip install 'swarmftc[{extra}]' (make run installs "
            f"every extra)")


class DesignError(SwarmFTCError, ValueError):
    """A quantity the scheme needs cannot be derived (e.g. eq. 36 has no solution)."""


def _short(value: Any, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def did_you_mean(name: str, options) -> str:
    """``"; did you mean 'X'?"`` for the option nearest to a misspelt ``name`` (difflib's
    ratio at least 0.6), else ``""``."""
    import difflib

    close = difflib.get_close_matches(str(name), [str(o) for o in options], n=1, cutoff=0.6)
    return f"; did you mean '{close[0]}'?" if close else ""

