"""GVG JSON files: :func:`save_gvg_json` and :func:`load_gvg_json`.

Schema (world metres and radians)::

    {"schema": "hsslam.gvg/1", "tangent_scale": 1.5,
     "nodes": [{"id", "x", "y", "type", "degree", "clearance", "edge_angles"}],
     "edges": [{"u", "v", "key", "length", "polyline", "clearance"}]}

``type`` is ``"meet"`` or ``"boundary"``; ``edge_angles`` are the world-frame directions of
the node's edges, counter-clockwise (its slot order). ``polyline`` is ``[[x, y], ...]`` from
node ``u`` to node ``v``; ``clearance`` its per-point clearance (metres). ``key``, the edge
``clearance`` and ``tangent_scale`` go beyond the project's published schema and make the
round trip lossless; a file without them loads too (key by order, clearance zero, default
tangent scale). ``degree``, ``length`` and ``edge_angles`` are derived from the polylines:
on load ``degree`` and ``length`` are checked against them, and ``edge_angles`` are measured
again (the stored ones serve readers of the file that do not measure).

The file is also networkx node-link data: ``directed`` (false), ``multigraph`` (true),
``graph`` (``schema`` and ``tangent_scale`` again) and each edge's ``source`` and ``target``
(= ``u`` and ``v``) are written for it, so ``networkx.node_link_graph(json.load(f))`` gives a
``MultiGraph`` with the nodes' fields and the edges' ``key``, ``length``, ``polyline`` and
``clearance`` as attributes (networkx >= 3.6; pass ``edges="edges"`` to 3.4 and 3.5 and
``link="edges"`` before). The reader takes ``source``/``target`` for an edge without
``u``/``v``, and refuses a file that says it is directed or not a multigraph, or an edge
whose ``source``/``target`` differ from its ``u``/``v``.

Floats are written with Python's shortest round-tripping repr, so save then load returns
equal arrays bit for bit.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import networkx as nx
import numpy as np

from hsslam.errors import GVGError
from hsslam.gvg.graph import GVG, NodeType

SCHEMA = "hsslam.gvg/1"
_DEFAULT_TANGENT_SCALE = 1.5


def gvg_to_dict(gvg: GVG) -> dict[str, Any]:
    """The JSON-ready mapping of ``gvg`` (see the module docstring)."""
    nodes = []
    for i in gvg.node_ids:
        n = gvg.node(i)
        nodes.append(
            {
                "id": int(n.id),
                "x": float(n.xy[0]),
                "y": float(n.xy[1]),
                "type": n.type.value,
                "degree": n.degree,
                "clearance": float(n.clearance),
                "edge_angles": [float(a) for a in n.edge_angles],
            }
        )
    edges = []
    for e in sorted(gvg.edges, key=lambda e: (e.u, e.v, e.key)):
        edges.append(
            {
                "u": int(e.u),
                "v": int(e.v),
                "source": int(e.u),
                "target": int(e.v),
                "key": int(e.key),
                "length": float(e.length),
                "polyline": e.polyline.tolist(),
                "clearance": e.clearance.tolist(),
            }
        )
    tangent_scale = float(getattr(gvg, "tangent_scale", _DEFAULT_TANGENT_SCALE))
    return {
        "schema": SCHEMA,
        "tangent_scale": tangent_scale,
        "directed": False,
        "multigraph": True,
        "graph": {"schema": SCHEMA, "tangent_scale": tangent_scale},
        "nodes": nodes,
        "edges": edges,
    }


def save_gvg_json(gvg: GVG, path: str | Path) -> Path:
    """Write ``gvg`` to ``path`` as JSON (folders are created); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(gvg_to_dict(gvg), separators=(",", ":")) + "\n")
    return path


def load_gvg_json(path: str | Path) -> GVG:
    """Read a GVG written by :func:`save_gvg_json` (or any file of the published schema).

    Raises
    ------
    GVGError
        Naming the file and the field (``nodes[3].x``) of the first malformed value.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise GVGError(f"{path}: GVG file not found") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise GVGError(f"{path}: not valid JSON ({exc})") from None
    return gvg_from_dict(data, str(path))


def _add_node(graph: nx.MultiGraph, node: Any, where: str, source: str) -> None:
    """Add the node of JSON object ``node`` (at ``where`` in ``source``) to ``graph``."""
    _mapping(node, where, source)
    nid = _integer(_get(node, "id", where, source), f"{where}.id", source)
    if nid in graph:
        raise GVGError(f"{source}: field '{where}.id' repeats node id {nid}")
    kind = _get(node, "type", where, source)
    if kind not in (t.value for t in NodeType):
        raise GVGError(f"{source}: field '{where}.type' must be 'meet' or 'boundary', got {kind!r}")
    clearance = _number(_get(node, "clearance", where, source), f"{where}.clearance", source)
    xy = np.array(
        [
            _number(_get(node, "x", where, source), f"{where}.x", source),
            _number(_get(node, "y", where, source), f"{where}.y", source),
        ]
    )
    graph.add_node(nid, xy=xy, type=NodeType(kind), clearance=clearance)


def _add_edge(
    graph: nx.MultiGraph, edge: Any, where: str, source: str
) -> tuple[tuple[int, int, int], float | None]:
    """Add the edge of JSON object ``edge`` (at ``where`` in ``source``) to ``graph``; return
    its ``(u, v, key)`` and its stated length (metres; ``None`` if the file gives none)."""
    _mapping(edge, where, source)
    u = _end(edge, "u", "source", where, source)
    v = _end(edge, "v", "target", where, source)
    for name, nid in (("u", u), ("v", v)):
        if nid not in graph:
            raise GVGError(f"{source}: field '{where}.{name}' names unknown node {nid}")
    poly = _points(_get(edge, "polyline", where, source), f"{where}.polyline", source)
    if "clearance" in edge:
        clear = _floats(edge["clearance"], f"{where}.clearance", source)
        if len(clear) != len(poly):
            raise GVGError(
                f"{source}: field '{where}.clearance' has {len(clear)} values for "
                f"{len(poly)} polyline points"
            )
    else:
        clear = np.zeros(len(poly))
    if "key" in edge:
        key = _integer(edge["key"], f"{where}.key", source)
        if graph.has_edge(u, v, key):
            raise GVGError(f"{source}: field '{where}.key' repeats edge ({u}, {v}, {key})")
    else:
        key = graph.new_edge_key(u, v)
    graph.add_edge(u, v, key=key, polyline=poly, clearance=clear, start=u)
    length = _number(edge["length"], f"{where}.length", source) if "length" in edge else None
    return (u, v, key), length


def _end(edge: dict[str, Any], name: str, link: str, where: str, source: str) -> int:
    """An edge's end node: ``u``/``v``, or the node-link ``source``/``target`` alone; both
    present must agree."""
    if name not in edge and link in edge:
        return _integer(edge[link], f"{where}.{link}", source)
    nid = _integer(_get(edge, name, where, source), f"{where}.{name}", source)
    if link in edge and edge[link] != nid:
        raise GVGError(
            f"{source}: field '{where}.{link}' is {edge[link]!r} but '{where}.{name}' is {nid}"
        )
    return nid


def _check_node_link_flags(data: dict[str, Any], source: str) -> None:
    for name, want in (("directed", False), ("multigraph", True)):
        if name in data and data[name] is not want:
            raise GVGError(
                f"{source}: field '{name}' must be {str(want).lower()} (a GVG is an "
                f"undirected multigraph), got {data[name]!r}"
            )


def gvg_from_dict(data: Any, source: str = "gvg") -> GVG:
    """Build a :class:`GVG` from the mapping of :func:`gvg_to_dict`; ``source`` names the
    origin in error messages."""
    if not isinstance(data, dict):
        raise GVGError(f"{source}: expected a JSON object, got {type(data).__name__}")
    _check_node_link_flags(data, source)
    tangent_scale = _number(
        data.get("tangent_scale", _DEFAULT_TANGENT_SCALE), "tangent_scale", source
    )
    if tangent_scale <= 0:
        raise GVGError(f"{source}: field 'tangent_scale' must be > 0, got {tangent_scale!r}")
    graph = nx.MultiGraph()
    for k, node in enumerate(_list(data, "nodes", source)):
        _add_node(graph, node, f"nodes[{k}]", source)
    stated: dict[tuple[int, int, int], float] = {}
    for k, edge in enumerate(_list(data, "edges", source)):
        key, length = _add_edge(graph, edge, f"edges[{k}]", source)
        if length is not None:
            stated[key] = length
    gvg = GVG(graph, tangent_scale=tangent_scale)
    _check_derived(gvg, data["nodes"], stated, source)
    return gvg


def _check_derived(
    gvg: GVG, nodes: list[Any], stated: dict[tuple[int, int, int], float], source: str
) -> None:
    for key, length in stated.items():
        got = gvg.edge(key).length
        if not math.isclose(got, length, rel_tol=1e-6, abs_tol=1e-6):
            raise GVGError(
                f"{source}: edge {key} field 'length' is {length!r} but its polyline is {got!r} m"
            )
    for k, node in enumerate(nodes):
        n = gvg.node(int(node["id"]))
        if "degree" in node:
            degree = _integer(node["degree"], f"nodes[{k}].degree", source)
            if degree != n.degree:
                raise GVGError(
                    f"{source}: field 'nodes[{k}].degree' is {degree} but node {n.id} has "
                    f"{n.degree} edge ends"
                )


def _get(obj: dict[str, Any], key: str, where: str, source: str) -> Any:
    if key not in obj:
        raise GVGError(f"{source}: missing field '{where}.{key}'")
    return obj[key]


def _mapping(obj: Any, where: str, source: str) -> None:
    if not isinstance(obj, dict):
        raise GVGError(f"{source}: field '{where}' must be an object, got {type(obj).__name__}")


def _list(data: dict[str, Any], key: str, source: str) -> list[Any]:
    if key not in data:
        raise GVGError(f"{source}: missing field '{key}'")
    value = data[key]
    if not isinstance(value, list):
        raise GVGError(f"{source}: field '{key}' must be a list, got {type(value).__name__}")
    return value


def _number(value: Any, where: str, source: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise GVGError(f"{source}: field '{where}' must be a finite number, got {value!r}")
    return float(value)


def _integer(value: Any, where: str, source: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise GVGError(f"{source}: field '{where}' must be an integer, got {value!r}")
    return int(value)


def _floats(value: Any, where: str, source: str) -> np.ndarray:
    if not isinstance(value, list):
        raise GVGError(f"{source}: field '{where}' must be a list of numbers, got {value!r:.60}")
    return np.array([_number(v, f"{where}[{i}]", source) for i, v in enumerate(value)])


def _points(value: Any, where: str, source: str) -> np.ndarray:
    if not isinstance(value, list) or len(value) < 2:
        raise GVGError(f"{source}: field '{where}' must be a list of at least 2 [x, y] points")
    out = np.empty((len(value), 2))
    for i, p in enumerate(value):
        if not isinstance(p, list) or len(p) != 2:
            raise GVGError(f"{source}: field '{where}[{i}]' must be [x, y], got {p!r:.60}")
        out[i] = [
            _number(p[0], f"{where}[{i}][0]", source),
            _number(p[1], f"{where}[{i}][1]", source),
        ]
    return out
