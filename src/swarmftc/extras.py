"""Optional dependencies ("extras"): which commands need which, and one clear error when an
extra is missing.

``make run`` installs every extra (``pip install -e '.[all]'``), so every command the README
shows works after it. ``pip install swarmftc`` alone installs the simulator, sweeps on local
processes, ``check``, ``calibrate`` and ``collect``; a command that needs an extra it lacks
stops with one line naming the extra and how to install it, and exits 2
(:class:`~swarmftc.errors.MissingExtra`).
"""

from __future__ import annotations

import importlib
import importlib.util

from .errors import MissingExtra

#: extra -> (importable module, PyPI distribution) pairs it installs
EXTRAS: dict[str, tuple[tuple[str, str], ...]] = {
    "runtime": (("zenoh", "eclipse-zenoh"), ("cryptography", "cryptography")),
    "dask": (("distributed", "dask[distributed]"),),
    "physics": (("mujoco", "mujoco"),),
    "video": (("av", "av"),),
    "report": (("plotly", "plotly"),),
    "mcap": (("mcap", "mcap"), ("rosbags", "rosbags"), ("zstandard", "zstandard")),
    "foxglove": (("foxglove", "foxglove-sdk"), ("rosbags", "rosbags")),
}


def missing(extra: str) -> list[str]:
    """The distributions of ``extra`` whose module cannot be found (``[]``: installed).
    Looks the modules up without importing them."""
    absent = []
    for module, dist in EXTRAS[extra]:
        try:
            found = importlib.util.find_spec(module) is not None
        except (ImportError, ValueError):
            found = False
        if not found:
            absent.append(dist)
    return absent


def require(extra: str, needed_by: str) -> None:
    """Raise :class:`~swarmftc.errors.MissingExtra` if ``extra`` is not installed;
    ``needed_by`` names what needs it (``"swarmftc launch"``)."""
    absent = missing(extra)
    if absent:
        raise MissingExtra(extra, needed_by, absent)


def import_from(extra: str, module: str, needed_by: str):
    """``import module``, or :class:`~swarmftc.errors.MissingExtra` naming ``extra`` if the
    import fails for want of it."""
    try:
        return importlib.import_module(module)
    except ImportError:
        absent = missing(extra) or [module]
        raise MissingExtra(extra, needed_by, absent) from None


__all__ = ["EXTRAS", "import_from", "missing", "require"]
