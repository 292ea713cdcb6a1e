"""The hyper-symmetric world generator: a rough city grid like Fig. 9 of the paper.

The world (world frame, metres; the grid's origin is ``(0, 0, 0)``, so cell ``(r, c)`` has
its centre at ``resolution * (c + 0.5, r + 0.5)``) is a square of rock with a lattice of
streets cut into it:

- ``kx`` vertical and ``ky`` horizontal streets, ``street_width`` m wide, evenly spaced; the
  first and last of each run along the outer wall, so the streets form a ring road around the
  blocks and every street ends in a T junction on it. Street intersections become the GVG meet
  nodes (a + junction is degree 4, a T on the ring degree 3; the four ring corners are bends,
  not nodes).
- **Rough walls**: every block wall recedes into its block by a random, smooth amount in
  ``[0, roughness]`` m (random values every ``roughness_scale`` m, linearly interpolated), so
  the clear street width is never below ``street_width`` and the topology of the corridors is
  the lattice's. The recess fades to zero near each intersection so that a junction stays one
  meet point rather than splitting into two close degree-3 points; the GVG extractor is
  expected to prune the ripples elsewhere.
- **Merged blocks**: some interior street segments are removed (two blocks become one), and
  some interior intersections are removed with their four segments (a 2x2 merge), giving the
  loops in the loop of different sizes of Fig. 1b. A segment is removed only when both of its
  intersections keep degree >= 3, which also keeps the free space one connected region (any
  finite part of the lattice cut off from the ring would have a corner node of degree <= 2).
- **Dead ends**: some blocks get one alley, ``street_width`` wide, from the middle of one of
  their walls 30-50 % of the way into the block and ending in a half disc; each adds a T meet
  node on the street and a degree-1 boundary node at the centre of the half disc.
- The ring road's outer corners are rounded (radius ``street_width`` about the block corner)
  so that the bend has no GVG spur.

The lattice (``kx``, ``ky``) is chosen so that the expected number of meet nodes,
``#intersections of degree >= 3 + #alleys``, is the closest to ``nodes``.

Two options choose the kind of world (the defaults, ``blocks="varied"`` and
``layout="grid"``, are the world described above, bit for bit):

- ``blocks="identical"``: every block is a copy of one rough block, so crossings of a kind
  give the same scan up to sensor noise (the paper's "sensor data similar with each other").
  The street pitch is a whole number of cells (``floor`` of the even spacing, the lattice
  centred in the world), and a wall's recess is a function of the position *relative to its
  segment* (in cells from the segment's first street), from one set of noise knots per side
  and street direction shared by every segment; alleys sit at the middle of their wall,
  ``mean(ALLEY_DEPTH)`` of the block deep, with one set of wall knots for all alleys (an alley
  into the block above a street is the mirror image of one into the block below). Merged
  blocks and removed intersections are rock bounded by these same walls. The layout's random
  draws are unchanged, so a seed gives the same merges and alley blocks in both kinds.
- ``layout="sparse"``: a street network with few loops, fitting the paper's about 240 nodes in
  3.7 km x 3.7 km: a uniform random spanning tree of a square ``k x k`` lattice (Wilson's
  algorithm), plus ``round(chord_fraction * (k^2 - 1))`` other lattice segments, chosen at
  random, as chords (each closes one loop; the default ``chord_fraction = 0.02``, about one loop
  per 50 tree segments, gives 9 loops at ``k = 21``: loops inside the tree for loop closure to
  matter, few enough that breadth-first exploration keeps a small frontier). Degree-2
  intersections are bends or straight runs, not GVG nodes; degree-1 intersections are dead
  ends, closed by a half disc about the intersection (a GVG boundary node there), and every
  bend's outer wall is rounded like the ring road's corners. About 55 % of a uniform spanning
  tree's vertices have a degree other than 2, so ``k`` is chosen among a few around
  ``sqrt(nodes / 0.55)`` as the one whose drawn network's node count (meet + dead ends) is the
  closest to ``nodes`` (at the default 3700 m / 240: ``k = 21``, 235-263 nodes for seeds 0-2).
  There is no ring road, and ``merge_fraction``, ``merge2x2_fraction`` and
  ``dead_end_fraction`` are not used.

Generation is two steps: :func:`hse_layout` draws the plan (cheap, a few milliseconds: the
street lines, removed segments and alleys, with the expected GVG counts and node positions)
and :func:`render_hse` rasterises it; :func:`hse` does both. Randomness: the layout draws
from ``SeedSequence(seed).spawn(2)[0]`` and the wall roughness from ``[1]``, so the same seed
gives the same grid bit for bit, and the layout alone never needs the raster.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from hsslam.errors import WorldError
from hsslam.world.grid import MAX_RESOLUTION, MIN_RESOLUTION, OccupancyGrid
from hsslam.world.mapio import DEFAULT_MAX_CELLS

MIN_NODES = 4
MIN_STREET_CELLS = 6.0  # streets must be this many cells wide for the GVG to be resolvable
#: The largest world a side (cells): one whose grid ``load_map`` can read back (its default
#: limit of 60 M cells); 20 000 a side would take 400 M cells and gigabytes before the GVG.
MAX_CELLS_PER_SIDE = math.isqrt(DEFAULT_MAX_CELLS)
MIN_BLOCK_STREETS = 2.0  # a block must be at least this many street widths across
ALLEY_BLOCK_STREETS = 4.0  # blocks narrower than this many street widths get no alley
ALLEY_DEPTH = (0.3, 0.5)  # alley depth as a fraction of the block
ALLEY_JITTER = 0.1  # alley offset from the wall's middle, fraction of the block

BLOCKS = ("varied", "identical")
LAYOUTS = ("grid", "sparse")
CHORD_FRACTION = 0.02  # sparse layout: loops per lattice vertex (about 1 per 28 GVG nodes)

# ----------------------------------------------------------------------------------------
# validation


def _choice(name: str, value: object, allowed: tuple[str, ...]) -> str:
    if value not in allowed:
        options = " or ".join(repr(a) for a in allowed)
        raise WorldError(f"hse: option '{name}' must be {options}, got {value!r}")
    return str(value)


def _number(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise WorldError(f"hse: option '{name}' must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise WorldError(f"hse: option '{name}' must be finite, got {value!r}")
    return v


def _positive(name: str, value: object) -> float:
    v = _number(name, value)
    if v <= 0:
        raise WorldError(f"hse: option '{name}' must be > 0, got {value!r}")
    return v


def _fraction(name: str, value: object, high: float) -> float:
    v = _number(name, value)
    if not 0 <= v <= high:
        raise WorldError(f"hse: option '{name}' must be in [0, {high}], got {value!r}")
    return v


def _integer(name: str, value: object, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise WorldError(f"hse: option '{name}' must be an integer, got {value!r}")
    if int(value) < low:
        raise WorldError(f"hse: option '{name}' must be >= {low}, got {value!r}")
    return int(value)


# ----------------------------------------------------------------------------------------
# the layout


@dataclass(frozen=True)
class Alley:
    """A dead-end alley leaving a street into a block.

    Attributes
    ----------
    vertical
        False: the alley leaves a horizontal street (and runs along y); True: a vertical one.
    street
        Index of that street (into ``HSELayout.ys`` for horizontal, ``xs`` for vertical).
    segment
        Index of the street segment it leaves from.
    along
        Coordinate of the alley's centre line along the street (x for a horizontal street),
        metres.
    end
        Cross coordinate (y for a horizontal street) of the centre of the alley's end half
        disc, metres: the GVG boundary node.
    """

    vertical: bool
    street: int
    segment: int
    along: float
    end: float


@dataclass(frozen=True, eq=False)
class HSELayout:
    """The plan of a hyper-symmetric world (all lengths in metres, world frame).

    Attributes
    ----------
    size_m
        Side of the square world.
    resolution
        Cell size of the rendered grid, metres per cell.
    seed
        The seed it was drawn from (the roughness of :func:`render_hse` uses it too).
    street_width
        Minimum clear width of every street and alley.
    roughness
        Largest recess of a wall into its block.
    roughness_scale
        Spacing of the random recess values along a wall.
    wall
        Distance from the world's edge to the outer wall of the ring road.
    xs, ys
        Centre-line coordinates of the vertical (``(kx,)``) and horizontal (``(ky,)``)
        streets.
    h_present
        ``(ky, kx - 1)``: whether horizontal street ``j`` is open between ``xs[i]`` and
        ``xs[i + 1]``.
    v_present
        ``(kx, ky - 1)``: whether vertical street ``i`` is open between ``ys[j]`` and
        ``ys[j + 1]``.
    alleys
        The dead ends (alleys; the ``sparse`` layout's other dead ends are its degree-1
        intersections).
    blocks
        ``"varied"`` or ``"identical"`` (see the module docstring).
    layout
        ``"grid"`` or ``"sparse"`` (see the module docstring).
    """

    size_m: float
    resolution: float
    seed: int
    street_width: float
    roughness: float
    roughness_scale: float
    wall: float
    xs: np.ndarray
    ys: np.ndarray
    h_present: np.ndarray
    v_present: np.ndarray
    alleys: tuple[Alley, ...]
    blocks: str = "varied"
    layout: str = "grid"

    @property
    def lattice(self) -> tuple[int, int]:
        """``(kx, ky)``: numbers of vertical and horizontal streets."""
        return len(self.xs), len(self.ys)

    @property
    def pitch(self) -> tuple[float, float]:
        """Mean street centre-line spacing ``(along x, along y)``, metres (single spacings
        differ from it by up to one cell, as centre lines sit on cell centres)."""
        kx, ky = self.lattice
        return float(self.xs[-1] - self.xs[0]) / (kx - 1), float(self.ys[-1] - self.ys[0]) / (
            ky - 1
        )

    @property
    def block(self) -> tuple[float, float]:
        """Nominal block size ``(x, y)`` between street walls, metres (before roughness)."""
        px, py = self.pitch
        return px - self.street_width, py - self.street_width

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)`` of the rendered grid."""
        n = _cells_per_side(self.size_m, self.resolution)
        return n, n

    @property
    def degree(self) -> np.ndarray:
        """``(ky, kx)`` number of open street segments at each intersection ``(j, i)``."""
        return _degree(self.h_present, self.v_present)

    @property
    def merged_segments(self) -> int:
        """Number of street segments removed (single merges and 2x2 merges)."""
        return int((~self.h_present).sum() + (~self.v_present).sum())

    @property
    def removed_intersections(self) -> int:
        """Number of intersections removed by 2x2 merges."""
        return int((self.degree == 0).sum())

    def _alley_points(self, end: bool) -> np.ndarray:
        pts = []
        for a in self.alleys:
            street = self.xs[a.street] if a.vertical else self.ys[a.street]
            cross = a.end if end else street
            pts.append((cross, a.along) if a.vertical else (a.along, cross))
        return np.array(pts, dtype=float).reshape(-1, 2)

    @property
    def meet_xy(self) -> np.ndarray:
        """``(M, 2)`` expected meet-node positions: intersections of degree >= 3 (row-major,
        lowest y first) and then the alley junctions."""
        j, i = np.nonzero(self.degree >= 3)
        lattice = np.stack([self.xs[i], self.ys[j]], axis=1)
        return np.concatenate([lattice, self._alley_points(end=False)])

    @property
    def boundary_xy(self) -> np.ndarray:
        """``(B, 2)`` expected boundary-node positions: the dead-end intersections of degree 1
        (row-major, lowest y first; the ``sparse`` layout's leaves) and then the centres of
        the alleys' end discs."""
        j, i = np.nonzero(self.degree == 1)
        ends = np.stack([self.xs[i], self.ys[j]], axis=1).astype(float)
        return np.concatenate([ends, self._alley_points(end=True)])

    @property
    def expected_meet_nodes(self) -> int:
        """Expected number of GVG meet nodes (degree >= 3)."""
        return int((self.degree >= 3).sum()) + len(self.alleys)

    @property
    def expected_boundary_nodes(self) -> int:
        """Expected number of GVG boundary nodes (degree 1): one per dead-end intersection
        and one per alley."""
        return int((self.degree == 1).sum()) + len(self.alleys)

    @property
    def expected_edges(self) -> int:
        """Expected number of GVG edges: open segments, less one per bend (degree-2
        intersection, the two segments are one edge), plus two per alley (it splits a
        segment and adds its own edge)."""
        bends = int((self.degree == 2).sum())
        return int(self.h_present.sum() + self.v_present.sum()) - bends + 2 * len(self.alleys)

    @property
    def expected_faces(self) -> int:
        """Expected number of bounded faces of the GVG (its cycle rank ``E - V + 1``): one
        per block or merged block; below ``(kx - 1) * (ky - 1)`` when blocks are merged."""
        v = self.expected_meet_nodes + self.expected_boundary_nodes
        return self.expected_edges - v + 1


def _snap(value: np.ndarray | float, resolution: float) -> np.ndarray:
    """The nearest cell centre. Centre lines on cell centres make every street an odd number
    of cells wide, so that its one-pixel skeleton (the GVG) runs exactly on the centre line
    instead of half a cell to one side."""
    return (np.floor(np.asarray(value) / resolution) + 0.5) * resolution


def _degree(h: np.ndarray, v: np.ndarray) -> np.ndarray:
    deg = np.zeros((h.shape[0], v.shape[0]), dtype=np.int64)
    deg[:, :-1] += h
    deg[:, 1:] += h
    deg[:-1, :] += v.T
    deg[1:, :] += v.T
    return deg


def _cells_per_side(size_m: float, resolution: float) -> int:
    return math.ceil(size_m / resolution - 1e-9)


def _wall(roughness: float, resolution: float) -> float:
    # Thick enough that the ring road's outer wall keeps solid rock behind its deepest recess.
    return roughness + max(8.0, 4.0 * resolution)


def _planned_meet(kx: int, ky: int, merge2x2: float, dead_end: float) -> int:
    removed = round(merge2x2 * max(kx - 2, 0) * max(ky - 2, 0)) if min(kx, ky) >= 5 else 0
    alleys = round(dead_end * (kx - 1) * (ky - 1))
    return kx * ky - 4 - removed + alleys


def _choose_lattice(nodes: int, merge2x2: float, dead_end: float) -> tuple[int, int]:
    """The ``(kx, ky)`` (differing by at most one) whose planned meet count is closest to
    ``nodes``; ties go to the squarer, then the smaller lattice."""
    best: tuple[int, int, int, int] | None = None
    k_max = max(3, math.isqrt(nodes) + 3)
    for kx in range(2, 2 * k_max):
        for ky in (kx, kx + 1):
            error = abs(_planned_meet(kx, ky, merge2x2, dead_end) - nodes)
            key = (error, ky - kx, kx * ky, kx)
            if best is None or key < best:
                best = key
    assert best is not None
    kx, ky = best[3], best[3] + best[1]
    return kx, ky


def _remove_intersections(
    rng: np.random.Generator, deg: np.ndarray, h: np.ndarray, v: np.ndarray, count: int
) -> None:
    """2x2 merges: remove ``count`` interior intersections whose four neighbours keep
    degree >= 3 (in place)."""
    ky, kx = deg.shape
    cand = [(j, i) for j in range(2, ky - 2) for i in range(2, kx - 2)]
    done = 0
    for idx in rng.permutation(len(cand)):
        if done == count:
            break
        j, i = cand[idx]
        neighbours = ((j, i - 1), (j, i + 1), (j - 1, i), (j + 1, i))
        if deg[j, i] != 4 or any(deg[n] < 4 for n in neighbours):
            continue
        h[j, i - 1] = h[j, i] = False
        v[i, j - 1] = v[i, j] = False
        deg[j, i] = 0
        for n in neighbours:
            deg[n] -= 1
        done += 1


def _remove_segments(
    rng: np.random.Generator, deg: np.ndarray, h: np.ndarray, v: np.ndarray, count: int
) -> None:
    """Single merges: remove ``count`` interior segments whose two ends keep degree >= 3."""
    ky, kx = deg.shape
    cand = [(False, j, i) for j in range(1, ky - 1) for i in range(kx - 1)]
    cand += [(True, i, j) for i in range(1, kx - 1) for j in range(ky - 1)]
    done = 0
    for idx in rng.permutation(len(cand)):
        if done == count:
            break
        vertical, street, seg = cand[idx]
        present, ends = (
            (v, ((seg, street), (seg + 1, street)))
            if vertical
            else (h, ((street, seg), (street, seg + 1)))
        )
        if not present[street, seg] or any(deg[e] < 4 for e in ends):
            continue
        present[street, seg] = False
        for e in ends:
            deg[e] -= 1
        done += 1


def _place_alleys(
    rng: np.random.Generator,
    xs: np.ndarray,
    ys: np.ndarray,
    h: np.ndarray,
    v: np.ndarray,
    street_width: float,
    res: float,
    count: int,
    identical: bool = False,
) -> tuple[Alley, ...]:
    """One alley in each of ``count`` random blocks, from a random open wall, at most one
    per segment (two alleys facing each other across a street would make one + junction).

    ``identical``: every alley at the middle of its wall and ``mean(ALLEY_DEPTH)`` of the
    block deep, placed in whole cells from its street's and segment's centre lines (so all
    are copies); the random draws are the same, so the same seed picks the same blocks and
    walls as the varied world."""
    hw = street_width / 2
    px, py = (xs[-1] - xs[0]) / (len(xs) - 1), (ys[-1] - ys[0]) / (len(ys) - 1)
    block_x, block_y = px - street_width, py - street_width
    used: set[tuple[bool, int, int]] = set()
    alleys: list[Alley] = []
    nbx, nby = len(xs) - 1, len(ys) - 1
    for b in rng.permutation(nbx * nby):
        if len(alleys) == count:
            break
        bj, bi = divmod(int(b), nbx)
        # (vertical street?, street, segment, direction into the block)
        sides = (
            (False, bj, bi, 1),
            (False, bj + 1, bi, -1),
            (True, bi, bj, 1),
            (True, bi + 1, bj, -1),
        )
        depth_frac = rng.uniform(*ALLEY_DEPTH)
        jitter = rng.uniform(-ALLEY_JITTER, ALLEY_JITTER)
        for s in rng.permutation(4):
            vertical, street, seg, sign = sides[s]
            present = v if vertical else h
            along_c, cross_c = (ys, xs) if vertical else (xs, ys)
            depth_block, along_block = (block_x, block_y) if vertical else (block_y, block_x)
            if not present[street, seg] or (vertical, street, seg) in used:
                continue
            if depth_block < ALLEY_BLOCK_STREETS * street_width:
                continue
            if identical:
                offset = round(0.5 * (along_c[seg + 1] - along_c[seg]) / res) * res
                reach = round((hw + sum(ALLEY_DEPTH) / 2 * depth_block) / res) * res
                along = along_c[seg] + offset
                end = cross_c[street] + sign * reach
            else:
                along = _snap(0.5 * (along_c[seg] + along_c[seg + 1]) + jitter * along_block, res)
                end = _snap(cross_c[street] + sign * (hw + depth_frac * depth_block), res)
            alleys.append(Alley(vertical, street, seg, float(along), float(end)))
            used.add((vertical, street, seg))
            break
    return tuple(alleys)


def _street_lines(
    start: float, span: float, k: int, resolution: float, identical: bool
) -> np.ndarray:
    """Centre lines of ``k`` streets from ``start`` over ``span`` metres, on cell centres.
    Varied: each snapped from the even spacing (spacings differ by up to a cell).
    Identical: one pitch of whole cells (``floor`` of the even one, so the lattice never
    grows), the lattice centred in the span, so every segment covers the same cells
    relative to its first street."""
    if not identical:
        return _snap(start + np.linspace(0.0, span, k), resolution)
    pitch = math.floor(span / (k - 1) / resolution + 1e-9) * resolution if k > 1 else 0.0
    first = _snap(start + 0.5 * (span - (k - 1) * pitch), resolution)
    return first + pitch * np.arange(k)


def _uniform_spanning_tree(
    rng: np.random.Generator, kx: int, ky: int
) -> tuple[np.ndarray, np.ndarray]:
    """A uniform random spanning tree of the ``kx`` x ``ky`` lattice (Wilson's algorithm:
    loop-erased random walks from each vertex, in a random order, to the tree so far), as
    ``(h_present, v_present)``."""
    n = kx * ky
    in_tree = np.zeros(n, dtype=bool)
    nxt = np.full(n, -1, dtype=np.int64)
    order = rng.permutation(n)
    in_tree[order[0]] = True
    steps = iter(())
    for start in order[1:]:
        u = int(start)
        while not in_tree[u]:
            j, i = divmod(u, kx)
            nbrs = [w for w, ok in ((u - 1, i > 0), (u + 1, i < kx - 1),
                                    (u - kx, j > 0), (u + kx, j < ky - 1)) if ok]  # fmt: skip
            r = next(steps, None)
            if r is None:  # draw the walk's choices in batches (one generator call each)
                steps = iter(rng.random(4096).tolist())
                r = next(steps)
            nxt[u] = nbrs[int(r * len(nbrs))]
            u = int(nxt[u])
        u = int(start)
        while not in_tree[u]:  # the walk's last exits trace its loop erasure
            in_tree[u] = True
            u = int(nxt[u])
    h = np.zeros((ky, kx - 1), dtype=bool)
    v = np.zeros((kx, ky - 1), dtype=bool)
    for u in order[1:]:
        a, b = sorted((int(u), int(nxt[u])))
        (ja, ia) = divmod(a, kx)
        if b == a + 1:
            h[ja, ia] = True
        else:
            v[ia, ja] = True
    return h, v


def _sparse_streets(
    rng: np.random.Generator, kx: int, ky: int, chord_fraction: float
) -> tuple[np.ndarray, np.ndarray]:
    """The sparse layout's streets: a uniform spanning tree plus
    ``round(chord_fraction * (kx * ky - 1))`` random other lattice segments (the loops)."""
    h, v = _uniform_spanning_tree(rng, kx, ky)
    free = [(False, j, i) for j, i in zip(*np.nonzero(~h), strict=True)]
    free += [(True, i, j) for i, j in zip(*np.nonzero(~v), strict=True)]
    chords = min(round(chord_fraction * (kx * ky - 1)), len(free))
    for idx in rng.permutation(len(free))[:chords]:
        vertical, a, b = free[idx]
        (v if vertical else h)[a, b] = True
    return h, v


def _sparse_nodes(h: np.ndarray, v: np.ndarray) -> int:
    deg = _degree(h, v)
    return int(((deg >= 3) | (deg == 1)).sum())


def _choose_sparse_lattice(nodes: int, seed: int, chord_fraction: float) -> int:
    """The square lattice side ``k`` whose sparse streets, drawn from ``seed`` exactly as
    :func:`hse_layout` will, have the closest GVG node count (meet + dead ends) to
    ``nodes``; ties go to the smaller lattice. A uniform spanning tree of a lattice has
    about 55 % of its vertices of degree other than 2 (29 % leaves, 22 % of degree 3, 4 % of
    degree 4), so only a few ``k`` around ``sqrt(nodes / 0.55)`` are tried."""
    guess = math.sqrt(nodes / 0.55)
    best: tuple[int, int] | None = None
    for k in range(max(2, math.floor(0.8 * guess)), math.ceil(1.2 * guess) + 2):
        rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(2)[0])
        key = (abs(_sparse_nodes(*_sparse_streets(rng, k, k, chord_fraction)) - nodes), k)
        if best is None or key < best:
            best = key
    assert best is not None
    return best[1]


def hse_layout(
    size_m: float = 3700.0,
    nodes: int = 240,
    seed: int = 0,
    resolution: float = 2.0,
    *,
    street_width: float = 24.0,
    pitch_m: float | None = None,
    roughness: float = 6.0,
    roughness_scale: float = 16.0,
    merge_fraction: float = 0.05,
    merge2x2_fraction: float = 0.03,
    dead_end_fraction: float = 0.08,
    blocks: str = "varied",
    layout: str = "grid",
    chord_fraction: float = CHORD_FRACTION,
) -> HSELayout:
    """Draw the plan of a hyper-symmetric world without rasterising it.

    Parameters
    ----------
    size_m
        Side of the square world, metres.
    nodes
        Requested number of GVG meet nodes (degree >= 3); the lattice is chosen so the
        expected count is the closest to it (``>= 4``). Not used when ``pitch_m`` is given.
    seed
        Seed of the random layout and roughness (``>= 0``).
    resolution
        Grid cell size, metres per cell; ``street_width`` must span at least 6 cells.
    street_width
        Minimum clear width of streets and alleys, metres.
    pitch_m
        Street centre-line spacing, metres; ``None`` chooses it from ``nodes`` and
        ``size_m``. When given, the lattice is square with the spacing closest to it.
    roughness
        Largest recess of a block wall into its block, metres (``0`` for straight walls, at
        most ``street_width``).
    roughness_scale
        Distance between the random recess values along a wall, metres (the correlation
        length of the roughness).
    merge_fraction
        Fraction of the interior street segments removed (two blocks merged), ``[0, 0.5]``.
    merge2x2_fraction
        Fraction of the interior intersections removed with their four segments (2x2 block
        merges), ``[0, 0.25]``.
    dead_end_fraction
        Fraction of the blocks that get a dead-end alley, ``[0, 1]``.
    blocks
        ``"varied"`` (default: every wall its own roughness) or ``"identical"`` (every
        block a copy of one rough block; see the module docstring).
    layout
        ``"grid"`` (default: the street lattice with merges and alleys) or ``"sparse"`` (a
        spanning tree of the lattice plus a few chords; ``merge_fraction``,
        ``merge2x2_fraction`` and ``dead_end_fraction`` are not used).
    chord_fraction
        ``sparse`` only: chords (loops) per lattice vertex, ``[0, 1]`` (default 0.02).

    Returns
    -------
    HSELayout
        The plan, with its expected GVG counts and node positions.

    Raises
    ------
    WorldError
        For an invalid option or a world too small for the requested lattice.
    """
    size_m = _positive("size_m", size_m)
    nodes = _integer("nodes", nodes, MIN_NODES)
    seed = _integer("seed", seed, 0)
    resolution = _positive("resolution", resolution)
    if not MIN_RESOLUTION <= resolution <= MAX_RESOLUTION:
        raise WorldError(
            f"hse: option 'resolution': {resolution:g}: must be in [{MIN_RESOLUTION:g}, "
            f"{MAX_RESOLUTION:g}] metres per cell (hsslam.world.grid)"
        )
    street_width = _positive("street_width", street_width)
    roughness = _number("roughness", roughness)
    if not 0 <= roughness <= street_width:
        raise WorldError(
            f"hse: option 'roughness' must be in [0, street_width={street_width}], got {roughness}"
        )
    roughness_scale = _positive("roughness_scale", roughness_scale)
    merge_fraction = _fraction("merge_fraction", merge_fraction, 0.5)
    merge2x2_fraction = _fraction("merge2x2_fraction", merge2x2_fraction, 0.25)
    dead_end_fraction = _fraction("dead_end_fraction", dead_end_fraction, 1.0)
    blocks = _choice("blocks", blocks, BLOCKS)
    layout = _choice("layout", layout, LAYOUTS)
    chord_fraction = _fraction("chord_fraction", chord_fraction, 1.0)
    if street_width / resolution < MIN_STREET_CELLS:
        raise WorldError(
            f"hse: option 'resolution'={resolution} gives streets {street_width / resolution:.3g}"
            f" cells wide (street_width={street_width}); at least {MIN_STREET_CELLS:g} needed"
        )
    if size_m / resolution > MAX_CELLS_PER_SIDE:  # before ceil: 1e308 / 2 has no int
        raise WorldError(
            f"hse: option 'size_m'={size_m:g} at resolution {resolution:g} gives "
            f"{size_m / resolution:.4g} cells a side; at most {MAX_CELLS_PER_SIDE} "
            f"({DEFAULT_MAX_CELLS} cells, the largest map load_map reads); refused before "
            "allocating"
        )
    wall = _wall(roughness, resolution)
    span = size_m - 2 * wall - street_width  # first to last street centre line
    sparse, identical = layout == "sparse", blocks == "identical"
    if pitch_m is None and sparse:
        kx = ky = _choose_sparse_lattice(nodes, seed, chord_fraction)
    elif pitch_m is None:
        kx, ky = _choose_lattice(nodes, merge2x2_fraction, dead_end_fraction)
    else:
        pitch_m = _positive("pitch_m", pitch_m)
        kx = ky = max(2, round(span / pitch_m) + 1)
    min_pitch = (MIN_BLOCK_STREETS + 1) * street_width
    if span / (max(kx, ky) - 1) < min_pitch:
        raise WorldError(
            f"hse: option 'size_m'={size_m} is too small for a {kx} x {ky} street lattice"
            f" (nodes={nodes}): blocks need a pitch of at least {min_pitch:g} m"
        )
    hw = street_width / 2
    xs = _street_lines(wall + hw, span, kx, resolution, identical)
    ys = _street_lines(wall + hw, span, ky, resolution, identical)

    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(2)[0])
    if sparse:
        h, v = _sparse_streets(rng, kx, ky, chord_fraction)
        alleys: tuple[Alley, ...] = ()
    else:
        h, v, alleys = _grid_streets(
            rng, xs, ys, street_width, resolution, identical,
            merge_fraction, merge2x2_fraction, dead_end_fraction,
        )  # fmt: skip
    for arr in (xs, ys, h, v):
        arr.setflags(write=False)
    return HSELayout(size_m, resolution, seed, street_width, roughness, roughness_scale,
                     wall, xs, ys, h, v, alleys, blocks, layout)  # fmt: skip


def _grid_streets(
    rng: np.random.Generator,
    xs: np.ndarray,
    ys: np.ndarray,
    street_width: float,
    resolution: float,
    identical: bool,
    merge_fraction: float,
    merge2x2_fraction: float,
    dead_end_fraction: float,
) -> tuple[np.ndarray, np.ndarray, tuple[Alley, ...]]:
    """The grid layout's streets: the full lattice less the merges, and its alleys."""
    kx, ky = len(xs), len(ys)
    h = np.ones((ky, kx - 1), dtype=bool)
    v = np.ones((kx, ky - 1), dtype=bool)
    deg = _degree(h, v)
    interior_nodes = max(kx - 2, 0) * max(ky - 2, 0)
    _remove_intersections(rng, deg, h, v, round(merge2x2_fraction * interior_nodes))
    interior_segments = (ky - 2) * (kx - 1) + (kx - 2) * (ky - 1)
    _remove_segments(rng, deg, h, v, round(merge_fraction * interior_segments))
    n_alleys = round(dead_end_fraction * (kx - 1) * (ky - 1))
    alleys = _place_alleys(rng, xs, ys, h, v, street_width, resolution, n_alleys, identical)
    return h, v, alleys


# ----------------------------------------------------------------------------------------
# rendering


def _smooth_noise(rng: np.random.Generator, shape: tuple[int, ...], coords: np.ndarray,
                  scale: float) -> np.ndarray:  # fmt: skip
    """Random values in [0, 1] every ``scale`` m along ``coords``, linearly interpolated:
    ``shape + coords.shape``."""
    pos = coords / scale
    i0 = np.floor(pos).astype(np.int64)
    frac = pos - i0
    knots = rng.random((*shape, int(i0.max()) + 2))
    return knots[..., i0] * (1.0 - frac) + knots[..., i0 + 1] * frac


def _periodic_noise(
    rng: np.random.Generator, coords: np.ndarray, lines: np.ndarray, scale: float
) -> np.ndarray:
    """Identical blocks: :func:`_smooth_noise` of the position relative to the segment, in
    whole cells: ``(2, len(coords))``, the same knots for every segment of a run of streets
    (``lines`` evenly spaced by a whole number of cells)."""
    res = float(coords[1] - coords[0])
    pitch = round(float(lines[1] - lines[0]) / res) if len(lines) > 1 else len(coords)
    rel = ((np.arange(len(coords)) - int(lines[0] // res)) % pitch) * res
    return _smooth_noise(rng, (2,), rel, scale)


def _fade(distance: np.ndarray, start: float, length: float) -> np.ndarray:
    """0 below ``start``, rising linearly to 1 over ``length``."""
    return np.clip((distance - start) / length, 0.0, 1.0)


def _render_streets(
    free: np.ndarray,
    coords: np.ndarray,
    along_c: np.ndarray,
    cross_c: np.ndarray,
    present: np.ndarray,
    alleys: list[Alley],
    layout: HSELayout,
    rng: np.random.Generator,
) -> None:
    """Cut the streets that run along axis 1 of ``free`` (indexed ``[cross, along]``);
    ``alleys`` are those leaving these streets."""
    hw, a = layout.street_width / 2, layout.roughness
    n = len(coords)
    # Each open segment spans its two intersections' squares too.
    streets, segs = np.nonzero(present)
    start = np.searchsorted(coords, along_c[segs] - hw)
    stop = np.searchsorted(coords, along_c[segs + 1] + hw)
    diff = np.zeros((len(cross_c), n + 1), dtype=np.int64)
    np.add.at(diff, (streets, start), 1)
    np.add.at(diff, (streets, stop), -1)
    covered = np.cumsum(diff[:, :n], axis=1) > 0
    # Straight walls at junctions and alley mouths keep each junction one meet point.
    to_junction = np.abs(coords[:, None] - along_c[None, :]).min(axis=1)
    fade = np.repeat(_fade(to_junction, hw + a, layout.roughness_scale)[None], len(cross_c), 0)
    for alley in alleys:
        mouth = _fade(np.abs(coords - alley.along), hw + a, layout.roughness_scale)
        np.minimum(fade[alley.street], mouth, out=fade[alley.street])
    if layout.blocks == "identical":
        noise = np.broadcast_to(
            _periodic_noise(rng, coords, along_c, layout.roughness_scale), (len(cross_c), 2, n)
        )
    else:
        noise = _smooth_noise(rng, (len(cross_c), 2), coords, layout.roughness_scale)
    recess = a * fade[:, None, :] * noise
    for j, c in enumerate(cross_c):
        r0, r1 = np.searchsorted(coords, (c - hw - a, c + hw + a))
        y = coords[r0:r1, None]
        band = (y > c - hw - recess[j, 0]) & (y < c + hw + recess[j, 1]) & covered[j]
        free[r0:r1] |= band


def _render_alley(
    free: np.ndarray,
    coords: np.ndarray,
    street: float,
    alley: Alley,
    layout: HSELayout,
    rng: np.random.Generator,
    knots: np.ndarray | None = None,
) -> None:
    """Cut one alley into ``free`` indexed ``[cross, along]`` of its street. ``knots``
    (``(2, K)``, identical blocks): the walls' noise as a function of the depth from the
    street's centre line, the same for every alley; ``None``: drawn from ``rng`` along the
    world coordinate."""
    hw, a, scale = layout.street_width / 2, layout.roughness, layout.roughness_scale
    sign = 1.0 if alley.end > street else -1.0
    lo, hi = sorted((street, alley.end + sign * hw))
    r0, r1 = np.searchsorted(coords, (lo, hi))
    c0, c1 = np.searchsorted(coords, (alley.along - hw - a, alley.along + hw + a))
    y = coords[r0:r1, None]
    x = coords[None, c0:c1]
    depth = sign * (y - street)  # from the street centre line into the block
    reach = sign * (alley.end - street)
    fade = _fade(depth, hw + a, scale) * _fade(reach - depth, 0.0, scale)
    if knots is None:
        noise = _smooth_noise(rng, (2,), coords[r0:r1], scale)
    else:
        pos = np.round(np.abs(depth[:, 0]) / layout.resolution) * layout.resolution / scale
        i0 = np.floor(pos).astype(np.int64)
        noise = knots[:, i0] * (1.0 - (pos - i0)) + knots[:, i0 + 1] * (pos - i0)
    recess = a * fade[None] * noise[..., None]
    dx = x - alley.along
    shaft = (dx > -hw - recess[0]) & (dx < hw + recess[1]) & (depth >= 0) & (depth <= reach)
    cap = np.hypot(dx, y - alley.end) < hw
    free[r0:r1, c0:c1] |= shaft | cap


def _shape_corners_and_ends(free: np.ndarray, coords: np.ndarray, layout: HSELayout) -> None:
    """Round the outer wall of every bend (degree-2 intersection of two perpendicular
    segments; in the grid layout the ring road's four corners) with radius ``street_width``
    about the block corner, and end every dead-end intersection (degree 1) in a half disc
    about the intersection: no GVG spur into a corner, one boundary node at a dead end."""
    sw = layout.street_width
    hw = sw / 2
    h, v = layout.h_present, layout.v_present
    kx, ky = layout.lattice
    deg = layout.degree
    for j, i in zip(*np.nonzero((deg == 1) | (deg == 2)), strict=True):
        right, left = bool(i < kx - 1 and h[j, i]), bool(i > 0 and h[j, i - 1])
        up, down = bool(j < ky - 1 and v[i, j]), bool(j > 0 and v[i, j - 1])
        cx, cy = layout.xs[i], layout.ys[j]
        r0, r1 = np.searchsorted(coords, (cy - hw, cy + hw))
        c0, c1 = np.searchsorted(coords, (cx - hw, cx + hw))
        dy, dx = coords[r0:r1, None] - cy, coords[None, c0:c1] - cx
        if deg[j, i] == 1:
            ex, ey = int(right) - int(left), int(up) - int(down)
            shaft = (ex * dx + ey * dy >= 0) & (np.abs(ey * dx - ex * dy) < hw)
            free[r0:r1, c0:c1] = shaft | (np.hypot(dx, dy) < hw)
        elif (right or left) and (up or down):
            sx, sy = (1.0 if right else -1.0), (1.0 if up else -1.0)
            free[r0:r1, c0:c1] = np.hypot(dy - sy * hw, dx - sx * hw) < sw


def render_hse(layout: HSELayout) -> OccupancyGrid:
    """Rasterise a layout (walls roughened from the layout's seed) into an occupancy grid.

    Raises
    ------
    WorldError
        If the free space is not one connected region (a bug guard; the layout rules make
        it connected).
    """
    n = layout.shape[0]
    coords = (np.arange(n) + 0.5) * layout.resolution
    rng = np.random.default_rng(np.random.SeedSequence(layout.seed).spawn(2)[1])
    free = np.zeros((n, n), dtype=bool)  # [row = y, col = x]
    h_alleys = [a for a in layout.alleys if not a.vertical]
    v_alleys = [a for a in layout.alleys if a.vertical]
    _render_streets(free, coords, layout.xs, layout.ys, layout.h_present, h_alleys, layout, rng)
    _render_streets(free.T, coords, layout.ys, layout.xs, layout.v_present, v_alleys, layout, rng)
    knots = None
    if layout.blocks == "identical":
        knots = rng.random((2, int(max(layout.pitch) / layout.roughness_scale) + 2))
    for alley in layout.alleys:
        if alley.vertical:
            street = float(layout.xs[alley.street])
            _render_alley(free.T, coords, street, alley, layout, rng, knots)
        else:
            _render_alley(free, coords, float(layout.ys[alley.street]), alley, layout, rng, knots)
    _shape_corners_and_ends(free, coords, layout)
    _, components = ndimage.label(free)
    if components != 1:
        raise WorldError(f"hse: seed {layout.seed} gave {components} free regions, expected 1")
    return OccupancyGrid.from_free_mask(free, layout.resolution)


def hse(
    size_m: float = 3700.0,
    nodes: int = 240,
    seed: int = 0,
    resolution: float = 2.0,
    *,
    street_width: float = 24.0,
    pitch_m: float | None = None,
    roughness: float = 6.0,
    roughness_scale: float = 16.0,
    merge_fraction: float = 0.05,
    merge2x2_fraction: float = 0.03,
    dead_end_fraction: float = 0.08,
    blocks: str = "varied",
    layout: str = "grid",
    chord_fraction: float = CHORD_FRACTION,
) -> OccupancyGrid:
    """A semi-unstructured hyper-symmetric world: a rough city grid (the paper's Fig. 9).

    Parameters
    ----------
    size_m, nodes, seed, resolution, street_width, pitch_m, roughness, roughness_scale, \
merge_fraction, merge2x2_fraction, dead_end_fraction, blocks, layout, chord_fraction
        As in :func:`hse_layout` (lengths in metres, ``resolution`` in metres per cell).

    Returns
    -------
    OccupancyGrid
        Free streets in occupied rock, origin ``(0, 0, 0)``, ``ceil(size_m / resolution)``
        cells a side. ``hse_layout`` with the same arguments describes it (street lines,
        expected GVG node counts and positions).

    Raises
    ------
    WorldError
        For an invalid option or a world too small for the requested lattice.
    """
    plan = hse_layout(
        size_m,
        nodes,
        seed,
        resolution,
        street_width=street_width,
        pitch_m=pitch_m,
        roughness=roughness,
        roughness_scale=roughness_scale,
        merge_fraction=merge_fraction,
        merge2x2_fraction=merge2x2_fraction,
        dead_end_fraction=dead_end_fraction,
        blocks=blocks,
        layout=layout,
        chord_fraction=chord_fraction,
    )
    return render_hse(plan)
