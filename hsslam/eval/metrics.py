"""Metrics of a SLAM run against ground truth.

Only this module (and the sweep code) reads ground truth. An *arrival* is what the SLAM did
when the robot reached a node; the ones through an unexplored edge are data associations:

- ``correct``: a match to the map node that is the true node, or a new node for a true node
  not mapped before;
- ``false_match``: a match to a map node that is another true node;
- ``missed_match``: a new node for a true node that was already mapped;
- ``ambiguous``: left undecided (several hypotheses passed and no deferred decision was taken).

A map node *is* the true node of the arrival that created it (or the start node for map node
0). ``success_rate`` is ``correct / associations``.

After the first wrong association a map is broken and later outcomes depend on how long the
harness lets a broken run go on, so two figures do not: ``first_error`` (the 0-based index,
among the associations, of the first one that is not correct; ``None`` if there is none) and
``clean_fraction``, the associations made correctly before it over the world's GVG edges (a
correct run makes one association per edge, so it reads "share of the mapping done before
the map broke"; 1.0 for a correct run).

Two position errors, both RMSEs after the best rigid (rotation + translation) fit of the
estimates onto the truth, in metres:

- ``node_ate_m``, the absolute trajectory error at the nodes: over every pose of the robot at
  a node (the start and each arrival, in order), the estimate of the map node the SLAM put it
  at against the true GVG node it was at. A node visited five times counts five times. This
  is what ``evo_ape tum trajectory_gt.tum trajectory.tum --align`` computes from a run's TUM
  files (the same poses, see :mod:`hsslam.pipeline`), and a false match counts at the place
  the robot truly was.
- ``map_node_ate_m``, the error of the map: over the map nodes, each once, its estimate
  against the true node of the arrival that created it (what ``node_ate_m`` meant before
  the TUM ground truth was written; the two differ by the weighting of revisits).

Under perception faults
-----------------------
With the faults of :mod:`hsslam.robot.faults` the robot can stop where the GVG has no node: a
**phantom** place (a spurious degree-2 node on an edge, or the dead end of a false branch it
drove), named by a negative id (:class:`hsslam.robot.records.Phantom`). Truth then names
*places*: a GVG node or a phantom. The rules, fault by fault:

- Associations are judged, as above, against the place where the robot really stopped.
- **Missed node**: an arrival after driving through meet node X is judged against the place
  where the robot stopped; X is no arrival (the SLAM was never told of it) and is judged only
  in the map. The longer edge stands for the true path through X.
- **Spurious node** (either kind): a phantom is a place of its own. The arrival that first
  reaches it is correct as a new node; later ones are correct as matches to that node. A
  phantom matched to a real node's map node (or a real place to a phantom's) is a false
  match, a second new node for a mapped phantom a missed match.
- **Degree error, stop jitter, clutter** change what the robot senses, not where it is:
  judged as without faults.
- **Known moves** are no associations, but under faults one can end elsewhere than the map
  says (a meet node driven through on the way, or one missed when the edge was first driven
  and seen now): ``known_wrong`` counts them (0 in a correct run without faults).

The map is right when every map node is closed and

1. the map nodes, each with the place of the arrival that created it, cover every GVG node
   exactly once and each phantom at most once;
2. each map edge stands for the path of the traversal that created it: its two ends' places
   and, between them, the meet nodes the robot drove through undetected on it. The multiset
   of these steps, after each mapped phantom is contracted (a spurious node's two edges
   joined into one, a dead end dropped with its edge), is the GVG's multiset of edges.

So a missed node must still be mapped (it is seen on other passes), and its longer edge must
not be doubled by edges to the node itself; a phantom may be mapped as its own node (or the
SLAM may remove it), never merged with a real node; a branch misread at a visit must end up
right in the map. Position errors compare a pose at a phantom with the phantom's position, and
a pose at a node with the meet point even when the robot stopped off it (the map node stands
for the meet point: its error includes the stop's).

A missed node the robot never stopped at cannot be mapped by any SLAM: it drove through it
each time (or once, and nothing the map held led back to it), and a branch that leaves only
from it (a dead end behind it) was never seen. So beside the strict rule, the map is **right
where observed** (``map_correct_observed``) when every map node is closed and

1. the map nodes cover every place the robot stopped at (every GVG node among them exactly
   once, each phantom at most once), and
2. the multiset of their edges' steps, phantoms contracted, is the GVG's multiset of the
   edges the robot drove (wholly or in part, through the nodes it passed or the spurious
   nodes it stopped at).

Without missed nodes the two rules agree (a closed map whose nodes are right has driven every
edge). ``unobserved_nodes`` counts the GVG nodes the robot never stopped at.
"""

from __future__ import annotations

import itertools
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from hsslam.gvg.graph import GVG
from hsslam.records import Arrival  # re-exported: the SLAM makes it, this module scores it
from hsslam.robot.records import Phantom

#: Arrival outcomes that link the departure node to the arrival's map node by a new edge.
_LINKING = ("new", "match", "ambiguous")


@dataclass(frozen=True)
class PlaceTruth:
    """Ground truth beyond the GVG's nodes (see "Under perception faults" above).

    Attributes
    ----------
    phantoms
        The phantom places reached, by (negative) id.
    passed
        Per arrival, the GVG meet nodes driven through undetected on its way (empty tuples,
        or no entries at all, without missed nodes).
    """

    phantoms: Mapping[int, Phantom] = field(default_factory=dict)
    passed: tuple[tuple[int, ...], ...] = ()

    def passed_of(self, i: int) -> tuple[int, ...]:
        """The meet nodes driven through on arrival ``i``'s way."""
        return self.passed[i] if i < len(self.passed) else ()


NO_PLACES = PlaceTruth()


def place_xy(place: int, gvg: GVG, phantoms: Mapping[int, Phantom]) -> np.ndarray:
    """World position (metres) of a place: a GVG node's meet point, or a phantom's."""
    if place >= 0:
        return gvg.node(place).xy
    return np.asarray(phantoms[place].xy, dtype=float)


@dataclass(frozen=True)
class AssociationCounts:
    """Counts of association outcomes."""

    correct: int = 0
    false_match: int = 0
    missed_match: int = 0
    ambiguous: int = 0

    @property
    def total(self) -> int:
        """All associations counted."""
        return self.correct + self.false_match + self.missed_match + self.ambiguous


@dataclass(frozen=True)
class RunMetrics:
    """The figures of one run; ``outcomes`` holds each arrival's verdict,
    ``correspondence`` the map node -> true place of :func:`classify_associations` and
    ``known_wrong`` the known moves that ended elsewhere than the map says."""

    associations: AssociationCounts
    success_rate: float
    map_correct: bool
    node_ate_m: float
    true_nodes_of_arrivals: list[int]
    outcomes: list[str]
    first_error: int | None = None
    clean_fraction: float = 1.0
    correspondence: dict[int, int] = field(default_factory=dict)
    map_node_ate_m: float = float("nan")
    known_wrong: int = 0
    map_correct_observed: bool = False
    unobserved_nodes: int = 0


def first_error(verdicts: list[str]) -> int | None:
    """Index among the associations (``known`` moves skipped) of the first verdict that is
    not ``correct``, or ``None``."""
    judged = [v for v in verdicts if v != "known"]
    return next((i for i, v in enumerate(judged) if v != "correct"), None)


def classify_associations(
    arrivals: list[Arrival], true_nodes: list[int], start_true_node: int
) -> tuple[AssociationCounts, list[str], dict[int, int]]:
    """Judge each association against the true node of its arrival.

    Parameters
    ----------
    arrivals
        The SLAM's arrivals in order (all of them; known moves are not counted).
    true_nodes
        The GVG node of each arrival (from the traversal truth).
    start_true_node
        The GVG node where the run starts (map node 0).

    Returns
    -------
    counts, per-arrival verdicts (``correct``, ``false_match``, ``missed_match``,
    ``ambiguous`` or ``known``), and the map node -> true node correspondence.
    """
    corr: dict[int, int] = {0: start_true_node}
    mapped_true: set[int] = {start_true_node}
    tally: Counter[str] = Counter()
    verdicts: list[str] = []
    for arrival, truth in zip(arrivals, true_nodes, strict=True):
        if not arrival.through_unexplored:
            corr.setdefault(arrival.map_node, truth)
            verdicts.append("known")
            continue
        if arrival.outcome == "ambiguous":
            verdict = "ambiguous"
            corr.setdefault(arrival.map_node, truth)
        elif arrival.map_node not in corr:
            # A node created by this arrival.
            verdict = "missed_match" if truth in mapped_true else "correct"
            corr[arrival.map_node] = truth
        else:
            verdict = "correct" if corr[arrival.map_node] == truth else "false_match"
        mapped_true.add(truth)
        tally[verdict] += 1
        verdicts.append(verdict)
    counts = AssociationCounts(
        tally["correct"], tally["false_match"], tally["missed_match"], tally["ambiguous"]
    )
    return counts, verdicts, corr


def map_equals_gvg(
    map_edges: list[tuple[int, int]],
    corr: dict[int, int],
    gvg: GVG,
    all_closed: bool,
    *,
    phantoms: Mapping[int, Phantom] | None = None,
    edge_passed: Sequence[tuple[int, ...]] | None = None,
) -> bool:
    """Whether the topological map equals the GVG under ``corr`` (map node -> place): the
    module docstring's rules. Without faults: a bijection onto all GVG nodes, the same
    multiset of edges (loops and parallel edges included), and no node left open.

    ``phantoms``: the phantom places (by id) that ``corr`` may name; ``edge_passed``: for
    each map edge ``(a, b)``, the meet nodes driven through undetected from ``a`` to ``b``
    on the traversal that created it (default: none)."""
    truth = Counter(_step(e.u, e.v) for e in gvg.edges)
    return _map_equals(map_edges, corr, all_closed, set(gvg.node_ids), truth, phantoms, edge_passed)


def map_equals_observed(
    map_edges: list[tuple[int, int]],
    corr: dict[int, int],
    gvg: GVG,
    all_closed: bool,
    paths: Sequence[Sequence[int]],
    *,
    phantoms: Mapping[int, Phantom] | None = None,
    edge_passed: Sequence[tuple[int, ...]] | None = None,
) -> bool:
    """Whether the topological map is right where the robot observed the world (the module
    docstring's second rule): ``paths`` are the true paths of its traversals, each the
    places from its start to its stop with the meet nodes driven through undetected between
    them; ``corr``, ``phantoms`` and ``edge_passed`` as for :func:`map_equals_gvg`."""
    stops = {p for path in paths for p in (path[0], path[-1]) if p >= 0}
    driven = driven_edges(paths, phantoms)
    truth = Counter(pair for e in gvg.edges if (pair := _step(e.u, e.v)) in driven)
    return _map_equals(map_edges, corr, all_closed, stops, truth, phantoms, edge_passed)


def _map_equals(
    map_edges: list[tuple[int, int]],
    corr: dict[int, int],
    all_closed: bool,
    places: set[int],
    truth: Counter[tuple[int, int]],
    phantoms: Mapping[int, Phantom] | None,
    edge_passed: Sequence[tuple[int, ...]] | None,
) -> bool:
    """The map rules' one comparison: every map node closed, the map nodes of GVG nodes a
    bijection onto ``places``, no phantom mapped twice, and the map edges' steps (expanded
    through ``edge_passed``, phantoms contracted) the multiset ``truth``."""
    if not all_closed:
        return False
    real = [p for p in corr.values() if p >= 0]
    fake = [p for p in corr.values() if p < 0]
    if len(set(real)) != len(real) or set(real) != places or len(set(fake)) != len(fake):
        return False
    phantoms = phantoms or {}
    steps = expand_map_edges(map_edges, corr, edge_passed)
    contracted = contract_phantoms(steps, {p: phantoms[p] for p in fake if p in phantoms})
    return contracted == truth


def driven_edges(
    paths: Sequence[Sequence[int]], phantoms: Mapping[int, Phantom] | None = None
) -> set[tuple[int, int]]:
    """The GVG node pairs ``(u, v)`` (sorted) whose edges the true ``paths`` drove, wholly or
    in part: each step between two GVG nodes, and for a step to a spurious node (a
    ``"pass"`` phantom) the edge it lies on; a false branch's dead end is no GVG edge."""
    phantoms = phantoms or {}
    out: set[tuple[int, int]] = set()
    for path in paths:
        for p, q in itertools.pairwise(path):
            for a in (p, q):
                if a < 0 and a in phantoms and phantoms[a].kind == "pass":
                    u, v = phantoms[a].anchor[:2]
                    out.add(_step(u, v))
            if p >= 0 and q >= 0:
                out.add(_step(p, q))
    return out


def expand_map_edges(
    map_edges: list[tuple[int, int]],
    corr: dict[int, int],
    edge_passed: Sequence[tuple[int, ...]] | None = None,
) -> Counter[tuple[int, int]]:
    """The multiset of place-to-place steps the map's edges stand for: each edge ``(a, b)``
    is the path ``corr[a]``, the nodes of ``edge_passed`` for it, ``corr[b]``."""
    steps: Counter[tuple[int, int]] = Counter()
    for k, (a, b) in enumerate(map_edges):
        inside = () if edge_passed is None else tuple(edge_passed[k])
        path = [corr[a], *inside, corr[b]]
        steps.update(_step(p, q) for p, q in itertools.pairwise(path))
    return steps


def _step(p: int, q: int) -> tuple[int, int]:
    """An undirected step between two places, as a sorted pair."""
    return (p, q) if p <= q else (q, p)


def contract_phantoms(
    steps: Counter[tuple[int, int]], phantoms: Mapping[int, Phantom]
) -> Counter[tuple[int, int]] | None:
    """``steps`` with each phantom contracted: a spurious node's two steps joined into one, a
    dead end's one step dropped; the latest phantom first (a false branch may leave an
    earlier one). A phantom with no step (its map node removed) is left alone. ``None``
    when a phantom has other steps than those (the map is wrong there)."""
    out = Counter(steps)
    for place in sorted(phantoms):  # ids fall as phantoms are made: the latest first
        ends = [q for pair, n in out.items() for _ in range(n) for q in pair if place in pair]
        others = [q for q in ends if q != place]
        if not ends:
            continue
        if len(ends) != 2 * len(others):  # a step from the phantom to itself
            return None
        want = 2 if phantoms[place].kind == "pass" else 1
        if len(others) != want:
            return None
        for q in others:
            pair = _step(place, q)
            out[pair] -= 1
            if not out[pair]:
                del out[pair]
        if want == 2:
            out[_step(others[0], others[1])] += 1
    return out


def map_edge_passed(
    map_edges: list[tuple[int, int]],
    arrivals: list[Arrival],
    places: PlaceTruth,
) -> list[tuple[int, ...]]:
    """For each map edge ``(a, b)``, the meet nodes driven through undetected (from ``a`` to
    ``b``) on the traversal that created it: the exploring arrivals that linked its two
    nodes, in order (a map edge no arrival made, e.g. a robust closure, has none)."""
    made: dict[tuple[int, int], list[tuple[int, ...]]] = {}
    here = 0
    for i, arrival in enumerate(arrivals):
        if arrival.through_unexplored and arrival.outcome in _LINKING:
            made.setdefault((here, arrival.map_node), []).append(places.passed_of(i))
        here = arrival.map_node
    out: list[tuple[int, ...]] = []
    for a, b in map_edges:
        if made.get((a, b)):
            out.append(made[(a, b)].pop(0))
        elif made.get((b, a)):
            out.append(tuple(reversed(made[(b, a)].pop(0))))
        else:
            out.append(())
    return out


def wrong_known_moves(arrivals: list[Arrival], true_nodes: list[int], corr: dict[int, int]) -> int:
    """Known moves that ended at another place than their map node's (see the module
    docstring)."""
    return sum(
        1
        for a, t in zip(arrivals, true_nodes, strict=True)
        if not a.through_unexplored and corr.get(a.map_node, t) != t
    )


def se2_alignment(estimated: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The best rigid motion of 2-D points ``estimated`` onto ``truth`` (Umeyama without
    scale, a proper rotation): ``(rot, shift)`` with ``truth ~ estimated @ rot.T + shift``
    (metres). Fewer than one point gives the identity."""
    estimated = np.asarray(estimated, dtype=float).reshape(-1, 2)
    truth = np.asarray(truth, dtype=float).reshape(-1, 2)
    if len(estimated) == 0:
        return np.eye(2), np.zeros(2)
    mu_e, mu_t = estimated.mean(axis=0), truth.mean(axis=0)
    u, _, vt = np.linalg.svd((estimated - mu_e).T @ (truth - mu_t))
    d = np.sign(np.linalg.det(u @ vt)) or 1.0
    rot = (u @ np.diag([1.0, d]) @ vt).T
    return rot, mu_t - rot @ mu_e


def se2_alignment_rmse(estimated: np.ndarray, truth: np.ndarray) -> float:
    """RMSE (metres) of 2-D points after the best rigid (rotation + translation) alignment of
    ``estimated`` onto ``truth`` (:func:`se2_alignment`)."""
    estimated = np.asarray(estimated, dtype=float)
    truth = np.asarray(truth, dtype=float)
    if len(estimated) == 0:
        return float("nan")
    rot, _ = se2_alignment(estimated, truth)
    aligned = (estimated - estimated.mean(axis=0)) @ rot.T + truth.mean(axis=0)
    return float(np.sqrt(np.mean(np.sum((aligned - truth) ** 2, axis=1))))


def evaluate_run(
    arrivals: list[Arrival],
    true_nodes: list[int],
    start_true_node: int,
    map_edges: list[tuple[int, int]],
    all_closed: bool,
    estimates: dict[int, np.ndarray],
    gvg: GVG,
    places: PlaceTruth = NO_PLACES,
) -> RunMetrics:
    """All association and map metrics of a run (see the module docstring); ``true_nodes``
    are places (GVG nodes, or the phantoms of ``places``)."""
    counts, verdicts, corr = classify_associations(arrivals, true_nodes, start_true_node)
    success = counts.correct / counts.total if counts.total else 1.0
    edge_passed = map_edge_passed(map_edges, arrivals, places) if places.passed else None
    correct_map = map_equals_gvg(
        map_edges, corr, gvg, all_closed, phantoms=places.phantoms, edge_passed=edge_passed
    )
    first = first_error(verdicts)
    clean = counts.correct if first is None else first
    visits = [0, *(a.map_node for a in arrivals)]
    where = [start_true_node, *true_nodes]
    paths = [(where[i], *places.passed_of(i), where[i + 1]) for i in range(len(true_nodes))] or [
        (start_true_node,)
    ]
    observed = map_equals_observed(
        map_edges,
        corr,
        gvg,
        all_closed,
        paths,
        phantoms=places.phantoms,
        edge_passed=edge_passed,
    )
    stopped = {p for p in where if p >= 0}
    return RunMetrics(
        counts,
        success,
        correct_map,
        node_ate(visits, where, estimates, gvg, places.phantoms),
        list(true_nodes),
        verdicts,
        first,
        min(1.0, clean / len(gvg.edges)) if gvg.edges else 1.0,
        dict(corr),
        map_node_ate(estimates, corr, gvg, places.phantoms),
        wrong_known_moves(arrivals, list(true_nodes), corr),
        observed,
        sum(n not in stopped for n in gvg.node_ids),
    )


def node_ate(
    map_nodes: list[int],
    true_nodes: list[int],
    estimates: dict[int, np.ndarray],
    gvg: GVG,
    phantoms: Mapping[int, Phantom] | None = None,
) -> float:
    """``node_ate_m`` (see the module docstring): the aligned RMSE (metres) over the robot's
    poses at nodes, ``map_nodes[i]`` (the map node of pose ``i``) against ``true_nodes[i]``
    (its place: a GVG node, or one of ``phantoms``); a pose whose map node has no estimate
    is left out."""
    phantoms = phantoms or {}
    pairs = [(m, t) for m, t in zip(map_nodes, true_nodes, strict=True) if m in estimates]
    est = np.array([estimates[m][:2] for m, _ in pairs]).reshape(-1, 2)
    tru = np.array([place_xy(t, gvg, phantoms) for _, t in pairs]).reshape(-1, 2)
    return se2_alignment_rmse(est, tru)


def map_node_ate(
    estimates: dict[int, np.ndarray],
    corr: dict[int, int],
    gvg: GVG,
    phantoms: Mapping[int, Phantom] | None = None,
) -> float:
    """``map_node_ate_m`` (see the module docstring): the aligned RMSE (metres) over the
    map nodes with a true place in ``corr``, each once."""
    phantoms = phantoms or {}
    ids = [m for m in sorted(estimates) if m in corr]
    est = np.array([estimates[m][:2] for m in ids]).reshape(-1, 2)
    tru = np.array([place_xy(corr[m], gvg, phantoms) for m in ids]).reshape(-1, 2)
    return se2_alignment_rmse(est, tru)
