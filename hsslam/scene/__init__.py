"""A live run's scene for Foxglove, written into ``run.mcap`` beside the ``/hsslam/*`` records.

The world's grid, the true GVG, the robot's true and estimated poses, its scans and the
SLAM's map graph with its ellipses, as Foxglove's own message types (``foxglove-sdk``,
protobuf-encoded, each channel carrying the type's schema); topics, frames and time stamps
in :mod:`hsslam.scene.writer`. The ``foxglove`` extra is optional and imported lazily: without
it :func:`open_scene` says so once in the log and the run log has the hsslam channels only.

:class:`SimClock` (simulated time: distance driven over speed) needs no extra; a live run
stamps its whole log with it.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Any

from hsslam.scene.clock import SimClock

if TYPE_CHECKING:
    from hsslam.gvg.graph import GVG
    from hsslam.logs import RunLogWriter
    from hsslam.scene.writer import SceneWriter
    from hsslam.world.grid import OccupancyGrid

logger = logging.getLogger(__name__)


def foxglove_available() -> bool:
    """Whether ``foxglove-sdk`` (the ``foxglove`` extra) can be imported."""
    try:
        import foxglove.messages  # noqa: F401
    except ImportError:
        return False
    return True


def open_scene(
    log: RunLogWriter,
    clock: SimClock,
    world: OccupancyGrid,
    gvg: GVG,
    slam: Any,
    **options: Any,
) -> SceneWriter | None:
    """A :class:`hsslam.scene.writer.SceneWriter` on ``log``, or ``None`` (said once in the
    log, as a warning) when ``foxglove-sdk`` is not installed. ``options`` go to the writer."""
    if not foxglove_available():
        logger.warning(
            "foxglove-sdk is not installed (pip install 'hsslam[foxglove]'): %s gets the "
            "hsslam channels only, no Foxglove scene",
            log.path.name,
        )
        return None
    from hsslam.scene.writer import SceneWriter

    return SceneWriter(log, clock, world, gvg, slam, **options)


__all__ = ["SimClock", "foxglove_available", "open_scene"]
