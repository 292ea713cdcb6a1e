"""HS-SLAM: traversal records in, a map (and, where the data leave it open, several) out.

:class:`HSSLAM` (:mod:`hsslam.slam.facade`) composes the parts; a map hypothesis
(:class:`MapHypothesis`) is a value that forks cheaply, so that several interpretations of
the data can be alive at once (:mod:`hsslam.slam.tracker`). ``docs/architecture.md`` draws
the data flow.
"""

from hsslam.config import SLAMConfig, Strategy
from hsslam.slam.facade import HSSLAM, Observer
from hsslam.slam.hypothesis import MapHypothesis
from hsslam.slam.planarity import genus
from hsslam.slam.records import Calibration, FactorEntry, SLAMError, Visit
from hsslam.slam.report import NewPlaceStats, SLAMReport
from hsslam.slam.tracker import HypothesisStats

__all__ = [
    "HSSLAM",
    "Calibration",
    "FactorEntry",
    "HypothesisStats",
    "MapHypothesis",
    "NewPlaceStats",
    "Observer",
    "SLAMConfig",
    "SLAMError",
    "SLAMReport",
    "Strategy",
    "Visit",
    "genus",
]
