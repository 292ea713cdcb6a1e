"""A live run's scene: its simulated clock (distance driven over speed)."""

from hsslam.scene.clock import SimClock

__all__ = ["SimClock"]
