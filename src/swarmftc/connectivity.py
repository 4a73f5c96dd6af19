"""Strong connectivity of a team's graph, in ``O(m + E)`` per check (compiled searches).

Edges are given by roster position as two int arrays ``src -> dst`` (``dst`` hears
``src``). A resize must leave the rest of the team strongly connected, so the checks that
matter at scale are "is it strongly connected" and "which single exclusion splits it":
the latter is one check per robot, ``O(m (m + E))`` in all. A graph is strongly connected
iff one live node reaches every live node along the edges and against them.
"""

from __future__ import annotations

import numpy as np
from numba import njit


def _csr(m: int, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Neighbours ``b`` of every node ``a`` as CSR (ptr (m + 1,), idx (E,))."""
    order = np.argsort(a, kind="stable")
    ptr = np.zeros(m + 1, dtype=np.int64)
    np.cumsum(np.bincount(a, minlength=m), out=ptr[1:])
    return ptr, np.ascontiguousarray(b[order], dtype=np.int64)


@njit(cache=True)
def _reaches_all(ptr, idx, live, start, seen, stack):  # pragma: no cover - compiled
    """True if ``start`` reaches every live node through live nodes."""
    seen[:] = False
    seen[start] = True
    top = 0
    stack[top] = start
    top += 1
    count = 1
    while top > 0:
        top -= 1
        u = stack[top]
        for e in range(ptr[u], ptr[u + 1]):
            v = idx[e]
            if live[v] and not seen[v]:
                seen[v] = True
                stack[top] = v
                top += 1
                count += 1
    total = 0
    for v in range(live.shape[0]):
        if live[v]:
            total += 1
    return count == total


@njit(cache=True)
def _strong(out_ptr, out_idx, in_ptr, in_idx, live, seen, stack):  # pragma: no cover
    start = -1
    for v in range(live.shape[0]):
        if live[v]:
            start = v
            break
    if start < 0:
        return False
    return (_reaches_all(out_ptr, out_idx, live, start, seen, stack)
            and _reaches_all(in_ptr, in_idx, live, start, seen, stack))


@njit(cache=True)
def _splitting(out_ptr, out_idx, in_ptr, in_idx, first):  # pragma: no cover - compiled
    m = out_ptr.shape[0] - 1
    live = np.ones(m, dtype=np.bool_)
    seen = np.zeros(m, dtype=np.bool_)
    stack = np.empty(m, dtype=np.int64)
    bad = np.zeros(m, dtype=np.bool_)
    for p in range(m):
        live[p] = False
        if not _strong(out_ptr, out_idx, in_ptr, in_idx, live, seen, stack):
            bad[p] = True
            if first:
                break
        live[p] = True
    return bad


def _both(m: int, src: np.ndarray, dst: np.ndarray):
    src = np.asarray(src, dtype=np.int64)
    dst = np.asarray(dst, dtype=np.int64)
    return (*_csr(m, src, dst), *_csr(m, dst, src))


def strongly_connected(m: int, src: np.ndarray, dst: np.ndarray,
                       live: np.ndarray | None = None) -> bool:
    """True if the graph on the ``live`` positions (bool (m,), all if None) is strongly
    connected (an empty graph is not)."""
    live = np.ones(m, bool) if live is None else np.asarray(live, bool)
    return bool(_strong(*_both(m, src, dst), live, np.zeros(m, bool),
                        np.empty(m, np.int64)))


def splitting_positions(m: int, src: np.ndarray, dst: np.ndarray,
                        first: bool = False) -> list[int]:
    """Positions whose exclusion leaves the other robots not strongly connected (only the
    first one found if ``first``)."""
    if m <= 1:
        return []
    return np.flatnonzero(_splitting(*_both(m, src, dst), first)).tolist()
