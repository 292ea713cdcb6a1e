"""The exception hierarchy of hsslam.

Every error that bad input can cause derives from :class:`HSSLAMError`; the command line
turns one into a single line on stderr and a non-zero exit status. Messages name the file,
the field and the offending value wherever there is one.

Every public exception class of the package is defined here (and re-exported where it was
first defined, e.g. ``hsslam.eval.SweepError``), so that the bottom import layer owns the
whole tree and any layer can raise or catch any error without importing another layer. Only
private control-flow exceptions that never leave their module stay there
(``hsslam.backend.pose_graph._Indeterminate``, ``hsslam.logs.reader._Newer``). One exception
to the rule for now: ``hsslam.slam.SLAMError`` moves here with the SLAM's rewrite into a
package (``tests/test_layers.py`` lists it).
"""

from __future__ import annotations


class HSSLAMError(Exception):
    """Base class of all errors raised by hsslam for bad input or impossible requests."""


class MapError(HSSLAMError):
    """A map file (``map.yaml`` and its image) is missing, malformed or unusable."""


class WorldError(HSSLAMError):
    """A world cannot be generated or used (bad generator options, no free space, ...)."""


class GVGError(HSSLAMError):
    """The Generalized Voronoi Graph cannot be extracted or is unusable (empty, disconnected)."""


class RobotError(HSSLAMError):
    """Invalid robot parameters or an impossible command to the simulator."""


class LogError(HSSLAMError):
    """A run log is corrupt, truncated, of an unsupported schema version or of another world."""


class LogTruncatedError(LogError):
    """A run log ends in the middle of a record; the complete records before it were read."""


class BackendError(HSSLAMError):
    """Invalid input to the pose graph (bad covariance, unknown node, NaN motion, ...)."""


class CalibrationError(HSSLAMError):
    """The odometry calibration cannot run on the given data."""


class RoundTripError(CalibrationError):
    """One round trip of the PC-method cannot be used (bad arrays, no reversal, two different
    edges, an outlier closure). ``index`` is its position in the list given, ``reason`` a short
    tag (``"data"``, ``"reversal"``, ``"length"``, ``"outlier"``) so that a caller can drop it
    and go on without parsing the message."""

    def __init__(self, message: str, index: int, reason: str) -> None:
        super().__init__(message)
        self.index = index
        self.reason = reason


class AssociationError(HSSLAMError):
    """Invalid input to the data association (bad angles, degree mismatch, bad thresholds)."""


class ExploreError(HSSLAMError):
    """An impossible request to the map belief or an exploration strategy."""


class ConfigError(HSSLAMError):
    """An invalid configuration value or configuration file."""


class SLAMError(HSSLAMError):
    """The record stream cannot be interpreted (e.g. a traversal before the start)."""


class OutputError(HSSLAMError):
    """An output directory (``--out``) cannot be used: a file, a symbolic link, not
    writable, holding files that are not an earlier result of the command (see
    :mod:`hsslam.outdir`)."""


class SweepError(HSSLAMError):
    """A sweep cannot run: a table of another sweep, an executor that is missing or
    unreachable."""
