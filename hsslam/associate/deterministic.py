"""MLDA's deterministic layer: degree, node type and relative edge angles.

An observation (edge angles relative to the robot heading) matches a node signature (slot
angles in the node frame) under a cyclic shift ``k``: edge ``m`` is slot ``(m + k) mod deg``.
Both lists are sorted counter-clockwise, and a rotation keeps the cyclic order, so cyclic
shifts are the only candidates. For each shift the robot heading in the node frame is the
circular mean of the differences ``slot - edge``; the shift passes when every residual about
that heading is within the angle tolerance. Symmetric nodes (a right-angled + crossing) pass
under several shifts with headings a multiple of 90 degrees apart; all are returned, since only
the odometry can tell them apart.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable, Sequence

import numpy as np

from hsslam.associate.records import NO_SLOT, Alignment, AssociationError, NodeSignature, wrap
from hsslam.robot.records import Observation

#: Default number of standard deviations of the angle tolerance. With the residual of each
#: edge Gaussian, 4 sigma rejects a true alignment of a degree-4 node with probability about
#: 4 * 6e-5 = 2.5e-4 per arrival, so well under one missed match in a 240-node run.
DEFAULT_N_SIGMA = 4.0


def angle_tolerance(sigma_angle: float, n_sigma: float = DEFAULT_N_SIGMA) -> float:
    """Angle-residual tolerance (radians) from the edge-direction noise.

    Parameters
    ----------
    sigma_angle
        Standard deviation of one measured edge direction (radians).
    n_sigma
        Number of standard deviations allowed.

    Returns
    -------
    float
        ``n_sigma * sqrt(2) * sigma_angle``: the stored and the new angle are both noisy, so
        their difference has standard deviation ``sqrt(2) sigma``. (Fitting the heading makes
        the residuals slightly smaller, ``sqrt(1 - 1/deg)`` of that, so this is conservative.)
    """
    if not (math.isfinite(sigma_angle) and sigma_angle >= 0.0):
        raise AssociationError(f"sigma_angle must be finite and >= 0, got {sigma_angle!r}")
    if not (math.isfinite(n_sigma) and n_sigma > 0.0):
        raise AssociationError(f"n_sigma must be finite and > 0, got {n_sigma!r}")
    return float(n_sigma * math.sqrt(2.0) * sigma_angle)


def heading_variance(sigma_angle: float, degree: int) -> float:
    """Variance (rad^2) of the heading fitted by :func:`deterministic_alignments`: the mean of
    ``degree`` differences, each of variance ``2 sigma_angle^2``."""
    if degree < 1:
        raise AssociationError(f"degree must be >= 1, got {degree!r}")
    return 2.0 * sigma_angle**2 / degree


def fit_shift(edge_angles: np.ndarray, slot_angles: np.ndarray, shift: int) -> Alignment:
    """Fit the heading for one cyclic shift (edge ``m`` -> slot ``(m + shift) mod deg``).

    The straightforward one-shift reference; :func:`deterministic_alignments` fits every shift
    of many candidates at once with the same arithmetic (``tests/test_associate_speed.py``
    checks that the two agree bit for bit)."""
    deg = edge_angles.size
    slot_of = tuple(int((m + shift) % deg) for m in range(deg))
    diff = wrap(slot_angles[list(slot_of)] - edge_angles)
    heading = math.atan2(float(np.sum(np.sin(diff))), float(np.sum(np.cos(diff))))
    residual = float(np.max(np.abs(wrap(diff - heading))))
    return Alignment(heading=float(wrap(heading)), slot_of=slot_of, residual=residual)


@functools.lru_cache(maxsize=64)
def _shift_table(deg: int) -> np.ndarray:
    """``(deg, deg)`` slot indices: row ``k`` is the slot of each edge under shift ``k``."""
    table = (np.arange(deg)[None, :] + np.arange(deg)[:, None]) % deg
    table.setflags(write=False)
    return table


#: From this many terms numpy sums a 1-D array pairwise with unrolled partial sums, in another
#: order than a reduction over the last axis of a 3-D array; below it both add in index order.
_PAIRWISE_FROM = 8


def _row_sums(terms: np.ndarray) -> np.ndarray:
    """Sums over the last axis, bit for bit as ``np.sum`` of each 1-D row would give them."""
    if terms.shape[-1] < _PAIRWISE_FROM:
        return terms.sum(axis=-1)
    rows = terms.reshape(-1, terms.shape[-1])
    return np.array([np.sum(row) for row in rows]).reshape(terms.shape[:-1])


def _fit_all_shifts(edges: np.ndarray, slots: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Headings (wrapped) and residuals of every cyclic shift of every candidate.

    ``edges`` is ``(deg,)``, ``slots`` is ``(C, deg)``; both results are ``(C, deg)``, indexed
    by candidate and shift. The arithmetic is :func:`fit_shift`'s, element by element (the
    sums run over the last, contiguous axis in index order, as in the one-shift version).
    """
    diff = wrap(slots[:, _shift_table(edges.size)] - edges)  # (C, shift, edge)
    sin_sum, cos_sum = _row_sums(np.sin(diff)), _row_sums(np.cos(diff))
    # math.atan2, not np.arctan2: numpy's SIMD arctan2 differs from libm in the last bit, and
    # the headings must equal the one-shift reference's exactly (same decisions downstream).
    heading = np.fromiter(
        map(math.atan2, sin_sum.ravel().tolist(), cos_sum.ravel().tolist()),
        dtype=float,
        count=sin_sum.size,
    ).reshape(sin_sum.shape)
    residual = np.abs(wrap(diff - heading[..., None])).max(axis=-1)
    return wrap(heading), residual


def _check_observation(obs: Observation, angle_tol: float) -> np.ndarray:
    if not (math.isfinite(angle_tol) and angle_tol >= 0.0):
        raise AssociationError(f"angle_tol must be finite and >= 0, got {angle_tol!r}")
    edges = np.asarray(obs.edge_angles, dtype=float).reshape(-1)
    if edges.size != obs.degree:
        raise AssociationError(
            f"observation: degree {obs.degree} but {edges.size} edge angles {edges.tolist()}"
        )
    return edges


def _check_entry(obs: Observation) -> None:
    if obs.arrival_index is None:
        raise AssociationError("observation: entry_slots given but arrival_index is None")
    if not 0 <= obs.arrival_index < obs.degree:
        raise AssociationError(
            f"observation: arrival_index {obs.arrival_index} out of range for degree {obs.degree}"
        )


@functools.lru_cache(maxsize=64)
def _slot_tuples(deg: int) -> tuple[tuple[int, ...], ...]:
    """``Alignment.slot_of`` of every shift, as Python ints."""
    return tuple(tuple(int(v) for v in row) for row in _shift_table(deg))


def _passing(
    heading: list[float], residual: list[float], ok: list[bool], deg: int
) -> list[Alignment]:
    """One candidate's passing alignments from its per-shift fits and pass flags, in order of
    increasing residual (ties in shift order, as a stable sort of the shifts gives them)."""
    slot_tuples = _slot_tuples(deg)
    shifts = sorted((k for k in range(deg) if ok[k]), key=residual.__getitem__)
    return [Alignment(heading[k], slot_tuples[k], residual[k]) for k in shifts]


def deterministic_alignments(
    obs: Observation,
    sig: NodeSignature,
    angle_tol: float,
    entry_slots: Iterable[int] | None = None,
) -> list[Alignment]:
    """All alignments of an observation with a node signature that pass the deterministic test.

    Parameters
    ----------
    obs
        The arrival observation (edge angles relative to the robot heading, radians).
    sig
        The candidate node's signature (slot angles in its node frame).
    angle_tol
        Largest allowed absolute angle residual (radians), e.g. from :func:`angle_tolerance`.
    entry_slots
        If given, only alignments that map ``obs.arrival_index`` to one of these slots (the
        candidate's unexplored slots) are kept.

    Returns
    -------
    list of Alignment
        Passing alignments in order of increasing residual; empty when the degree or the type
        differ.
    """
    (found,) = alignments_per_candidate(obs, [(sig, entry_slots)], angle_tol)
    return found


def misread_alignments(
    obs: Observation,
    sig: NodeSignature,
    angle_tol: float,
    entry_slots: Iterable[int] | None = None,
    both: bool = False,
    new_entry: bool = False,
) -> list[Alignment]:
    """Alignments of an observation that misread one branch: one edge more than ``sig`` has
    slots (a branch seen where the node has none: a false one now, or a real one the node
    was made without), or one fewer (a branch not seen now); with ``both``, of the same
    degree, one edge without a slot and one slot without an edge, or two slots more than
    edges (two misreads). With
    ``new_entry`` the arrival edge may be the one without a slot (an exploring arrival
    through a branch the node was made without: it enters through a new slot, whatever
    ``entry_slots`` say).

    The edge or slot left out is tried in turn, and the rest must align as
    :func:`deterministic_alignments` aligns them (same type, every residual within
    ``angle_tol``, the arrival edge at one of ``entry_slots``). The arrival edge is left
    out only with ``new_entry`` (it is a real branch: the robot came through it), and an
    edge left out must be farther than
    ``angle_tol`` from every slot under the fitted heading (else it is a slot seen twice).
    Returns ``Alignment`` records whose ``slot_of`` holds :data:`NO_SLOT` for the edge left
    out, or whose ``unseen`` names the slot left out, by increasing residual; empty when the
    degrees do not differ by one.
    """
    edges = _check_observation(obs, angle_tol)
    if sig.node_type != obs.node_type:
        return []
    entries = None if entry_slots is None else tuple(int(e) for e in entry_slots)
    d, k = obs.degree, sig.degree
    if d == k + 1 and k >= 1:
        out = _extra_edge(obs, edges, sig, angle_tol, entries, new_entry)
    elif d == k - 1 and d >= 1:
        out = [
            Alignment(a.heading, tuple(keep[j] for j in a.slot_of), a.residual, unseen=(s,))
            for s, keep, sub, sub_entries in _without_each_slot(sig, entries)
            for a in deterministic_alignments(obs, sub, angle_tol, sub_entries)
        ]
    elif d == k - 2 and both and d >= 1:
        # Two slots not seen: each pair left out (two misreads at one node).
        out = [
            Alignment(
                a.heading,
                tuple(keep[j] for j in a.slot_of),
                a.residual,
                unseen=tuple(sorted((s, *(keep[j] for j in a.unseen)))),
            )
            for s, keep, sub, sub_entries in _without_each_slot(sig, entries)
            for a in misread_alignments(obs, sub, angle_tol, sub_entries)
            if a.unseen and s < keep[a.unseen[0]]
        ]
    elif d == k and both and k >= 2:
        out = [
            Alignment(
                a.heading,
                tuple(NO_SLOT if j == NO_SLOT else keep[j] for j in a.slot_of),
                a.residual,
                unseen=(s,),
            )
            for s, keep, sub, sub_entries in _without_each_slot(sig, entries)
            for a in _extra_edge(obs, edges, sub, angle_tol, sub_entries, False)
        ]
    else:
        out = []
    return sorted(out, key=lambda a: a.residual)


def _extra_edge(
    obs: Observation,
    edges: np.ndarray,
    sig: NodeSignature,
    angle_tol: float,
    entries: tuple[int, ...] | None,
    new_entry: bool,
) -> list[Alignment]:
    """:func:`misread_alignments` of an observation with one edge more than ``sig``."""
    slots = np.asarray(sig.slot_angles, dtype=float)
    arrival = obs.arrival_index
    out = []
    for f in range(obs.degree):
        enters = f == arrival
        if enters and not new_entry:
            continue
        keep = [m for m in range(obs.degree) if m != f]
        index = None if arrival is None or enters else arrival - (arrival > f)
        sub = Observation(sig.degree, obs.node_type, edges[keep], index, obs.scan)
        for a in deterministic_alignments(sub, sig, angle_tol, None if enters else entries):
            if np.min(np.abs(wrap(slots - wrap(edges[f] + a.heading)))) <= angle_tol:
                continue  # (a slot seen twice, not a branch of its own)
            out.append(Alignment(a.heading, (*a.slot_of[:f], NO_SLOT, *a.slot_of[f:]), a.residual))
    return out


def _without_each_slot(sig: NodeSignature, entries: tuple[int, ...] | None):
    """For each slot ``s`` of ``sig``: ``s``, the slots kept, the signature without ``s``
    and the entry slots among the kept ones (renumbered; skipped when none is left)."""
    k = sig.degree
    for s in range(k):
        keep = [j for j in range(k) if j != s]
        sub_entries = None
        if entries is not None:
            sub_entries = tuple(keep.index(e) for e in entries if e != s and 0 <= e < k)
            if not sub_entries:
                continue
        yield s, keep, NodeSignature(sig.slot_angles[keep], sig.node_type, sig.scan), sub_entries


def alignments_per_candidate(
    obs: Observation,
    candidates: Sequence[tuple[NodeSignature, Iterable[int] | None]],
    angle_tol: float,
) -> list[list[Alignment]]:
    """:func:`deterministic_alignments` of one observation against many candidates at once.

    Parameters
    ----------
    obs
        The arrival observation.
    candidates
        ``(signature, entry_slots)`` pairs (``entry_slots`` as in
        :func:`deterministic_alignments`, ``None`` for no restriction).
    angle_tol
        Largest allowed absolute angle residual (radians).

    Returns
    -------
    list of list of Alignment
        One list per candidate, in the given order, equal to what
        :func:`deterministic_alignments` returns for it.

    Notes
    -----
    Degree and type are compared first, so candidates that cannot match cost nothing; every
    cyclic shift of every remaining candidate is then fitted in one numpy evaluation on a
    ``(C, deg, deg)`` array, and only passing alignments become records.
    """
    edges = _check_observation(obs, angle_tol)
    out: list[list[Alignment]] = [[] for _ in candidates]
    if obs.degree == 0:
        return out
    same = [
        k
        for k, (sig, _) in enumerate(candidates)
        if sig.degree == obs.degree and sig.node_type == obs.node_type
    ]
    if not same:
        return out
    if any(candidates[k][1] is not None for k in same):
        _check_entry(obs)
    slots = np.stack([candidates[k][0].slot_angles for k in same])
    headings, residuals = _fit_all_shifts(edges, slots)
    ok = residuals <= angle_tol
    deg = obs.degree
    # Only rows where some shift fits go on (few of them in a big map).
    rows = np.flatnonzero(ok.any(axis=1))
    if obs.arrival_index is not None:
        # Under shift k the arrival edge goes to slot (arrival_index + k) mod deg: a shift
        # passes only when that slot is one of the candidate's entry slots.
        entry_of_shift = (obs.arrival_index + np.arange(deg)) % deg
        for row in rows.tolist():
            entry = candidates[same[row]][1]
            if entry is not None:
                allowed = np.zeros(deg, dtype=bool)
                allowed[[int(e) for e in entry if 0 <= int(e) < deg]] = True
                ok[row] &= allowed[entry_of_shift]
        rows = rows[ok[rows].any(axis=1)]
    for row, h, r, o in zip(
        rows.tolist(),
        headings[rows].tolist(),
        residuals[rows].tolist(),
        ok[rows].tolist(),
        strict=True,
    ):
        out[same[row]] = _passing(h, r, o, deg)
    return out
