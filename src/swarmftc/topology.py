"""Directed communication graph of a team.

An edge ``(j, i)`` means robot ``i`` receives from robot ``j`` (``j`` is an in-neighbour
of ``i``). Robots are named by ID; arrays are indexed by roster position, and this module
owns the ID <-> position map.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .connectivity import splitting_positions, strongly_connected

if TYPE_CHECKING:   # (networkx is imported where a graph is built: 0.08 s a process)
    import networkx as nx


@dataclass(frozen=True)
class Topology:
    """Roster (formation order) and directed edges, both by robot ID."""

    ids: tuple[int, ...]
    edges: tuple[tuple[int, int], ...]
    _pos: dict[int, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_pos", {rid: p for p, rid in enumerate(self.ids)})

    @classmethod
    def from_digraph(cls, graph: nx.DiGraph, ids: Sequence[int] | None = None) -> Topology:
        """From a networkx DiGraph whose nodes are robot IDs (edge j->i: i hears j)."""
        order = tuple(ids) if ids is not None else tuple(sorted(graph.nodes))
        return cls(order, tuple((int(j), int(i)) for j, i in graph.edges))

    @property
    def size(self) -> int:
        return len(self.ids)

    def position(self, robot_id: int) -> int:
        """Roster position of a robot ID (KeyError for an unknown ID)."""
        return self._pos[robot_id]

    def positions(self, robot_ids: Iterable[int]) -> np.ndarray:
        return np.array([self._pos[r] for r in robot_ids], dtype=np.int64)

    def digraph(self, live: np.ndarray | None = None) -> nx.DiGraph:
        """The graph on positions, restricted to ``live`` (bool (m,)) if given."""
        import networkx as nx

        g = nx.DiGraph()
        keep = np.ones(self.size, bool) if live is None else np.asarray(live, bool)
        g.add_nodes_from(int(p) for p in np.flatnonzero(keep))
        for j, i in self.edges:
            pj, pi = self._pos[j], self._pos[i]
            if keep[pj] and keep[pi]:
                g.add_edge(pj, pi)
        return g

    def in_neighbours_csr(self) -> tuple[np.ndarray, np.ndarray]:
        """In-neighbours of every position as CSR: ``idx[ptr[i]:ptr[i+1]]``, ascending."""
        lists: list[list[int]] = [[] for _ in self.ids]
        for j, i in self.edges:
            lists[self._pos[i]].append(self._pos[j])
        ptr = np.zeros(self.size + 1, dtype=np.int64)
        ptr[1:] = np.cumsum([len(set(x)) for x in lists])
        idx = np.array([p for x in lists for p in sorted(set(x))], dtype=np.int64)
        return ptr, idx

    def in_neighbour_ids(self, robot_id: int) -> tuple[int, ...]:
        """In-neighbour IDs of one robot, in roster order."""
        p = self._pos[robot_id]
        ptr, idx = self.in_neighbours_csr()
        return tuple(self.ids[q] for q in idx[ptr[p]:ptr[p + 1]])

    def laplacian(self, live: np.ndarray | None = None) -> np.ndarray:
        """Laplacian (m_live, m_live) of the live subgraph: L[i,i] = d_i, L[i,j] = -1, j in N_i."""
        keep = np.ones(self.size, bool) if live is None else np.asarray(live, bool)
        pos = np.flatnonzero(keep)
        sub = {int(p): q for q, p in enumerate(pos)}
        lap = np.zeros((len(pos), len(pos)))
        for j, i in set(self.edges):
            pj, pi = self._pos[j], self._pos[i]
            if pj in sub and pi in sub:
                lap[sub[pi], sub[pj]] -= 1.0
                lap[sub[pi], sub[pi]] += 1.0
        return lap

    def in_degrees(self, live: np.ndarray | None = None) -> np.ndarray:
        return np.diag(self.laplacian(live)).copy()

    def edge_positions(self) -> tuple[np.ndarray, np.ndarray]:
        """The edges by roster position: ``src -> dst`` (E,) each (``dst`` hears ``src``)."""
        pos = self._pos
        src = np.array([pos[j] for j, _ in self.edges], dtype=np.int64)
        dst = np.array([pos[i] for _, i in self.edges], dtype=np.int64)
        return src, dst

    def is_strongly_connected(self, live: np.ndarray | None = None) -> bool:
        """True if the robots at the ``live`` positions (all if None) are strongly connected
        (:mod:`~swarmftc.connectivity`, ``O(m + E)``)."""
        return strongly_connected(self.size, *self.edge_positions(), live)

    def unreachable_pairs(self, live: np.ndarray | None = None) -> list[tuple[int, int]]:
        """(from_id, to_id) pairs with no directed path, at most a few, for error messages."""
        import networkx as nx

        g = self.digraph(live)
        out: list[tuple[int, int]] = []
        for src in g.nodes:
            reach = nx.descendants(g, src) | {src}
            for dst in g.nodes:
                if dst not in reach:
                    out.append((self.ids[src], self.ids[dst]))
                    if len(out) >= 3:
                        return out
        return out

    def splitting_exclusions(self) -> tuple[int, ...]:
        """IDs whose exclusion leaves the others not strongly connected, ``O(m (m + E))``."""
        return tuple(self.ids[p] for p in splitting_positions(self.size, *self.edge_positions()))
