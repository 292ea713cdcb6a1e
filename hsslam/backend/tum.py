"""TUM trajectory export: ``timestamp x y z qx qy qz qw``, one pose a line.

A planar pose (x, y, theta) becomes z = 0 and the unit quaternion of a rotation by theta
about the z axis, (0, 0, sin(theta/2), cos(theta/2)). This is what evo's ``tum`` reader
expects: 8 space-separated columns, no trailing separator.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from hsslam.errors import BackendError


def tum_line(timestamp: float, x: float, y: float, theta: float) -> str:
    """Format one TUM row for a planar pose (metres, radians) at ``timestamp`` (seconds)."""
    half = 0.5 * theta
    cols = (timestamp, x, y, 0.0, 0.0, 0.0, math.sin(half), math.cos(half))
    return " ".join(repr(float(c)) for c in cols)


def write_tum(
    path: str | Path, poses: np.ndarray, timestamps: Sequence[float] | np.ndarray
) -> None:
    """Write an (N, 3) array of world poses (x, y, theta) with N timestamps (seconds) to
    ``path``."""
    poses = np.asarray(poses, dtype=float)
    stamps = np.asarray(timestamps, dtype=float)
    if stamps.shape != (len(poses),):
        raise BackendError(
            f"timestamps: expected {len(poses)} values (one per node), got shape {stamps.shape}"
        )
    if not np.all(np.isfinite(stamps)):
        raise BackendError("timestamps: must be finite")
    lines = [tum_line(t, *p) for t, p in zip(stamps, poses, strict=True)]
    path = Path(path)
    try:
        path.write_text("".join(line + "\n" for line in lines), encoding="utf-8")
    except OSError as exc:
        raise BackendError(f"{path}: cannot write TUM file ({exc})") from None
