"""MLDA: the multi-layered data association of an arrival through an unexplored edge.

Layers, in order (the paper's section V): for every candidate (open node with an unexplored
slot), the deterministic test gives zero or more alignments (hypotheses); each hypothesis is
kept when its odometry p-value exceeds ``gamma_o`` and then when its scan p-value exceeds
``gamma_s``. The scan test runs only on hypotheses that passed the odometry test (it is the
more expensive one, and the less discriminative in a hyper-symmetric world). No hypothesis
left: a new node; one: a match (loop closure); more: ambiguous.

Counting. A hypothesis is a (node, alignment) pair. Two alignments of one node (a symmetric
crossing seen with headings 90 degrees apart) are two hypotheses, because they map the slots
differently and a wrong slot map corrupts the map as surely as a wrong node: both passing is
ambiguous, not a match.

Thresholds. A true closure is rejected by the odometry layer with probability ``gamma_o``
(if the covariances are right), which creates a duplicate node and breaks the map; a wrong
candidate is accepted when it falls inside the gate ``d2 < chi2.isf(gamma_o, 3)``. At the
paper's scale (about 240 closures per run) ``gamma_o = 0.01`` would miss about 2.4 closures per
run, while going from 0.01 to 1e-6 only widens the gate from 3.4 to 5.5 sigma; at 20 % odometry
noise first-order covariances are also too small. The thresholds are the caller's, with no
default here: the SLAM passes ``SLAMConfig.association``'s, the one place they are set (a
default of 1e-4 here once stood beside the config's 1e-6). ``gamma_o = 1e-6`` there (see
:class:`hsslam.config.AssociationConfig` for why). Wrong candidates that then pass are reported
as ambiguous; the SLAM (:mod:`hsslam.slam`) keeps every interpretation that passed the scan
layer (``Decision.scanned``) as a map hypothesis of its own, or, with multi-hypothesis
association off, takes the likeliest when it is ``defer_ratio`` times likelier than the
runner-up. The scan layer mainly removes geometrically different nodes, and its model (a fitted
offset, 5 % trimming) is rougher than the odometry's, so the config's ``gamma_s`` is 1e-3.

The function is pure: it reads the candidates and calls ``odometry`` (which may read the
backend and cache what it read), and changes nothing else.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from hsslam.associate.deterministic import alignments_per_candidate, misread_alignments
from hsslam.associate.novelty import FAR_D2
from hsslam.associate.odometry import OdometryTest
from hsslam.associate.records import AssociationError, Candidate, Decision, Hypothesis
from hsslam.associate.scan import SCAN_SIGMA_OFFSET, scan_probability
from hsslam.robot.records import Observation, Scan


def _probability(name: str, value: float) -> float:
    if not (math.isfinite(value) and 0.0 <= value < 1.0):
        raise AssociationError(f"{name}: must be a probability in [0, 1), got {value!r}")
    return float(value)


def _deterministic_layer(
    obs: Observation, cands: list[Candidate], angle_tol: float, misread: bool = False
) -> list[Hypothesis]:
    """Every (candidate, alignment) the deterministic test keeps, odometry fields NaN; with
    ``misread``, then those that misread one branch
    (:func:`~hsslam.associate.deterministic.misread_alignments`)."""
    if not cands:
        return []
    # All candidates' cyclic shifts in one numpy evaluation (same alignments, same order, as
    # deterministic_alignments per candidate).
    per_candidate = alignments_per_candidate(
        obs, [(c.signature, c.entry_slots) for c in cands], angle_tol
    )
    out = [
        Hypothesis(cand.node, alignment, math.nan, math.nan)
        for cand, alignments in zip(cands, per_candidate, strict=True)
        for alignment in alignments
    ]
    if misread:
        out += [
            Hypothesis(cand.node, alignment, math.nan, math.nan)
            for cand in cands
            if cand.signature.degree != obs.degree  # (the same degree: the exact test's)
            for alignment in misread_alignments(
                obs, cand.signature, angle_tol, cand.entry_slots, both=True, new_entry=True
            )
        ]
    return out


def _odometry_layer(
    det: list[Hypothesis], cands: list[Candidate], odometry: OdometryTest, gamma_o: float
) -> tuple[
    list[tuple[Hypothesis, Candidate]], list[tuple[Hypothesis, Candidate]], list[Hypothesis]
]:
    """Odometry-test every hypothesis of ``det``: those with ``p > gamma_o`` (in order),
    the certainly different places (:func:`_certainly_other_places`, for the far scan
    tests), and all of them as tested."""
    # The test fetches what it needs for all hypotheses at once (GraphOdometryTest: one
    # joint-marginal query for every candidate node, see PoseGraph.joint_marginals).
    if det:
        odometry.prefetch(sorted({h.node for h in det}))
    odo: list[tuple[Hypothesis, Candidate]] = []
    far: list[tuple[Hypothesis, Candidate]] = []
    tested_all: list[Hypothesis] = []
    by_node = {c.node: c for c in cands}
    for hyp in det:
        d2, p, loglik = odometry(hyp.node, hyp.alignment)
        tested = Hypothesis(hyp.node, hyp.alignment, d2, p, math.nan, loglik)
        tested_all.append(tested)
        if p > gamma_o:
            odo.append((tested, by_node[hyp.node]))
        if not hyp.alignment.misread:  # (another degree: not what look-alikes are counted by)
            far.append((tested, by_node[hyp.node]))
    return odo, _certainly_other_places(far), tested_all


def _certainly_other_places(
    tested: list[tuple[Hypothesis, Candidate]],
) -> list[tuple[Hypothesis, Candidate]]:
    """Of every tested hypothesis, one per node whose *every* alignment the odometry puts
    beyond ``FAR_D2`` (its likeliest alignment), nearest first.

    A node with one alignment inside is not a certainly different place: its other
    alignments are the same place turned by the node's symmetry (a + crossing seen 90
    degrees off), whose scan test fails because of the turn, not because the place differs;
    counting them would make different places look rarer alike than they are (on a world of
    identical blocks the look-alike rate came out at 0.03)."""
    best: dict[int, tuple[Hypothesis, Candidate]] = {}
    near: set[int] = set()
    for hyp, cand in tested:
        if hyp.d2 <= FAR_D2:
            near.add(hyp.node)
        elif hyp.node not in best or hyp.d2 < best[hyp.node][0].d2:
            best[hyp.node] = (hyp, cand)
    out = [hc for node, hc in best.items() if node not in near]
    return sorted(out, key=lambda hc: hc[0].d2)


class ScanCache:
    """Scan-test p-values of one arrival's scan against stored scans, by heading: the map
    hypotheses alive at once test mostly the same nodes under the same alignments, and a
    scan test is MLDA's most expensive layer. Entries hold their scans, so an identity is
    never reused; a new arrival's scan clears the cache."""

    def __init__(self) -> None:
        self._scan: Scan | None = None
        self._p: dict[tuple[int, float], tuple[Scan, float]] = {}

    def get(self, scan: Scan, key: tuple[Scan, float]) -> float | None:
        if scan is not self._scan:
            return None
        hit = self._p.get((id(key[0]), key[1]))
        return hit[1] if hit is not None and hit[0] is key[0] else None

    def put(self, scan: Scan, key: tuple[Scan, float], p: float) -> None:
        if scan is not self._scan:
            self._scan, self._p = scan, {}
        self._p[(id(key[0]), key[1])] = (key[0], p)


def mlda(
    obs: Observation,
    candidates: Iterable[Candidate],
    odometry: OdometryTest,
    *,
    angle_tol: float,
    sigma_range: float,
    gamma_o: float,
    gamma_s: float,
    sigma_offset: float = SCAN_SIGMA_OFFSET,
    sigma_heading: float = 0.05,
    scan_outliers: float = 0.0,
    scan_visibility: bool = False,
    use_scan: bool = True,
    log_new_place: float | None = None,
    far_scan_tests: int = 0,
    scan_cache: ScanCache | None = None,
    misread: bool = False,
) -> Decision:
    """Associate an arrival observation with one of the candidate nodes, or with a new node.

    Parameters
    ----------
    obs
        The arrival observation (``arrival_index`` set).
    candidates
        Open map nodes with their signatures and unexplored slots.
    odometry
        The odometry test of this traversal (:class:`~hsslam.associate.odometry.
        OdometryTest`): ``odometry.prefetch(nodes)`` is called once with the sorted distinct
        nodes of the hypotheses that passed the deterministic layer, before any
        ``odometry(node, alignment) -> (d2, p_value, log_likelihood)``; e.g. a
        :class:`~hsslam.associate.odometry.GraphOdometryTest`, or a plain function in a
        :class:`~hsslam.associate.odometry.FunctionOdometryTest`.
    angle_tol
        Deterministic angle tolerance (radians), see
        :func:`~hsslam.associate.deterministic.angle_tolerance`.
    sigma_range
        Range noise of one beam (metres).
    gamma_o, gamma_s
        Odometry and scan p-value thresholds (a hypothesis passes when p > gamma).
    sigma_offset, sigma_heading
        Scan-test priors on the sensor offset (metres) and heading error (radians).
    scan_outliers
        Expected share of the scan test's residuals spoilt by clutter (see
        :func:`~hsslam.associate.scan.scan_test`).
    scan_visibility
        Leave out the arrival returns the stored sensor could not have seen (stops metres
        apart, :func:`~hsslam.associate.scan.scan_test`'s ``visibility``), and fit up to
        :data:`~hsslam.associate.scan.APART_ITERATIONS` rounds.
    use_scan
        Run the scan layer (off: every odometry survivor passes it, ``p_scan`` NaN).
    log_new_place
        ``log(lambda * f)`` of the new-place test (:mod:`hsslam.associate.novelty`): a
        hypothesis that passed the scan layer is kept only when its odometry log-likelihood
        exceeds it. ``None``: no such test.
    far_scan_tests
        Scan-test up to this many certainly different places (nodes whose every alignment
        the odometry puts beyond ``FAR_D2``; the nearest of them, each under its likeliest
        alignment) and report in ``Decision.far_scan`` whether each passed: evidence of how
        alike different places look. Only with ``use_scan``.
    misread
        Also offer the candidates under alignments that misread one branch (a degree one
        off, :func:`~hsslam.associate.deterministic.misread_alignments`); such a hypothesis
        is kept only when its scan passes (the place must look the same where its branches
        did not). The arrival may then enter through a branch the node has no slot for (a
        branch the node was made without); a candidate with no unexplored slot to offer
        (``entry_slots`` empty) is offered only so.

    Returns
    -------
    Decision
        ``passing`` is sorted by increasing ``d2`` (most likely first).
    """
    gamma_o = _probability("gamma_o", gamma_o)
    gamma_s = _probability("gamma_s", gamma_s)
    cands = list(candidates)
    nodes = [c.node for c in cands]
    if len(set(nodes)) != len(nodes):
        raise AssociationError(f"candidates: node ids must be distinct, got {nodes}")
    det = _deterministic_layer(obs, cands, angle_tol, misread)
    odo, far, tested_all = _odometry_layer(det, cands, odometry, gamma_o)

    def scan_p(hyp: Hypothesis, cand: Candidate) -> float:
        key = (cand.signature.scan, hyp.alignment.heading)
        if scan_cache is not None and (hit := scan_cache.get(obs.scan, key)) is not None:
            return hit
        p = scan_probability(
            obs.scan,
            hyp.alignment.heading,
            cand.signature.scan,
            sigma_range,
            sigma_offset=sigma_offset,
            sigma_heading=sigma_heading,
            outliers=scan_outliers,
            visibility=scan_visibility,
        )
        if scan_cache is not None:
            scan_cache.put(obs.scan, key, p)
        return p

    far_scan: list[bool] = []
    if use_scan and far_scan_tests > 0:
        far_scan = [scan_p(hyp, cand) > gamma_s for hyp, cand in far[:far_scan_tests]]
    alike = tuple(hyp for (hyp, _), p in zip(far, far_scan, strict=False) if p)
    passing: list[Hypothesis] = []
    missed: list[Hypothesis] = []
    for hyp, cand in odo:
        if not use_scan:
            passing.append(hyp)
            continue
        p_scan = scan_p(hyp, cand)
        if hyp.alignment.misread and not p_scan > gamma_s:
            continue
        scored = Hypothesis(
            hyp.node, hyp.alignment, hyp.d2, hyp.p_odometry, p_scan, hyp.log_likelihood
        )
        (passing if p_scan > gamma_s else missed).append(scored)
    after_scan = len(passing)
    scanned = tuple(sorted(passing, key=lambda h: h.d2))
    if log_new_place is not None:
        # A NaN log-likelihood (a test that does not give one) keeps the hypothesis.
        passing = [h for h in passing if not h.log_likelihood <= log_new_place]
    passing.sort(key=lambda h: h.d2)
    counts = {
        "candidates": len(cands),
        "deterministic": len(det),
        "odometry": len(odo),
        "scan": after_scan,
        "place": len(passing),
        "nodes": len({h.node for h in passing}),
    }
    kind = "new" if not passing else "match" if len(passing) == 1 else "ambiguous"
    match = (passing[0].node, passing[0].alignment) if kind == "match" else None
    return Decision(
        kind,
        match,
        tuple(passing),
        counts,
        tuple(far_scan),
        scanned,
        tuple(tested_all),
        tuple(missed),
        alike,
    )
