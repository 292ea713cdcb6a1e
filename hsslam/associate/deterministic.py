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

import math
from collections.abc import Iterable

import numpy as np

from hsslam.associate.records import Alignment, AssociationError, NodeSignature, wrap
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
    """Fit the heading for one cyclic shift (edge ``m`` -> slot ``(m + shift) mod deg``)."""
    deg = edge_angles.size
    slot_of = tuple(int((m + shift) % deg) for m in range(deg))
    diff = wrap(slot_angles[list(slot_of)] - edge_angles)
    heading = math.atan2(float(np.sum(np.sin(diff))), float(np.sum(np.cos(diff))))
    residual = float(np.max(np.abs(wrap(diff - heading))))
    return Alignment(heading=float(wrap(heading)), slot_of=slot_of, residual=residual)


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
    if not (math.isfinite(angle_tol) and angle_tol >= 0.0):
        raise AssociationError(f"angle_tol must be finite and >= 0, got {angle_tol!r}")
    edges = np.asarray(obs.edge_angles, dtype=float).reshape(-1)
    if edges.size != obs.degree:
        raise AssociationError(
            f"observation: degree {obs.degree} but {edges.size} edge angles {edges.tolist()}"
        )
    if obs.degree != sig.degree or obs.node_type != sig.node_type or obs.degree == 0:
        return []
    allowed: set[int] | None = None
    if entry_slots is not None:
        allowed = {int(s) for s in entry_slots}
        if obs.arrival_index is None:
            raise AssociationError("observation: entry_slots given but arrival_index is None")
        if not 0 <= obs.arrival_index < obs.degree:
            raise AssociationError(
                f"observation: arrival_index {obs.arrival_index} out of range for degree "
                f"{obs.degree}"
            )
    found = []
    for shift in range(obs.degree):
        alignment = fit_shift(edges, sig.slot_angles, shift)
        if alignment.residual > angle_tol:
            continue
        if allowed is not None and alignment.slot_of[obs.arrival_index] not in allowed:
            continue
        found.append(alignment)
    return sorted(found, key=lambda a: a.residual)
