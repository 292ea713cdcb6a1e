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
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from hsslam.gvg.graph import GVG
from hsslam.records import Arrival  # re-exported: the SLAM makes it, this module scores it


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
    """The figures of one run; ``outcomes`` holds each arrival's verdict and
    ``correspondence`` the map node -> true GVG node of :func:`classify_associations`."""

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
    map_edges: list[tuple[int, int]], corr: dict[int, int], gvg: GVG, all_closed: bool
) -> bool:
    """Whether the topological map equals the GVG under ``corr`` (map node -> GVG node): a
    bijection onto all GVG nodes, the same multiset of edges (loops and parallel edges
    included), and no node left open."""
    if not all_closed or len(corr) != len(gvg) or set(corr.values()) != set(gvg.node_ids):
        return False
    mapped = Counter(tuple(sorted((corr[a], corr[b]))) for a, b in map_edges)
    truth = Counter(tuple(sorted((e.u, e.v))) for e in gvg.edges)
    return mapped == truth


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
) -> RunMetrics:
    """All association and map metrics of a run (see the module docstring)."""
    counts, verdicts, corr = classify_associations(arrivals, true_nodes, start_true_node)
    success = counts.correct / counts.total if counts.total else 1.0
    correct_map = map_equals_gvg(map_edges, corr, gvg, all_closed)
    first = first_error(verdicts)
    clean = counts.correct if first is None else first
    visits = [0, *(a.map_node for a in arrivals)]
    return RunMetrics(
        counts,
        success,
        correct_map,
        node_ate(visits, [start_true_node, *true_nodes], estimates, gvg),
        list(true_nodes),
        verdicts,
        first,
        min(1.0, clean / len(gvg.edges)) if gvg.edges else 1.0,
        dict(corr),
        map_node_ate(estimates, corr, gvg),
    )


def node_ate(
    map_nodes: list[int], true_nodes: list[int], estimates: dict[int, np.ndarray], gvg: GVG
) -> float:
    """``node_ate_m`` (see the module docstring): the aligned RMSE (metres) over the robot's
    poses at nodes, ``map_nodes[i]`` (the map node of pose ``i``) against ``true_nodes[i]``
    (its GVG node); a pose whose map node has no estimate is left out."""
    pairs = [(m, t) for m, t in zip(map_nodes, true_nodes, strict=True) if m in estimates]
    est = np.array([estimates[m][:2] for m, _ in pairs]).reshape(-1, 2)
    tru = np.array([gvg.node(t).xy for _, t in pairs]).reshape(-1, 2)
    return se2_alignment_rmse(est, tru)


def map_node_ate(estimates: dict[int, np.ndarray], corr: dict[int, int], gvg: GVG) -> float:
    """``map_node_ate_m`` (see the module docstring): the aligned RMSE (metres) over the
    map nodes with a true node in ``corr``, each once."""
    ids = [m for m in sorted(estimates) if m in corr]
    est = np.array([estimates[m][:2] for m in ids]).reshape(-1, 2)
    tru = np.array([gvg.node(corr[m]).xy for m in ids]).reshape(-1, 2)
    return se2_alignment_rmse(est, tru)
