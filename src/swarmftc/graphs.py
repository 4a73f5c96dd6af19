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
  edges up to ``mean_in_degree * m`` edges in all; with ``survivable = true`` more random
  edges are added until every single exclusion keeps the rest strongly connected.
- ``file``: an edge list, one ``j i`` (or ``j,i``) per line, ``#`` comments; ``path`` is
  relative to the scenario file.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import networkx as nx
import numpy as np

from .errors import ScenarioError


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
    pool = [(j, i) for j in ids for i in ids if j != i and (j, i) not in edges]
    extra = [pool[q] for q in rng.permutation(len(pool))]
    while len(edges) < target and extra:
        edges.add(extra.pop())
    if spec.survivable:
        while extra and _splits(ids, edges):
            edges.add(extra.pop())
    return sorted(edges)


def _splits(ids: list[int], edges) -> bool:
    g = nx.DiGraph(list(edges))
    g.add_nodes_from(ids)
    for rid in ids:
        h = g.subgraph([r for r in ids if r != rid])
        if len(h) > 1 and not nx.is_strongly_connected(h):
            return True
    return False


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
