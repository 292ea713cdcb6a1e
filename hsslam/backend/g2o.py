"""Reading and writing 2D pose graphs in the g2o text format.

Only the SE(2) pose-graph subset is supported, in g2o's records and in the older TORO ones
that many public 2D datasets (Intel, Manhattan, the 10k graphs) still use::

    VERTEX_SE2 id x y theta
    EDGE_SE2 i j dx dy dtheta I11 I12 I13 I22 I23 I33
    VERTEX2 id x y theta
    EDGE2 i j dx dy dtheta I11 I12 I22 I33 I13 I23

Poses are in metres and radians; a vertex is a world pose, an edge the pose of ``j`` in the
frame of ``i`` with the six distinct entries of its 3x3 information matrix (inverse
covariance; index 1 is x, 2 y, 3 theta). The two edge records differ only in the order of
those entries: g2o's is the upper triangle row by row, TORO's puts the x-y block first, then
the heading, then the heading's cross terms (TORO's ``inf_xx inf_xy inf_yy inf_tt inf_xt
inf_yt``, as the TORO readers of gtsam's and g2o's examples read ``EDGE2``). The writer
writes g2o's records only. Blank lines and lines starting with ``#`` are skipped, ``FIX id``
lines (g2o's gauge fixing) are accepted and ignored, any other record type is an error:
silently dropping landmarks or 3D edges would give a different graph than the file
describes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hsslam.errors import BackendError

_VERTEX_FIELDS = ("id", "x", "y", "theta")
_VERTEX_TAGS = ("VERTEX_SE2", "VERTEX2")
#: Edge record -> the order of its information entries on the line.
_INFORMATION_ORDER = {
    "EDGE_SE2": ("I11", "I12", "I13", "I22", "I23", "I33"),
    "EDGE2": ("I11", "I12", "I22", "I33", "I13", "I23"),
}


@dataclass(frozen=True)
class G2oVertex:
    """A ``VERTEX_SE2`` line: node id and world pose (x, y in metres, theta in radians)."""

    node: int
    pose: tuple[float, float, float]


@dataclass(frozen=True)
class G2oEdge:
    """An ``EDGE_SE2`` line: pose of ``j`` in the frame of ``i`` and its 3x3 information."""

    i: int
    j: int
    delta: tuple[float, float, float]
    information: np.ndarray


@dataclass(frozen=True)
class G2oGraph:
    """The content of a g2o file, in file order."""

    vertices: tuple[G2oVertex, ...]
    edges: tuple[G2oEdge, ...]


def _where(path: Path, lineno: int) -> str:
    return f"{path}:{lineno}"


def _parse_fields(
    tokens: list[str], names: tuple[str, ...], path: Path, lineno: int, tag: str
) -> list[float]:
    if len(tokens) != len(names):
        raise BackendError(
            f"{_where(path, lineno)}: {tag} needs {len(names)} fields "
            f"({' '.join(names)}), got {len(tokens)}"
        )
    values = []
    for name, token in zip(names, tokens, strict=True):
        try:
            value = float(token)
        except ValueError:
            raise BackendError(
                f"{_where(path, lineno)}: {tag} field {name}: {token!r} is not a number"
            ) from None
        if not math.isfinite(value):
            raise BackendError(
                f"{_where(path, lineno)}: {tag} field {name}: {token!r} is not finite"
            )
        values.append(value)
    return values


def _parse_id(token: str, name: str, path: Path, lineno: int, tag: str) -> int:
    try:
        node = int(token)
    except ValueError:
        raise BackendError(
            f"{_where(path, lineno)}: {tag} field {name}: {token!r} is not an integer id"
        ) from None
    if node < 0:
        raise BackendError(f"{_where(path, lineno)}: {tag} field {name}: id {node} is negative")
    return node


def _edge_fields(tag: str) -> tuple[str, ...]:
    return ("i", "j", "dx", "dy", "dtheta", *_INFORMATION_ORDER[tag])


def _information(values: list[float], tag: str, path: Path, lineno: int) -> np.ndarray:
    """The 3x3 information matrix from the entries of an edge line in ``tag``'s order."""
    entry = dict(zip(_INFORMATION_ORDER[tag], values, strict=True))
    info = np.empty((3, 3))
    for r in range(3):
        for c in range(r, 3):
            info[r, c] = info[c, r] = entry[f"I{r + 1}{c + 1}"]
    try:
        np.linalg.cholesky(info)
    except np.linalg.LinAlgError:
        raise BackendError(
            f"{_where(path, lineno)}: {tag} fields I11..I33: information matrix "
            f"{info.tolist()} is not positive definite"
        ) from None
    return info


def read_g2o(path: str | Path) -> G2oGraph:
    """Parse a g2o SE(2) pose-graph file.

    Raises
    ------
    BackendError
        If the file cannot be read, or a line is malformed (the message names the file, the
        line number and the field), a vertex is defined twice, or an edge names a vertex
        that the file does not define.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise BackendError(f"{path}: cannot read g2o file ({exc})") from None
    vertices: dict[int, G2oVertex] = {}
    edges: list[tuple[int, str, G2oEdge]] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        tokens = line.split()
        if not tokens or tokens[0].startswith("#"):
            continue
        tag, rest = tokens[0], tokens[1:]
        if tag in _VERTEX_TAGS:
            _parse_fields(rest, _VERTEX_FIELDS, path, lineno, tag)  # checks count and numbers
            node = _parse_id(rest[0], "id", path, lineno, tag)
            if node in vertices:
                raise BackendError(f"{_where(path, lineno)}: {tag} id {node} defined twice")
            x, y, theta = (float(t) for t in rest[1:])
            vertices[node] = G2oVertex(node, (x, y, theta))
        elif tag in _INFORMATION_ORDER:
            edges.append((lineno, tag, _parse_edge(rest, tag, path, lineno)))
        elif tag == "FIX":
            continue
        else:
            raise BackendError(
                f"{_where(path, lineno)}: unsupported record type {tag!r} "
                "(only VERTEX_SE2, EDGE_SE2, VERTEX2, EDGE2 and FIX)"
            )
    for lineno, tag, edge in edges:
        for name, node in (("i", edge.i), ("j", edge.j)):
            if node not in vertices:
                raise BackendError(
                    f"{_where(path, lineno)}: {tag} field {name}: vertex {node} is not defined"
                )
    return G2oGraph(tuple(vertices.values()), tuple(edge for _, _, edge in edges))


def _parse_edge(tokens: list[str], tag: str, path: Path, lineno: int) -> G2oEdge:
    """One ``EDGE_SE2`` or ``EDGE2`` line's fields after the tag."""
    values = _parse_fields(tokens, _edge_fields(tag), path, lineno, tag)
    i = _parse_id(tokens[0], "i", path, lineno, tag)
    j = _parse_id(tokens[1], "j", path, lineno, tag)
    if i == j:
        raise BackendError(f"{_where(path, lineno)}: {tag} joins vertex {i} to itself")
    info = _information(values[5:], tag, path, lineno)
    return G2oEdge(i, j, (values[2], values[3], values[4]), info)


def _num(value: float) -> str:
    # repr of a Python float is the shortest string that reads back to the same double.
    return repr(float(value))


def write_g2o(path: str | Path, graph: G2oGraph) -> None:
    """Write ``graph`` as a g2o file: all vertices, then all edges, full double precision."""
    lines = []
    for v in graph.vertices:
        lines.append(" ".join(["VERTEX_SE2", str(v.node), *map(_num, v.pose)]))
    for e in graph.edges:
        info = e.information
        upper = (info[0, 0], info[0, 1], info[0, 2], info[1, 1], info[1, 2], info[2, 2])
        lines.append(" ".join(["EDGE_SE2", str(e.i), str(e.j), *map(_num, (*e.delta, *upper))]))
    path = Path(path)
    try:
        path.write_text("".join(line + "\n" for line in lines), encoding="utf-8")
    except OSError as exc:
        raise BackendError(f"{path}: cannot write g2o file ({exc})") from None
