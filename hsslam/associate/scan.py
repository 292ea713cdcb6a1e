"""MLDA's scan test: is the arrival scan the stored scan of the candidate node?

Model. Under the hypothesis "same place, robot heading ``h`` in the node frame", the arrival
scan's end points, placed in the node frame by the pose ``(dx, dy, h + dtheta)``, lie on the
surfaces the stored scan saw. ``d = (dx, dy, dtheta)`` is a small unknown offset of the arrival
sensor pose from the stored one (the robot stops at the meet point only to within a cell or
so, and the fitted heading is noisy) with a zero-mean Gaussian prior
``P = diag(sigma_offset^2, sigma_offset^2, sigma_heading^2)``. Each arrival point is compared
with its nearest stored point along that point's surface normal (point-to-line, as in ICP), so
that beams at grazing incidence on a long wall, where ranges change fast with the pose, cost
nothing for sliding along the wall; a return farther from every stored return than their local
spacing (plus 0.2 m) is off the stored surface, and the excess distance adds to its residual.
Each stored return's surface is a line fitted to the returns within 0.5 m on its straighter
side (earlier or later beams, so a fit never straddles a corner). The residual's variance is
``sigma_range^2 ((n . u_arrival)^2 + V_line) + (0.2 sigma_range)^2``: the arrival return's range
noise along the normal, the fitted line's prediction variance at that point (anchor plus slope
terms of a least-squares line, from the stored returns' noise along the normal) and a floor.
Measured on synthetic T / plus scans this variance is somewhat too large (untrimmed, zero
offset: mean squared normalised residual 0.7-0.9 instead of 1), so the p-values are
conservative: close to 1 for the same place rather than uniform.

Free space. Ranges of ``inf`` or ``>= max_range`` are "no return". A beam with no return in one
scan must see no return, or a far one, in the other: where the other scan has a return at
``r < 0.8 max_range`` on this beam and on both neighbours (so not at an edge of an opening),
the beam gets the residual ``(0.8 max_range - r) / (sqrt(2) sigma_range)`` (far returns are
mostly at grazing incidence, where a small offset changes the range by metres). Together
with the off-surface excess, this is what separates a T from a plus, or from a node whose
street is closed off.

Stops apart (``visibility``; the SLAM asks for it when the robot's stated stop precision
``association.stop_sigma`` is above 0). Two stops metres apart see past different corners:
an arrival return where the stored sensor's ray on its bearing ended earlier (behind the
stored return there, by :data:`REACH_MARGIN` and three range sigmas) is a surface the stored
stop could not see, no evidence either way, and is left out, unless the arrival's own ray
to it crossed the stored surface (it saw through a wall the stored scan saw: a conflict).
Free space is then tested along each sensor's own rays: each scan's surface is the polyline
of its consecutive returns (:func:`_segments`), and a ray of the other scan that crosses it
clearly before its own return (or, with none, before ``FREE_REACH max_range``), as its two
neighbours' rays do, misfits by the free distance beyond the crossing. With the sensors
together this is the co-located test above; at a crossing of the varied world with stops
6.9 m apart (stop jitter 2 m) the co-located test failed a true revisit at p = 1e-144, this one
passes it at p = 1.

Start. Gauss-Newton from the hypothesised heading finds the nearest local minimum, and with
nearest-point association that need not be the right one: in a crossing of long aisles a
heading error of 0.04 rad, well inside the prior, moves a return 30 m out by more than a metre,
onto the next rack's corner, and the fit stuck there (warehouse032, u = 0.02: a true known
move's scan failed with a statistic of 2155 at the edge angles' heading and passed with 199
from 0.036 rad beside it; 3 of the truth's first 257 known moves). So the fit starts from the
heading offset, on a grid over ``+-3 sigma_heading`` in steps of ``sigma_heading / 3``, whose
range profile (the arrival's ranges read at the stored beams' directions) differs least from
the stored one in capped log range ratio, ties going to the smaller offset: a correlative
search in one dimension (both scans must be full turns; otherwise the fit starts at 0).

Statistic. ``d`` is fitted by Gauss-Newton with re-association, trimming in each round the
fraction ``trim`` of residuals that fit worst, and ``T = sum of kept squared normalised
residuals + d^T P^-1 d``. In the linear Gaussian model without trimming ``T ~ chi-square(n)``
(the fitted offset and its prior term give back the three dof it absorbs). With trimming,
``T`` is the sum of the smallest ``(1 - trim) n`` of ``n`` chi-square(1) variables, with mean
``n E[X 1{X < q}]`` and variance ``n Var(min(X, q))`` (``q`` the ``1 - trim`` quantile; the
asymptotic variance of a trimmed sum is that of the winsorised variable); the p-value comes from
the chi-square matched to those two moments. So the returned probability is *the probability,
if this is the same place, of a trimmed misfit at least this large*. Trimming makes it robust
to up to ``trim * n`` outlier beams of any size (people, beams at depth discontinuities).
Where a known share of the residuals are outliers (``outliers``: clutter), that share is
trimmed too and the null is the clean residuals' (``n (1 - outliers)`` of them) trimmed sum.
"""

from __future__ import annotations

import functools
import math
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.stats import chi2

from hsslam.associate.records import TWO_PI, AssociationError
from hsslam.backend.gate import chi2_sf
from hsslam.robot.records import Scan

#: Gauss-Newton rounds at most of the test for stops apart (``visibility``): from a start at
#: the meet point a fit to an offset of metres needs more rounds than one to centimetres (at
#: 2 m stop jitter and 10 % clutter, true revisits of the varied world failed 19 of 60 with 6
#: rounds, 10 with 15, 5 with 30); a test that converges stops early all the same.
APART_ITERATIONS = 30
#: The test for stops apart starts its fit again from the best fitting of these offsets (in
#: offset-prior sigmas, node frame) when the fit from the meet point gives a p below
#: ``APART_RETRY``: at 2 m stop jitter and 10 % clutter the fits of the 5 of 60 true revisits
#: that still failed with 30 rounds had settled 2-5 m from the true offsets of 4-8 m.
APART_STARTS = tuple(
    (r * math.cos(a), r * math.sin(a)) for r in (1.0, 2.0) for a in np.arange(8) * math.pi / 4
)
APART_RETRY = 1e-3
#: Gauss-Newton rounds at most of the test otherwise.
SCAN_ITERATIONS = 6
#: Default prior standard deviation (metres) of the offset between two stops at one place:
#: about a cell of the map the GVG was extracted from.
SCAN_SIGMA_OFFSET = 0.25
#: Fewer valid beams than this: the scan test has no evidence and returns p = 1.
MIN_BEAMS = 8
#: A return closer than this fraction of max_range conflicts with a no-return beam.
FREE_REACH = 0.8
#: Margin (metres) beyond the stored returns' spacing within which an arrival return may lie.
REACH_MARGIN = 0.2
#: Radius (metres) of the neighbourhood of stored returns fitted as a local line.
SURFACE_RADIUS = 0.5
#: Floor of a residual's standard deviation, in units of sigma_range (local line-fit error).
FLOOR = 0.2
#: The heading search's window (in units of sigma_heading, each side) and its steps per unit.
HEADING_WINDOW = 3.0
HEADING_STEPS = 3
#: Gauss-Newton stops once a round moves the offset by less than these (metres, radians):
#: half the tests converge in 3-4 of the 6 rounds, and stopping there moves p by at most
#: 2e-4 of itself (``benchmarks/bench_scan.py``'s stops: no verdict at gamma_s changes).
CONVERGED_M = 1e-4
CONVERGED_RAD = 1e-5
#: Cap of one beam's ``|log(r_arrival / r_stored)|`` in the heading search (so a beam through
#: an opening, or at a depth jump, counts as one mismatch whatever its ranges) and the floor
#: of a range there (metres; no log of 0).
PROFILE_CAP = 0.5
PROFILE_FLOOR = 1e-3
#: Share of the worst residuals the scan test leaves out (people, beams at depth
#: discontinuities).
SCAN_TRIM = 0.05


def clutter_outliers(clutter: float) -> float:
    """The share of the scan test's residuals spoilt when each scan loses a share
    ``clutter`` of its beams to moving obstacles, independently: ``1 - (1 - clutter)^2`` (a
    beam that hits an obstacle returns short of the wall the other scan saw).

    Why. With 10 % clutter about 19 % of the residuals are such, and a test that trims 5 %
    fails true revisits (the varied world at u = 0.2, seed 0: 307 of 377 revisits missed,
    18.6 % of associations right; trimming only the arrival's share, 15 %, still missed 128).
    Trimming the outliers as well without changing the null fails a third of true cluttered T
    scans at ``gamma_s`` (the kept residuals are then the best 94 % of the clean ones, not
    the best 76 % that the null assumes: see :func:`scan_test`'s ``outliers``)."""
    if not (math.isfinite(clutter) and 0.0 <= clutter < 1.0):
        raise AssociationError(f"clutter: must be in [0, 1), got {clutter!r}")
    return 1.0 - (1.0 - clutter) ** 2


@dataclass(frozen=True)
class ScanTest:
    """Outcome of :func:`scan_test`.

    Attributes
    ----------
    p_value
        Probability in [0, 1] of a trimmed misfit at least ``statistic`` if it is the same
        place (1 when fewer than ``MIN_BEAMS`` beams could be compared).
    statistic
        Trimmed sum of squared normalised residuals plus the offset prior term.
    beams
        Residuals compared: arrival returns (point-to-line) plus free-space conflicts.
    kept
        Residuals left after trimming.
    offset
        Fitted ``(dx, dy, dtheta)`` of the arrival sensor pose from the stored one, node frame
        (metres, radians).
    """

    p_value: float
    statistic: float
    beams: int
    kept: int
    offset: tuple[float, float, float]


def _beam_angles(scan: Scan) -> np.ndarray:
    return scan.angle_min + scan.angle_increment * np.arange(len(scan.ranges))


def _clipped(scan: Scan, name: str) -> np.ndarray:
    r = np.asarray(scan.ranges, dtype=float).reshape(-1)
    if not (math.isfinite(scan.max_range) and scan.max_range > 0.0):
        raise AssociationError(f"{name}.max_range: must be finite and > 0, got {scan.max_range!r}")
    if not (math.isfinite(scan.angle_increment) and scan.angle_increment > 0.0):
        raise AssociationError(
            f"{name}.angle_increment: must be finite and > 0, got {scan.angle_increment!r}"
        )
    if np.any(np.isnan(r)) or np.any(r < 0.0):
        raise AssociationError(f"{name}.ranges: must be >= 0 or inf, got NaN or negative values")
    return np.minimum(r, scan.max_range)


@functools.lru_cache(maxsize=16)
def _trimmed_moments(trim: float) -> tuple[float, float]:
    """Mean and variance of one term of a chi-square(1) sum trimmed at its ``1 - trim``
    quantile (per beam)."""
    if trim <= 0.0:
        return 1.0, 2.0
    q = float(chi2.ppf(1.0 - trim, 1))
    # x f_1(x) = f_3(x) and x^2 f_1(x) = 3 f_5(x) for chi-square densities.
    mean = float(chi2.cdf(q, 3))
    winsor_mean = mean + q * trim
    winsor_sq = 3.0 * float(chi2.cdf(q, 5)) + q * q * trim
    return mean, winsor_sq - winsor_mean**2


def _points(ranges: np.ndarray, angles: np.ndarray, hit: np.ndarray) -> np.ndarray:
    return np.stack([ranges[hit] * np.cos(angles[hit]), ranges[hit] * np.sin(angles[hit])], 1)


@dataclass(frozen=True)
class _Surface:
    """Local line fits of the stored returns (node frame), one row per return: unit normal,
    anchor (the fitted points' centroid), and the line's prediction variance factors, per unit
    range variance: ``offset_var`` (the anchor's) and ``slope_var`` (the normal's, per square
    metre of distance along the line from the anchor)."""

    normals: np.ndarray
    anchors: np.ndarray
    offset_var: np.ndarray
    slope_var: np.ndarray


def _surface(q: np.ndarray, dirs: np.ndarray, radius: float) -> _Surface:
    """Fit a line to the returns within ``radius`` metres of each stored return ``q``, on the
    side (earlier or later beams) that is straighter, so that a fit never straddles a corner.
    Fitting a neighbourhood rather than two neighbouring beams matters: at short range
    neighbouring beams are closer together than the range noise."""
    tree = cKDTree(q)
    size = len(q)
    normals = np.empty_like(q)
    anchors = q.copy()
    offset_var = np.ones(size)
    slope_var = np.ones(size)
    for m, nb in enumerate(tree.query_ball_point(q, radius)):
        nb = np.asarray(nb, dtype=np.intp)
        offset = (nb - m + size // 2) % size - size // 2
        best = None
        for side in (nb[offset <= 0], nb[offset >= 0]):
            if len(side) < 3:
                continue
            pts = q[side]
            centre = pts.mean(axis=0)
            vals, vecs = np.linalg.eigh(np.cov((pts - centre).T))
            if best is None or vals[0] < best[0]:
                best = (vals[0], vecs[:, 0], centre, side)
        if best is not None:
            _, n, centre, side = best
            t = (q[side] - centre) @ np.array([-n[1], n[0]])
            # Each return's noise along the normal is its range noise times |n . u|.
            v = float(np.mean((dirs[side] @ n) ** 2))
            normals[m], anchors[m] = n, centre
            offset_var[m] = v / len(side)
            slope_var[m] = v / max(float(t @ t), 1e-12)
        else:
            # Sparse returns (far, grazing): the neighbouring returns span a long baseline.
            t = q[min(m + 1, size - 1)] - q[max(m - 1, 0)]
            norm = math.hypot(t[0], t[1])
            normals[m] = (-t[1] / norm, t[0] / norm) if norm > 1e-9 else dirs[m]
            offset_var[m] = float(dirs[m] @ normals[m]) ** 2
            slope_var[m] = 2.0 / max(norm * norm, 1e-12)
    return _Surface(normals, anchors, offset_var, slope_var)


@dataclass(frozen=True, eq=False)
class _Stored:
    """What the scan test derives from a stored scan alone (node frame): clipped ranges,
    beam angles, which beams returned, whether the scan is a full turn, the return points,
    their local surfaces, how far off a return an arrival return may lie (``reach``), and a
    k-d tree of the returns. ``surface``, ``reach`` and ``tree`` are ``None`` when fewer than
    ``MIN_BEAMS`` beams returned (the test then has no evidence)."""

    ranges: np.ndarray
    angles: np.ndarray
    hit: np.ndarray
    full: bool
    q: np.ndarray
    surface: _Surface | None
    reach: np.ndarray | None
    tree: cKDTree | None


def _full_turn(scan: Scan) -> bool:
    """Whether ``scan``'s beams cover the whole circle."""
    return bool(np.size(scan.ranges) * scan.angle_increment >= TWO_PI * (1.0 - 1e-6))


def _prepare_stored(scan: Scan) -> _Stored:
    sr, sa = _clipped(scan, "sig_scan"), _beam_angles(scan)
    s_hit = sr < scan.max_range * (1.0 - 1e-9)
    s_full = _full_turn(scan)
    q = _points(sr, sa, s_hit)
    if q.shape[0] < MIN_BEAMS:
        return _Stored(sr, sa, s_hit, s_full, q, None, None, None)
    s_dirs = np.stack([np.cos(sa[s_hit]), np.sin(sa[s_hit])], axis=1)
    surf = _surface(q, s_dirs, SURFACE_RADIUS)
    # How far from its nearest stored return an arrival return may lie and still be on the
    # surface that return saw: about the spacing of the stored returns there (the smaller of
    # the two gaps, so that a depth jump next to a return does not count), plus a margin.
    gaps = np.linalg.norm(np.diff(q, axis=0, append=q[:1]), axis=1)
    reach = 0.6 * np.minimum(gaps, np.roll(gaps, 1)) + REACH_MARGIN
    # Shared by every later test of this scan: nothing may write into them.
    for arr in (sr, sa, s_hit, q, reach, *vars(surf).values()):
        arr.setflags(write=False)
    return _Stored(sr, sa, s_hit, s_full, q, surf, reach, cKDTree(q))


#: Stored scans prepared recently, keyed by content (so a scan changed in place is prepared
#: again). A node's stored scan is tested against every arrival that reaches the scan layer
#: with that node as a candidate; its line fits cost several times the test itself.
_STORED_CACHE: OrderedDict[tuple[bytes, float, float, float], _Stored] = OrderedDict()
#: Entries kept (about 25 kB each for a 360-beam scan).
STORED_CACHE_SIZE = 1024


def _stored(scan: Scan) -> _Stored:
    """The prepared stored scan, from the cache when this content was prepared before."""
    ranges = np.asarray(scan.ranges)
    key = (
        ranges.dtype.str.encode() + ranges.tobytes(),
        float(scan.angle_min),
        float(scan.angle_increment),
        float(scan.max_range),
    )
    hit = _STORED_CACHE.get(key)
    if hit is not None:
        _STORED_CACHE.move_to_end(key)
        return hit
    prepared = _prepare_stored(scan)
    _STORED_CACHE[key] = prepared
    if len(_STORED_CACHE) > STORED_CACHE_SIZE:
        _STORED_CACHE.popitem(last=False)
    return prepared


def _blocked(
    ranges: np.ndarray, hit: np.ndarray, start: float, inc: float, full: bool, angles: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """For directions ``angles``: whether the scan has a return on the nearest beam and both
    its neighbours, and that beam's range."""
    m = ranges.size
    idx = np.rint(np.mod(angles - start, TWO_PI) / inc).astype(np.intp)
    if full:
        idx %= m
        lo, hi = (idx - 1) % m, (idx + 1) % m
        inside = np.ones(idx.shape, dtype=bool)
    else:
        inside = idx < m
        idx = np.minimum(idx, m - 1)
        lo, hi = np.maximum(idx - 1, 0), np.minimum(idx + 1, m - 1)
    return inside & hit[idx] & hit[lo] & hit[hi], ranges[idx]


def _colocated_conflicts(
    scan: Scan, ranges: np.ndarray, hit: np.ndarray, full: bool, angles: np.ndarray
) -> np.ndarray:
    """Free-space misfits (metres) of the other scan's no-return beams at ``angles`` (in
    ``scan``'s frame), the sensors together: where ``scan`` has a clear return on the beam
    and both neighbours. Returns in the last ``1 - FREE_REACH`` of the range are mostly
    grazing ones, whose range a small offset changes by metres: only a clear return
    conflicts with free space."""
    blocked, r = _blocked(ranges, hit, scan.angle_min, scan.angle_increment, full, angles)
    return FREE_REACH * scan.max_range - r[blocked]


def _gauss_newton(
    residuals: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    verdict: Callable[[np.ndarray, np.ndarray], ScanTest],
    d: np.ndarray,
    prior_info: np.ndarray,
    drop: float,
    iterations: int,
    accept: float | None,
) -> ScanTest:
    """The scan test's fit from offset ``d`` (see :func:`scan_test`): Gauss-Newton on the
    trimmed residuals plus the prior, re-associating each round."""
    for _ in range(max(1, iterations)):
        z, jac = residuals(d)
        if accept is not None:
            early = verdict(z, d)
            if early.p_value > accept:
                return early
        keep = np.argsort(z * z, kind="stable")[: z.size - math.floor(drop * z.size)]
        jk = jac[keep]
        step = np.linalg.solve(jk.T @ jk + prior_info, -(jk.T @ z[keep]) - prior_info @ d)
        d = d + step
        if max(abs(step[0]), abs(step[1])) < CONVERGED_M and abs(step[2]) < CONVERGED_RAD:
            break  # converged: the association is settled, later rounds change nothing
    z, _ = residuals(d)
    return verdict(z, d)


def _apart(
    w: np.ndarray,
    d: np.ndarray,
    th: float,
    stored: _Stored,
    sig_scan: Scan,
    obs_scan: Scan,
    orr: np.ndarray,
    o_hit: np.ndarray,
    sigma_range: float,
    s_seg: tuple[np.ndarray, np.ndarray],
    o_seg: tuple[np.ndarray, np.ndarray],
) -> tuple[np.ndarray, np.ndarray]:
    """For stops apart (module docstring, "Stops apart"): of the arrival returns ``w`` (node
    frame axes, the arrival sensor at ``d[:2]`` with heading ``th``), those kept, and the
    free-space misfits of both scans, whose surfaces are ``s_seg`` and ``o_seg`` (each in
    its own sensor frame, :func:`_segments`)."""
    c, s = math.cos(th), math.sin(th)
    rot = np.array([[c, s], [-s, c]])
    # Each scan's surface in the other's sensor frame (the stored sensor at the origin).
    to_obs = (s_seg[0] - d[:2]) @ rot.T, (s_seg[1] - d[:2]) @ rot.T
    to_stored = o_seg[0] @ rot + d[:2], o_seg[1] @ rot + d[:2]
    free_s, _ = _free_conflicts(sig_scan, stored.ranges, stored.hit, to_stored, sigma_range)
    free_o, through = _free_conflicts(obs_scan, orr, o_hit, to_obs, sigma_range)
    # A return the stored sensor could not have seen says nothing, unless the arrival saw it
    # through a surface the stored scan saw.
    seen = _seen_from_stored(w + d[:2], stored, sig_scan, sigma_range) | through[o_hit]
    if np.count_nonzero(seen) >= MIN_BEAMS:  # (else the test without the mask)
        w = w[seen]
    return w, np.concatenate([free_s, free_o])


def _free_conflicts(
    scan: Scan,
    ranges: np.ndarray,
    hit: np.ndarray,
    segments: tuple[np.ndarray, np.ndarray],
    sigma_range: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Free-space misfits (metres) of the other scan's surface ``segments`` (ends ``(a, b)``
    in ``scan``'s sensor frame, :func:`_segments`), and which beams' rays cross it, for
    sensors apart: a beam of ``scan`` (clipped ``ranges``) saw free space up to its return,
    or up to :data:`FREE_REACH` of the range where it has none; where its ray crosses the
    other surface clearly before that (by :data:`REACH_MARGIN` and three range sigmas, over
    the sine of the incidence, so that a ray grazing its own wall's noisy twin does not
    count), as the rays of both neighbouring beams do (so not at the edge of an opening), it
    misfits by the free distance beyond the crossing. With the sensors together, and no-return beams only, it is the test of
    co-located beams (a clear return of the other scan on the beam and its neighbours)."""
    m = hit.size
    a, b = segments
    if m < 3 or a.shape[0] == 0:
        return np.zeros(0), np.zeros(m, dtype=bool)
    angles = _beam_angles(scan)
    free = np.where(hit, ranges, FREE_REACH * scan.max_range)
    full = _full_turn(scan)
    # Only the beams within a segment's angular span can cross it: pair each segment with
    # those (and a beam or two beyond its ends, for rounding), not with every beam.
    inc = scan.angle_increment
    start = np.arctan2(a[:, 1], a[:, 0])
    span = np.mod(np.arctan2(b[:, 1], b[:, 0]) - start + math.pi, TWO_PI) - math.pi
    lowest = np.minimum(start, start + span)
    first = np.floor(np.mod(lowest - scan.angle_min, TWO_PI) / inc) - 1
    count = np.floor(np.abs(span) / inc).astype(np.intp) + 4
    seg = np.repeat(np.arange(a.shape[0]), count)
    beam = (
        first.astype(np.intp)[seg]
        + np.arange(seg.size)
        - np.repeat(np.cumsum(count) - count, count)
    )
    # Beams of a whole turn at this spacing (the scan's are the first m of them).
    beam %= m if full else math.ceil(TWO_PI / inc - 1e-9)
    if not full:
        ok = beam < m
        seg, beam = seg[ok], beam[ok]
    ux, uy = np.cos(angles[beam]), np.sin(angles[beam])
    ax, ay = a[seg, 0], a[seg, 1]
    vx, vy = b[seg, 0] - ax, b[seg, 1] - ay
    # o + t u = a + s v with o = 0: t = (a x v) / (u x v), s = (a x u) / (u x v).
    den = ux * vy - uy * vx
    with np.errstate(divide="ignore", invalid="ignore"):
        tt = (ax * vy - ay * vx) / den
        ss = (ax * uy - ay * ux) / den
        sine = np.maximum(np.abs(den) / np.maximum(np.hypot(vx, vy), 1e-12), 0.1)
    margin = np.where(hit[beam], REACH_MARGIN + 3.0 * sigma_range, 0.0) / sine
    cross = (np.abs(den) > 1e-12) & (ss >= 0.0) & (ss <= 1.0) & (tt > 0.0)
    cross &= tt < free[beam] - margin
    t = np.full(m, np.inf)
    np.minimum.at(t, beam[cross], tt[cross])
    if full:
        lo, hi = np.roll(t, 1), np.roll(t, -1)
    else:
        lo = np.concatenate([[np.inf], t[:-1]])
        hi = np.concatenate([t[1:], [np.inf]])
    solid = np.isfinite(lo) & np.isfinite(t) & np.isfinite(hi)
    return free[solid] - t[solid], np.isfinite(t)


#: Consecutive returns farther apart than this many beam spacings at their range are not one
#: surface (a depth jump at an occluding corner).
SEGMENT_SPACINGS = 8.0


def _segments(points: np.ndarray, increment: float, full: bool) -> tuple[np.ndarray, np.ndarray]:
    """The surface between consecutive returns ``points`` (beam order, their sensor frame),
    as segment ends ``(a, b)``: pairs closer than :data:`SEGMENT_SPACINGS` beam spacings at
    the farther one's range plus :data:`REACH_MARGIN` (a ``full`` turn's last and first
    returns are neighbours too)."""
    if points.shape[0] < 2:
        return np.zeros((0, 2)), np.zeros((0, 2))
    nxt = np.roll(points, -1, axis=0)
    gap = np.linalg.norm(nxt - points, axis=1)
    far = np.maximum(np.linalg.norm(points, axis=1), np.linalg.norm(nxt, axis=1))
    keep = gap < SEGMENT_SPACINGS * far * increment + REACH_MARGIN
    if not full:
        keep[-1] = False
    return points[keep], nxt[keep]


def _seen_from_stored(
    points: np.ndarray, stored: _Stored, sig_scan: Scan, sigma_range: float
) -> np.ndarray:
    """Which ``points`` (node frame, the stored sensor at the origin) the stored sensor could
    have seen: not behind the stored returns on their bearing (the farthest of the nearest
    beam and its two neighbours, so that a depth jump between beams hides nothing, plus
    :data:`REACH_MARGIN` and three range sigmas)."""
    m = stored.ranges.size
    bearing = np.arctan2(points[:, 1], points[:, 0])
    idx = np.rint(np.mod(bearing - sig_scan.angle_min, TWO_PI) / sig_scan.angle_increment)
    idx = idx.astype(np.intp)
    if stored.full:
        near = np.stack([(idx - 1) % m, idx % m, (idx + 1) % m])
    else:
        near = np.clip(np.stack([idx - 1, idx, idx + 1]), 0, m - 1)
    # A beam with no return saw free space to its end: nothing there is hidden.
    reach = np.where(stored.hit[near], stored.ranges[near], np.inf).max(axis=0)
    return np.hypot(points[:, 0], points[:, 1]) <= reach + REACH_MARGIN + 3.0 * sigma_range


def heading_start(
    obs_ranges: np.ndarray,
    obs_angles: np.ndarray,
    stored_ranges: np.ndarray,
    stored_angles: np.ndarray,
    heading: float,
    sigma_heading: float,
) -> float:
    """The heading offset the scan fit starts from (see the module docstring, "Start"): of
    the grid ``k sigma_heading / HEADING_STEPS`` for ``|k| <= HEADING_WINDOW HEADING_STEPS``,
    the one at which the arrival's range profile (clipped ranges ``obs_ranges`` at robot-frame
    ``obs_angles``, a full turn, read at ``stored_angles - heading - offset`` by periodic
    linear interpolation) is closest to ``stored_ranges`` in ``sum min(|log ratio|,
    PROFILE_CAP)``; the smaller offset among equals."""
    offsets, cost = _profile_costs(
        obs_ranges, obs_angles, stored_ranges, stored_angles, heading, sigma_heading
    )
    return float(offsets[int(np.argmin(cost))])


def _profile_costs(
    obs_ranges: np.ndarray,
    obs_angles: np.ndarray,
    stored_ranges: np.ndarray,
    stored_angles: np.ndarray,
    heading: float,
    sigma_heading: float,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`heading_start`'s grid of offsets (the smallest first) and the profile distance
    at each."""
    span = round(HEADING_WINDOW * HEADING_STEPS)
    k = np.arange(-span, span + 1)
    offsets = k[np.argsort(np.abs(k), kind="stable")] * (sigma_heading / HEADING_STEPS)
    where = stored_angles[None, :] - (heading + offsets)[:, None]
    read = np.interp(where.ravel(), obs_angles, obs_ranges, period=TWO_PI).reshape(where.shape)
    ratio = np.log(np.maximum(read, PROFILE_FLOOR) / np.maximum(stored_ranges, PROFILE_FLOOR))
    return offsets, np.minimum(np.abs(ratio), PROFILE_CAP).sum(axis=1)


def profile_distances(
    obs_scan: Scan, headings: Sequence[float], sig_scan: Scan, sigma_heading: float = 0.05
) -> np.ndarray | None:
    """How far the arrival's range profile is from the stored scan's near each of
    ``headings`` (the least of :func:`heading_start`'s distances over its window, ``sum
    min(|log ratio|, PROFILE_CAP)`` over the stored beams): a cheap rank of the headings a
    scan test could be asked at, the true one nearest where a place's scan is its own.
    ``None`` unless both are full turns."""
    if not _full_turn(obs_scan):
        return None
    stored = _stored(sig_scan)
    if not stored.full:
        return None
    orr, oa = _clipped(obs_scan, "obs_scan"), _beam_angles(obs_scan)
    return np.array(
        [
            _profile_costs(orr, oa, stored.ranges, stored.angles, h, sigma_heading)[1].min()
            for h in headings
        ]
    )


def _check_parameters(
    sigma_range: float, sigma_offset: float, sigma_heading: float, trim: float, outliers: float
) -> None:
    """:func:`scan_test`'s parameters, or an :class:`AssociationError` naming the bad one."""
    for name, value in (
        ("sigma_range", sigma_range),
        ("sigma_offset", sigma_offset),
        ("sigma_heading", sigma_heading),
    ):
        if not (math.isfinite(value) and value > 0.0):
            raise AssociationError(f"{name}: must be finite and > 0, got {value!r}")
    if not 0.0 <= trim < 0.5:
        raise AssociationError(f"trim: must be in [0, 0.5), got {trim!r}")
    if not (0.0 <= outliers and trim + outliers < 0.5):
        raise AssociationError(
            f"outliers: must be >= 0 with trim + outliers < 0.5, got {outliers!r} (trim {trim!r})"
        )


def scan_test(
    obs_scan: Scan,
    heading: float,
    sig_scan: Scan,
    sigma_range: float,
    *,
    sigma_offset: float = SCAN_SIGMA_OFFSET,
    sigma_heading: float = 0.05,
    trim: float = SCAN_TRIM,
    outliers: float = 0.0,
    iterations: int | None = None,
    heading_search: bool = True,
    accept: float | None = None,
    visibility: bool = False,
) -> ScanTest:
    """Compare an arrival scan with a node's stored scan under a hypothesised heading.

    Parameters
    ----------
    obs_scan
        The arrival scan, robot frame.
    heading
        Hypothesised robot heading in the node frame (radians), e.g. ``Alignment.heading``.
    sig_scan
        The node's stored scan, node frame.
    sigma_range
        Range noise of one beam (metres).
    sigma_offset
        Prior standard deviation of the position offset between the two sensor poses (metres;
        about the cell size of the map the GVG was extracted from).
    sigma_heading
        Prior standard deviation of the heading error of ``heading`` (radians).
    trim
        Fraction of residuals (those that fit worst) left out, in ``[0, 0.5)``.
    outliers
        Expected share of residuals that are not the sensor's noise at all (beams that hit
        moving obstacles in either scan, :func:`clutter_outliers`): that share is left out as
        well, and the kept residuals are the smallest of the ``n (1 - outliers)`` clean ones,
        whose trimmed moments give the p-value.
    iterations
        Gauss-Newton rounds at most (each re-associates and re-trims); fewer once a round
        moves the offset by less than ``CONVERGED_M`` and ``CONVERGED_RAD``. ``None``:
        :data:`SCAN_ITERATIONS`, or :data:`APART_ITERATIONS` with ``visibility``.
    heading_search
        Start the fit from :func:`heading_start`'s offset (full-turn scans only) rather than
        from the hypothesised heading itself.
    accept
        Stop as soon as the p-value at the current offset exceeds this (the returned test is
        that round's): for a caller that only asks whether the scan fails, a test already
        passing at a round is not refitted (the fit would only lower the statistic).
        ``None``: every round.
    visibility
        Leave out the arrival returns that the stored sensor could not have seen: behind
        the stored return on their bearing from it, test free space along each sensor's
        rays, and start a failing fit again (see the module docstring, "Stops apart").

    Returns
    -------
    ScanTest
        See the module docstring for what ``p_value`` is.
    """
    _check_parameters(sigma_range, sigma_offset, sigma_heading, trim, outliers)
    drop = trim + outliers
    stored = _stored(sig_scan)
    sr, sa, s_hit, s_full, q = stored.ranges, stored.angles, stored.hit, stored.full, stored.q
    orr, oa = _clipped(obs_scan, "obs_scan"), _beam_angles(obs_scan)
    o_hit = orr < obs_scan.max_range * (1.0 - 1e-9)
    o_full = _full_turn(obs_scan)
    if q.shape[0] < MIN_BEAMS or np.count_nonzero(o_hit) < MIN_BEAMS:
        return ScanTest(1.0, 0.0, 0, 0, (0.0, 0.0, 0.0))
    surf, reach, tree = stored.surface, stored.reach, stored.tree
    p_robot = _points(orr, oa, o_hit)
    o_miss_angles, s_miss_angles = oa[~o_hit], sa[~s_hit]
    sigma_free = math.sqrt(2.0) * sigma_range
    floor2 = (FLOOR * sigma_range) ** 2
    prior_info = np.diag([sigma_offset**-2, sigma_offset**-2, sigma_heading**-2])
    if visibility:  # (the surfaces do not move with the offset: once per test)
        s_seg = _segments(q, sig_scan.angle_increment, s_full)
        o_seg = _segments(p_robot, obs_scan.angle_increment, o_full)
    d = np.zeros(3)
    if heading_search and o_full and s_full:
        d[2] = heading_start(orr, oa, sr, sa, heading, sigma_heading)

    def residuals(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Normalised residuals and their Jacobian (rows: points, then free-space beams)."""
        th = heading + d[2]
        c, s = math.cos(th), math.sin(th)
        w = p_robot @ np.array([[c, s], [-s, c]])  # rotated into the node frame
        if visibility:
            w, free_apart = _apart(
                w, d, th, stored, sig_scan, obs_scan, orr, o_hit, sigma_range, s_seg, o_seg
            )
        dist, nearest = tree.query(w + d[:2])
        n = surf.normals[nearest]
        rel = w + d[:2] - surf.anchors[nearest]
        e = np.sum(n * rel, axis=1)
        # Off the end of the stored surface (a wall across an arm the stored scan saw open,
        # whose points lie on the extension of a corner's line): the excess distance counts.
        e = np.copysign(np.hypot(e, np.maximum(dist - reach[nearest], 0.0)), e)
        along = n[:, 0] * rel[:, 1] - n[:, 1] * rel[:, 0]
        u = w / np.maximum(np.linalg.norm(w, axis=1), 1e-12)[:, None]
        line_var = surf.offset_var[nearest] + surf.slope_var[nearest] * along**2
        sig = np.sqrt(sigma_range**2 * (np.sum(n * u, 1) ** 2 + line_var) + floor2)
        jac = np.stack([n[:, 0], n[:, 1], n[:, 0] * -w[:, 1] + n[:, 1] * w[:, 0]], axis=1)
        # Free space: no return on one side, a clear return on the other.
        if visibility:
            free = free_apart
        else:
            free = np.concatenate(
                [
                    _colocated_conflicts(sig_scan, sr, s_hit, s_full, o_miss_angles + th),
                    _colocated_conflicts(obs_scan, orr, o_hit, o_full, s_miss_angles - th),
                ]
            )
        free = free[free > 0.0]
        z = np.concatenate([e / sig, free / sigma_free])
        jac = np.vstack([jac / sig[:, None], np.zeros((free.size, 3))])
        return z, jac

    def verdict(z: np.ndarray, d: np.ndarray) -> ScanTest:
        """The test at offset ``d`` with its residuals ``z``."""
        n = z.size
        kept = n - math.floor(drop * n)
        stat = float(np.sum(np.sort(z * z)[:kept]) + d @ prior_info @ d)
        # The kept residuals are the smallest of the clean ones (n (1 - outliers) of them).
        clean = n * (1.0 - outliers)
        mean1, var1 = _trimmed_moments(max(0.0, 1.0 - kept / clean) if outliers else trim)
        mean, var = clean * mean1, clean * var1
        scale, dof = var / (2.0 * mean), 2.0 * mean * mean / var
        p = chi2_sf(stat / scale, dof)
        return ScanTest(p, stat, n, kept, (float(d[0]), float(d[1]), float(d[2])))

    if iterations is None:
        iterations = APART_ITERATIONS if visibility else SCAN_ITERATIONS

    def fit(d: np.ndarray) -> ScanTest:
        return _gauss_newton(residuals, verdict, d, prior_info, drop, iterations, accept)

    best = fit(d)
    if visibility and best.p_value < APART_RETRY:
        # Stops metres apart: nearest-point association from the meet point can settle in a
        # wrong minimum. Start again from the offset around it that fits best as it stands
        # (one evaluation each), and keep the lesser misfit (prior included).
        starts = [
            np.array([d[0] + dx * sigma_offset, d[1] + dy * sigma_offset, d[2]])
            for dx, dy in APART_STARTS
        ]
        misfit = [verdict(residuals(x)[0], x).statistic for x in starts]
        other = fit(starts[int(np.argmin(misfit))])
        if other.statistic < best.statistic:
            best = other
    return best


#: Harmonics of a full scan's range profile kept by :func:`scan_descriptor`.
DESCRIPTOR_HARMONICS = 16


def scan_descriptor(scan: Scan) -> np.ndarray | None:
    """A rotation-invariant summary of a full-turn scan, for ranking which mapped places an
    arrival may be: the magnitudes of the first :data:`DESCRIPTOR_HARMONICS` Fourier
    harmonics of its range profile (ranges clipped to ``max_range``), over the beam count.
    Turning the robot shifts the profile cyclically, which changes only the phases. ``None``
    for a scan that is not a full turn (a shift is then no rotation) or has no beams.

    Only a ranking: the scan test decides (:meth:`hsslam.slam.association.Association.
    recognized`)."""
    ranges = np.asarray(scan.ranges, dtype=float)
    n = ranges.size
    if n == 0 or not _full_turn(scan):
        return None
    r = np.minimum(np.where(np.isfinite(ranges), ranges, scan.max_range), scan.max_range)
    return np.abs(np.fft.rfft(r))[:DESCRIPTOR_HARMONICS] / n


def scan_probability(
    obs_scan: Scan,
    heading: float,
    sig_scan: Scan,
    sigma_range: float,
    **kwargs: float | bool | None,
) -> float:
    """The p-value of :func:`scan_test` (same arguments): a probability in [0, 1]."""
    return scan_test(obs_scan, heading, sig_scan, sigma_range, **kwargs).p_value
