"""Names of a package imported on first use (PEP 562), so that a process imports only the
modules it uses: a robot's or the plant's process no longer imports matplotlib, SciPy's
statistics and optimizers or networkx (its start-up CPU halved), and a restarted plant is
back sooner on a loaded machine (``benchmarks/bench_hosts.py --only restart --load 3``)."""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any


def lazy_names(package: str, namespace: dict[str, Any],
               where: Mapping[str, str]) -> tuple[Callable[[str], Any], Callable[[], list]]:
    """The ``__getattr__`` and ``__dir__`` of ``package`` (whose globals are ``namespace``)
    for the names in ``where``: name -> ``".module"`` (the name is that module's attribute)
    or ``".module:"`` (the name is the module itself). A name, once imported, is stored
    in ``namespace``. A name that is also one of the package's submodules must not be lazy
    (importing the submodule would bind the module under it)."""

    def __getattr__(name: str) -> Any:
        spec = where.get(name)
        if spec is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = importlib.import_module(spec.rstrip(":"), package)
        if not spec.endswith(":"):
            value = getattr(value, name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted({*namespace, *where})

    return __getattr__, __dir__
