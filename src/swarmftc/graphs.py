"""Communication graph generators: a scenario's ``[graph]`` table -> directed edges by ID.

Edges are ``(j, i)``: robot ``i`` receives from robot ``j``. Kinds (``kind`` defaults to
``"edges"``):

- ``edges``: the listed ``edges``.
- ``ring``: ``ids[p] -> ids[p+1]`` around the roster (strongly connected; no exclusion
  survives).
- ``ring_chords``: the ring plus ``ids[p] -> ids[p+c]`` for each skip ``c`` in ``chords``
  (default ``[2]``: any single exclusion keeps it strongly connected, from 4 robots on).
- ``complete``: every ordered pair.
- ``random``: seeded; a random directed ring (so it is strongly connected) plus random
  edges up to ``mean_in_degree * m`` edges in all; with ``survivable = true`` an edge is
  added only where an exclusion splits the rest (:func:`_make_survivable`), until every
  single exclusion keeps it strongly connected.
- ``file``: an edge list, one ``j i`` (or ``j,i``) per line, ``#`` comments; ``path`` is
  relative to the scenario file.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from .connectivity import splitting_positions
from .errors import ScenarioError

if TYPE_CHECKING:
    import networkx as nx


def generate_edges(spec, ids: Sequence[int], source: str) -> tuple[tuple[int, int], ...]:
    """Edges (j, i) of a graph spec for the roster ``ids``."""
    ids = list(ids)
    m = len(ids)
    kind = spec.kind
    if kind == "edges":
        edges = [(int(j), int(i)) for j, i in spec.edges]
    elif kind == "ring":
        edges = [(ids[p], ids[(p + 1) % m]) for p in range(m)]
    elif kind == "ring_chords":
        skips = sorted({1, *spec.chords})
        edges = [(ids[p], ids[(p + c) % m]) for c in skips for p in range(m)
                 if ids[p] != ids[(p + c) % m]]
    elif kind == "complete":
        edges = [(j, i) for j in ids for i in ids if j != i]
    elif kind == "random":
        edges = _random(spec, ids)
    elif kind == "file":
        edges = _from_file(spec, source)
    else:  # pragma: no cover - the schema admits no other kind
        raise ValueError(kind)
    return tuple(dict.fromkeys(edges))


def _random(spec, ids: list[int]) -> list[tuple[int, int]]:
    m = len(ids)
    rng = np.random.default_rng(spec.seed)
    order = [ids[p] for p in rng.permutation(m)]
    edges = {(order[p], order[(p + 1) % m]) for p in range(m)}
    target = min(round(spec.mean_in_degree * m), m * (m - 1))
    while len(edges) < target:   # random pairs not yet linked, without listing all m^2
        j, i = (ids[int(q)] for q in rng.integers(m, size=2))
        if j != i:
            edges.add((j, i))
    if spec.survivable:
        _make_survivable(edges, ids, rng)
    return sorted(edges)


def _make_survivable(edges: set[tuple[int, int]], ids: list[int],
                     rng: np.random.Generator) -> None:
    """Add edges (in place) only where an exclusion splits the team: for each robot whose
    exclusion leaves the others in several strong components, a random edge from a sink
    component to a source one of the rest, until none splits. ``O(m (m + E))`` per scan;
    a few scans and about as many edges as robots with a single in- or out-link."""
    m = len(ids)
    if m < 3:
        return
    pos = {rid: p for p, rid in enumerate(ids)}

    def arrays():
        src = np.array([pos[j] for j, _ in edges], dtype=np.int64)
        dst = np.array([pos[i] for _, i in edges], dtype=np.int64)
        return src, dst

    while True:
        bad = splitting_positions(m, *arrays())
        if not bad:
            return
        for p in bad:
            while True:
                src, dst = arrays()
                live = np.ones(m, bool)
                live[p] = False
                keep = live[src] & live[dst]
                g = coo_matrix((np.ones(int(keep.sum())), (src[keep], dst[keep])), shape=(m, m))
                count, label = connected_components(g, directed=True, connection="strong")
                label = np.where(live, label, -1)
                if len(np.unique(label[live])) == 1:
                    break
                cross = keep & (label[src] != label[dst])
                has_in = np.zeros(count, bool)
                has_out = np.zeros(count, bool)
                has_in[label[dst[cross]]] = True
                has_out[label[src[cross]]] = True
                comps = np.unique(label[live])
                sinks = [c for c in comps if not has_out[c]]
                sources = [c for c in comps if not has_in[c] and c != sinks[0]]
                into = sources[0] if sources else next(c for c in comps if c != sinks[0])
                j = int(rng.choice(np.flatnonzero(label == sinks[0])))
                i = int(rng.choice(np.flatnonzero(label == into)))
                edges.add((ids[j], ids[i]))


def _from_file(spec, source: str) -> list[tuple[int, int]]:
    base = Path(source).parent if source not in ("<dict>", "<call>") else Path.cwd()
    path = (base / spec.path).resolve()
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(source, "graph.path", spec.path, "a readable edge-list file "
                            "(relative to the scenario file)", str(exc)) from None
    edges = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].replace(",", " ").split()
        if not line:
            continue
        if len(line) != 2 or not all(tok.lstrip("-").isdigit() for tok in line):
            raise ScenarioError(f"{path}:{lineno}", "graph.path", raw.strip(),
                                "one edge 'j i' (two robot IDs) per line")
        edges.append((int(line[0]), int(line[1])))
    if not edges:
        raise ScenarioError(source, "graph.path", spec.path, "a file with at least one edge")
    return edges


def edges_of_digraph(graph: nx.DiGraph) -> list[list[int]]:
    """A networkx DiGraph (nodes are robot IDs, edge j->i: i hears j) as scenario edges."""
    return [[int(j), int(i)] for j, i in graph.edges]
