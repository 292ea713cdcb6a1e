"""Raster stage of GVG extraction: skeleton, clearance and obstacle distinctness per pixel.

Everything here works in *padded cell* coordinates: the free mask of the grid with a one-cell
obstacle border added on every side (so the outside of the map is an obstacle and no skeleton
pixel touches the array border). Cell ``(r, c)`` of the grid is padded cell ``(r + 1, c + 1)``.

The feature transform (``scipy.ndimage.distance_transform_edt(return_indices=True)``) gives, for
every cell, its nearest obstacle cell. A skeleton pixel lies on the GVG proper only when it is
equidistant to two *distinct* obstacles (``grad d_i != grad d_j``); on a pixel grid that shows as
a jump of the feature transform across the skeleton: some cell near the pixel has its nearest
obstacle in a very different direction. The *separation angle* of a pixel is the largest angle,
seen from the pixel, between its own nearest obstacle point and the nearest obstacle point of a
cell within :data:`RADIUS` cells or on a short walk (:data:`WALK` clearances) straight away
from its nearest obstacle, which crosses the medial axis where the skeleton runs off it. It is near pi between two facing walls, pi/2 on the bisector of
a concave corner, and small on the skeleton spurs that the ripples of a rough wall grow.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage as ndi
from skimage.morphology import skeletonize

#: Neighbourhood radius (cells) searched for a feature-transform jump around a skeleton pixel;
#: two cells, because a thinned skeleton may sit a cell off the exact medial axis.
RADIUS: int = 2

#: How far (in clearances of the pixel) the distinctness test walks away from the nearest
#: obstacle, and in how many samples.
WALK: float = 0.3
WALK_SAMPLES: int = 6


@dataclass(frozen=True, eq=False)
class SkeletonPixels:
    """The skeleton of the free space with per-pixel measurements.

    Attributes
    ----------
    mask
        ``(rows + 2, cols + 2)`` bool, the skeleton in padded cells.
    rc
        ``(P, 2)`` int, padded ``(row, col)`` of each skeleton pixel (row-major order).
    clearance
        ``(P,)`` distance in cells from the pixel centre to the nearest obstacle cell's edge
        (centre distance minus half a cell).
    angle
        ``(P,)`` separation angle in radians (see the module docstring).
    walk_angle
        ``(P,)`` the separation angle met walking up to :data:`WALK` clearances away from
        the nearest obstacle.
    """

    mask: np.ndarray
    rc: np.ndarray
    clearance: np.ndarray
    angle: np.ndarray
    walk_angle: np.ndarray

    def distinct(self, min_angle: float) -> np.ndarray:
        """``(P,)`` whether each pixel sees two distinct obstacles."""
        return np.maximum(self.angle, self.walk_angle) >= min_angle


def skeleton_pixels(free: np.ndarray) -> SkeletonPixels:
    """Skeletonise ``free`` (bool, unpadded) and measure each skeleton pixel.

    Unknown cells must already be False in ``free``: they count as obstacles.
    """
    padded = np.zeros((free.shape[0] + 2, free.shape[1] + 2), dtype=bool)
    padded[1:-1, 1:-1] = free
    # The feature transform alone is several times faster than distances plus features; the
    # distances are needed only on the skeleton, where they follow from the features.
    feat = ndi.distance_transform_edt(padded, return_distances=False, return_indices=True)
    skel = skeletonize(padded)
    rc = np.argwhere(skel)
    f0 = feat[:, rc[:, 0], rc[:, 1]].T.astype(float)
    v0 = f0 - rc
    dist = np.hypot(v0[:, 0], v0[:, 1])
    clearance = dist - 0.5
    cos_min = np.ones(len(rc))
    u0 = v0 / np.maximum(dist, 1e-9)[:, None]
    for dr in range(-RADIUS, RADIUS + 1):
        for dc in range(-RADIUS, RADIUS + 1):
            if dr == 0 and dc == 0:
                continue
            r = np.clip(rc[:, 0] + dr, 0, padded.shape[0] - 1)
            c = np.clip(rc[:, 1] + dc, 0, padded.shape[1] - 1)
            v = np.stack([feat[0, r, c], feat[1, r, c]], axis=1) - rc
            n = np.hypot(v[:, 0], v[:, 1])
            cos = (u0 * v).sum(axis=1) / np.maximum(n, 1e-9)
            np.minimum(cos_min, cos, out=cos_min)
    angle = np.arccos(np.clip(cos_min, -1.0, 1.0))
    # A thinned skeleton can run a few cells off the medial axis (near junctions of oblique
    # corridors it does by up to a fifth of the clearance), out of reach of the neighbourhood
    # test; so also walk away from the nearest obstacle, up to WALK clearances, and look at
    # the nearest obstacles of the cells passed: across the axis they lie on the far side,
    # almost opposite. Walking along a concave corner's bisector shows them at no more than
    # 90 + atan(WALK) = 107 degrees.
    steps = np.linspace(0.0, 1.0, WALK_SAMPLES + 1)[1:]
    reach = np.maximum(2.0, WALK * dist)
    cos_walk = np.ones(len(rc))
    for t in steps:
        q = np.rint(rc - u0 * (t * reach)[:, None]).astype(np.int64)
        r = np.clip(q[:, 0], 0, padded.shape[0] - 1)
        c = np.clip(q[:, 1], 0, padded.shape[1] - 1)
        v = np.stack([feat[0, r, c], feat[1, r, c]], axis=1) - rc
        n = np.hypot(v[:, 0], v[:, 1])
        cos = (u0 * v).sum(axis=1) / np.maximum(n, 1e-9)
        np.minimum(cos_walk, cos, out=cos_walk)
    walk_angle = np.arccos(np.clip(cos_walk, -1.0, 1.0))
    return SkeletonPixels(skel, rc, clearance, angle, walk_angle)
