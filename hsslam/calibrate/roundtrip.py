"""Round trips of one GVG edge, validated and split into mirror-matched heading pieces.

A round trip is what RNNA records when it drives an edge from node A to node B and straight
back. Its two encoder streams (right, left wheel distances in nominal-parameter metres, one
row per simulation step, the same layout as :attr:`hsslam.robot.records.Traversal.encoders`):

``forward`` (A to B)
    May begin with the turn in place at A onto the edge (rows where the wheels roll in opposite
    directions). Its physical angle depends on where the robot came from and is unknown to the
    calibration, so those leading rows are ignored. The rest is the *forward drive*: from A on
    the edge's departure tangent to B, arriving on the edge's arrival tangent.
``backward`` (B to A)
    Must begin with the *reversal*: the turn in place at B onto the way back. Because the
    robot comes straight back along the same curve, its physical angle is exactly ``+pi`` or
    ``-pi`` (the sign is read from the data). The rest is the *backward drive* back to A,
    ending on the reversed departure tangent. A final turn at A belongs to whatever traversal
    comes next and is not part of this round trip.

This is exactly what two consecutive :class:`~hsslam.robot.records.Traversal` records give
(A to B, then B to A): each starts with its turn in place onto the chosen edge.

Stops off the meet point (``end_margin``). A robot that stops metres from B (stop jitter)
ends the forward run with a bend to its stop, and starts the backward run by turning to B,
driving there and turning onto the way back: its leading turn is not a reversal, and the
stretches next to A and B hold detours that no mirror undoes (scored as a reversal of pi and
pieces of 0 they are rejected or bias E_b: 0.78 from 4 of 40 round trips at 2 m of jitter, for
a true 1.05). With ``end_margin`` M > 0 the whole manoeuvre at B, from ``M`` metres before
the end of the forward drive to ``M`` metres into the backward drive, is the reversal row
(physically +-pi still: the robot comes in along the edge and leaves along it reversed; the
cuts are placed where both drives roll straight), the mirror-matched pieces lie between, and
the stretch next to A (where the robot left one stop and reached another) is left out.

Mirror matching (why pieces): the backward drive traces the forward curve in reverse, so the
heading change of any stretch of the forward drive plus that of the same stretch driven back
is physically zero. Cutting both drives at matching points (by arclength fraction) therefore
gives several independent "heading closures" per round trip. Cuts are only placed where both
drives roll straight for a margin around the cut, so that arclength noise cannot move a turn
from one piece into the next.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from hsslam.errors import RoundTripError

#: Turn-in-place rows with a nominal angle (radians) up to this are treated as straight when
#: choosing cut points. 0: every turn counts, so noise-free data close exactly.
CUT_TURN_TOL = 0.0


@dataclass(frozen=True, eq=False)
class RoundTrip:
    """Encoder readings of one edge driven out (A to B) and straight back (B to A).

    Attributes
    ----------
    forward
        ``(N, 2)`` per-step encoder distances (right, left), nominal metres, A to B; leading
        turn-in-place rows (the turn onto the edge at A) are ignored.
    backward
        ``(M, 2)`` per-step encoder distances, B to A, starting with the reversal at B (a turn
        in place of physically +-pi) followed by the drive back.
    """

    forward: np.ndarray
    backward: np.ndarray


@dataclass(frozen=True, eq=False)
class HeadingPieces:
    """The heading rows of one round trip for the linear heading model.

    Each row ``j`` is a set of steps whose corrected heading change is
    ``(u_R * sum_r[j] - u_L * sum_l[j]) / b_nom`` and whose physical value is ``target[j]``
    (radians); ``abs_r[j]``, ``abs_l[j]`` are the sums of ``|m|`` that set its variance.
    Row 0 is the reversal (target +-pi); the others are mirror-matched drive pieces (target 0).
    """

    sum_r: np.ndarray
    sum_l: np.ndarray
    abs_r: np.ndarray
    abs_l: np.ndarray
    target: np.ndarray
    forward_length: float
    backward_length: float

    def collapsed(self) -> HeadingPieces:
        """One row: the whole round-trip heading closure (physical value +-pi)."""
        return HeadingPieces(
            sum_r=self.sum_r.sum(keepdims=True),
            sum_l=self.sum_l.sum(keepdims=True),
            abs_r=self.abs_r.sum(keepdims=True),
            abs_l=self.abs_l.sum(keepdims=True),
            target=self.target.sum(keepdims=True),
            forward_length=self.forward_length,
            backward_length=self.backward_length,
        )


def _as_encoders(value: object, index: int, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise RoundTripError(
            f"round trip {index}: field '{name}' is not numeric", index, "data"
        ) from exc
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise RoundTripError(
            f"round trip {index}: field '{name}' must have shape (N, 2), got {arr.shape}",
            index,
            "data",
        )
    if arr.shape[0] == 0:
        raise RoundTripError(f"round trip {index}: field '{name}' is empty", index, "data")
    bad = ~np.isfinite(arr)
    if bad.any():
        row = int(np.argwhere(bad)[0, 0])
        raise RoundTripError(
            f"round trip {index}: field '{name}' has a non-finite value at row {row}",
            index,
            "data",
        )
    return arr


def _turn_rows(enc: np.ndarray) -> np.ndarray:
    """Rows where the wheels roll in opposite directions: turns in place."""
    return enc[:, 0] * enc[:, 1] < 0


def _leading_turns(enc: np.ndarray) -> int:
    """Number of leading rows that are turns in place or do not move at all."""
    moving_straight = ~(_turn_rows(enc) | ((enc[:, 0] == 0) & (enc[:, 1] == 0)))
    first = np.flatnonzero(moving_straight)
    return int(first[0]) if first.size else len(enc)


def split_round_trip(
    trip: RoundTrip, index: int, wheelbase_nominal: float, *, end_margin: float = 0.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validate a round trip and split it into (forward drive, reversal, backward drive).
    With ``end_margin`` the leading turn of the backward run need not be a reversal (see the
    module docstring).

    Raises
    ------
    RoundTripError
        Bad arrays, a backward run that does not start with a reversal of about pi, or drives
        whose lengths differ by more than 20 % (the two runs are not of the same edge).
    """
    fwd = _as_encoders(trip.forward, index, "forward")
    bwd = _as_encoders(trip.backward, index, "backward")
    fwd = fwd[_leading_turns(fwd) :]
    n_rev = _leading_turns(bwd)
    rev, bdrive = bwd[:n_rev], bwd[n_rev:]
    if len(fwd) == 0:
        raise RoundTripError(
            f"round trip {index}: field 'forward' has no drive after its turn", index, "data"
        )
    if len(bdrive) == 0:
        raise RoundTripError(
            f"round trip {index}: field 'backward' has no drive after its turn", index, "data"
        )
    angle = float(np.sum(rev[:, 0] - rev[:, 1])) / wheelbase_nominal
    if end_margin <= 0.0 and not (0.5 * np.pi < abs(angle) < 1.5 * np.pi):
        raise RoundTripError(
            f"round trip {index}: field 'backward' must start with a reversal (turn in place "
            f"of about pi), its leading turn is {angle:.3f} rad",
            index,
            "reversal",
        )
    len_f = float(np.sum(fwd[:, 0] + fwd[:, 1])) / 2.0
    len_b = float(np.sum(bdrive[:, 0] + bdrive[:, 1])) / 2.0
    if min(len_f, len_b) <= 0 or abs(len_f - len_b) > 0.2 * max(len_f, len_b):
        raise RoundTripError(
            f"round trip {index}: fields 'forward' and 'backward' are not the same edge: "
            f"drive lengths {len_f:.2f} m and {len_b:.2f} m differ by more than 20 %",
            index,
            "length",
        )
    return fwd, rev, bdrive


def _arclength(enc: np.ndarray) -> np.ndarray:
    """Arclength (nominal metres) at each step boundary of a drive, from 0."""
    return np.concatenate([[0.0], np.cumsum(0.5 * (enc[:, 0] + enc[:, 1]))])


def _turn_positions(enc: np.ndarray, s: np.ndarray, wheelbase: float) -> np.ndarray:
    """Arclengths of the turns in place above :data:`CUT_TURN_TOL` (``s`` from
    :func:`_arclength`)."""
    big = np.abs(enc[:, 0] - enc[:, 1]) / wheelbase > CUT_TURN_TOL
    return s[:-1][_turn_rows(enc) & big]


def _clearance(pos: np.ndarray, turns: np.ndarray) -> np.ndarray:
    """Distance from each arclength in ``pos`` to the nearest of the sorted ``turns``."""
    if turns.size == 0:
        return np.full(pos.shape, np.inf)
    k = np.clip(np.searchsorted(turns, pos), 1, turns.size) - 1
    left = np.abs(pos - turns[k])
    right = np.abs(turns[np.minimum(k + 1, turns.size - 1)] - pos)
    return np.minimum(left, right)


def _cut_positions(
    fwd: np.ndarray, bwd: np.ndarray, wheelbase: float, pieces: int
) -> list[tuple[int, int]]:
    """Matching step boundaries ``(i_forward, j_backward)`` at about ``p / pieces`` of the way.

    A boundary qualifies when no turn (above :data:`CUT_TURN_TOL`) lies within the arclength
    mismatch plus a slack of 1 % of the edge, in either drive; otherwise that cut is skipped.
    """
    s_f, s_b = _arclength(fwd), _arclength(bwd)
    len_f, len_b = s_f[-1], s_b[-1]
    turns_f = _turn_positions(fwd, s_f, wheelbase)
    turns_b = _turn_positions(bwd, s_b, wheelbase)

    slack = 0.01 * max(len_f, len_b)
    cuts: list[tuple[int, int]] = []
    last_i, last_j = 0, len(bwd)
    for p in range(1, pieces):
        target = p / pieces
        cand = np.flatnonzero(np.abs(s_f / len_f - target) < 0.5 / pieces)
        cand = cand[(cand > last_i) & (cand < len(fwd))]
        if cand.size == 0:
            continue
        mirror = len_b * (1.0 - s_f[cand] / len_f)
        j = np.clip(np.searchsorted(s_b, mirror), 1, len(bwd) - 1)
        j = np.where(np.abs(s_b[j - 1] - mirror) < np.abs(s_b[j] - mirror), j - 1, j)
        mismatch = np.abs(s_b[j] - mirror) + slack
        ok = (_clearance(s_f[cand], turns_f) > mismatch) & (_clearance(s_b[j], turns_b) > mismatch)
        ok &= (j < last_j) & (j > 0)
        if not ok.any():
            continue
        best = np.flatnonzero(ok)[np.argmin(np.abs(s_f[cand[ok]] / len_f - target))]
        last_i, last_j = int(cand[best]), int(j[best])
        cuts.append((last_i, last_j))
    return cuts


def _end_cut(
    fwd: np.ndarray, bwd: np.ndarray, wheelbase: float, margin: float
) -> tuple[int, int] | None:
    """The cut nearest the far end, between ``margin`` and ``4 margin`` plus 5 % of the
    edge from it on both drives (the step boundaries at equal distances from the end),
    where no turn lies within the arclength mismatch plus 1 % of the edge of either; None
    when there is none."""
    s_f, s_b = _arclength(fwd), _arclength(bwd)
    if s_f[-1] <= 8.0 * margin or s_b[-1] <= 8.0 * margin:
        return None
    t_f, t_b = _turn_positions(fwd, s_f, wheelbase), _turn_positions(bwd, s_b, wheelbase)
    base = 0.01 * max(s_f[-1], s_b[-1])
    to_end = s_f[-1] - s_f
    reach = 4.0 * margin + 0.05 * s_f[-1]
    for i in np.flatnonzero((to_end >= margin) & (to_end <= reach))[::-1]:
        j = int(np.argmin(np.abs(s_b - to_end[i])))
        slack = base + abs(to_end[i] - s_b[j])
        if (
            _clearance(s_f[i : i + 1], t_f)[0] > slack
            and _clearance(s_b[j : j + 1], t_b)[0] > slack
        ):
            return int(i), j
    return None


def heading_pieces(
    trip: RoundTrip,
    index: int,
    wheelbase_nominal: float,
    pieces: int,
    *,
    end_margin: float = 0.0,
) -> HeadingPieces:
    """Split a validated round trip into its reversal row and mirror-matched drive pieces
    (``end_margin`` > 0: the manoeuvre at B as the reversal, the stretch next to A left out;
    see the module docstring)."""
    fwd, rev, bwd = split_round_trip(trip, index, wheelbase_nominal, end_margin=end_margin)
    cuts = _cut_positions(fwd, bwd, wheelbase_nominal, pieces)
    if end_margin > 0.0:
        end = _end_cut(fwd, bwd, wheelbase_nominal, end_margin)
        inner = [c for c in cuts if end is not None and c[0] < end[0] and c[1] > end[1]]
        if end is None or not inner:
            raise RoundTripError(
                f"round trip {index}: fields 'forward' and 'backward' have no straight cut "
                f"{end_margin:.2f} m from the far end and one inside it",
                index,
                "cuts",
            )
        i_end, j_end = end
        # The manoeuvre at B, then each inner stretch with the rows that drive it back.
        blocks = [np.concatenate([fwd[i_end:], rev, bwd[:j_end]])]
        blocks += [
            np.concatenate([fwd[i0:i1], bwd[j1:j0]])
            for (i0, j0), (i1, j1) in itertools.pairwise([*inner, end])
        ]
    else:
        bounds_f = [0] + [i for i, _ in cuts] + [len(fwd)]
        bounds_b = [len(bwd)] + [j for _, j in cuts] + [0]
        # The reversal, then forward stretch p with the backward rows that drive it back.
        blocks = [rev] + [
            np.concatenate([fwd[bounds_f[p] : bounds_f[p + 1]], bwd[bounds_b[p + 1] : bounds_b[p]]])
            for p in range(len(bounds_f) - 1)
        ]
    # Trimmed, the reversal row holds drive stretches whose nominal heading change moves with
    # E_d: only its sign is read, as for the turn in place.
    rev_angle = float(np.sum(blocks[0][:, 0] - blocks[0][:, 1])) / wheelbase_nominal
    target = np.zeros(len(blocks))
    target[0] = np.pi * np.sign(rev_angle)
    return HeadingPieces(
        sum_r=np.array([b[:, 0].sum() for b in blocks]),
        sum_l=np.array([b[:, 1].sum() for b in blocks]),
        abs_r=np.array([np.abs(b[:, 0]).sum() for b in blocks]),
        abs_l=np.array([np.abs(b[:, 1]).sum() for b in blocks]),
        target=target,
        forward_length=float(np.sum(fwd[:, 0] + fwd[:, 1])) / 2.0,
        backward_length=float(np.sum(bwd[:, 0] + bwd[:, 1])) / 2.0,
    )


def as_round_trips(
    round_trips: Sequence[RoundTrip | tuple[np.ndarray, np.ndarray]],
) -> list[RoundTrip]:
    """Accept :class:`RoundTrip` objects or ``(forward, backward)`` pairs."""
    out = []
    for i, trip in enumerate(round_trips):
        if isinstance(trip, RoundTrip):
            out.append(trip)
        elif isinstance(trip, tuple | list) and len(trip) == 2:
            out.append(RoundTrip(forward=trip[0], backward=trip[1]))
        else:
            raise RoundTripError(
                f"round trip {i}: expected a RoundTrip or a (forward, backward) pair, "
                f"got {type(trip).__name__}",
                i,
                "data",
            )
    return out
