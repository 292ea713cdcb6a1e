"""Configuration of the SLAM pipeline (pydantic), loadable from YAML.

Derived defaults are filled in by :meth:`SLAMConfig.resolved_angle_tolerance` (from the
sensor's angular noise) and :meth:`SLAMConfig.resolved_closure_chi2` (from ``gamma_o``), and
the configuration actually used is written next to every result (``config.yaml``).
"""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from hsslam.errors import ConfigError


class Strategy(StrEnum):
    """Exploration strategy (see :mod:`hsslam.explore.strategies`): breadth-first per node
    (RNNA with path lengths tied within a quarter of the median edge and ties to the oldest
    open node; the paper's literal closest-open-node rule; or the slack-1.5 variant) or
    depth-first (classical stack backtracking, or to the nearest open node)."""

    RNNA = "rnna"
    RNNA_PAPER = "rnna_paper"
    RNNA_COMPACT = "rnna_compact"
    DFS = "dfs"
    DFS_NEAREST = "dfs_nearest"


class SLAMConfig(BaseModel):
    """Settings of :class:`hsslam.slam.HSSLAM`.

    Attributes
    ----------
    strategy
        ``rnna`` (the paper's robust node navigation), ``rnna_compact`` (RNNA that prefers the
        oldest of the nearly-closest open nodes), ``dfs`` (the paper's depth-first baseline)
        or ``dfs_nearest``.
    gamma_o
        Odometry-probability threshold: a candidate passes when the chi-square p-value (3 degrees
        of freedom) of its Mahalanobis distance exceeds it. 1e-6 (d2 < 30.7): at 20 % odometry
        uncertainty the gate's tails are heavier than chi-square, and with 1e-3 two of ten
        default worlds lost a true closure after ~800 arrivals and broke (seeds 4 and 6 of
        ``hsslam sweep --uncertainty 0.2 --strategy rnna --seeds 10``); the scan layer removes
        the wrong candidates the wider gate lets in.
    gamma_s
        Scan-probability threshold.
    angle_tolerance
        Largest edge-angle residual (radians) of the deterministic test; ``None`` derives it as
        ``angle_sigmas * sqrt(2) * sensor angle noise``.
    angle_sigmas
        Sigmas of angular noise allowed by the derived tolerance.
    scan_test
        Whether to run the scan layer at all.
    new_place_test
        Keep a hypothesis that passed every layer only when it explains the odometry better
        than a new place that looks the same would (:mod:`hsslam.associate.novelty`).
    new_place_min_tests
        Scan tests against certainly different places needed before the new-place test is
        used.
    far_scan_tests
        Such tests per arrival.
    calibration
        Re-calibrate odometry with the PC-method when RNNA completes a longer round trip.
    calibration_min_round_trips
        Round trips needed before the first calibration.
    calibration_noise_round_trips
        Round trips needed before the PC-method's random-error estimate (k_R, k_L) replaces
        the prior one; fewer give too noisy an estimate of a variance.
    closure_chi2
        Undo a closure when, once the graph is re-optimised, it has raised the graph's
        chi-square (twice gtsam's error) by more than this; ``None`` derives it as twice the
        odometry gate ``chi2.isf(gamma_o, 3)``. The gate tests the closure against the
        linearised prediction; this catches the closures that only fail once the nonlinear
        optimum moves.
    closure_iterations
        Extra iSAM2 updates after a loop closure, so that the estimate converges before the next
        association reads it.
    multi_hypothesis
        Keep every interpretation of an arrival that passed MLDA (several matches, or a match
        and a new place that looks the same) as a map hypothesis of its own, scored by its
        likelihood and pruned as evidence comes in (:mod:`hsslam.slam.tracker`). On by
        default: where scans tell places apart nothing forks and the run is the single rule's
        (default world, seeds 0-2 at u = 0.2: the same maps at the same cost); where they do
        not (identical blocks, warehouse032) it maps what the single rule breaks. Off: the
        single rule (the new-place test, then ``defer_ratio``).
    hypothesis_ratio
        Hypotheses less likely than the best by more than this factor are dropped (and an
        interpretation of one arrival is not kept when the best is this much likelier).
    max_hypotheses
        The most hypotheses alive at once; the least likely beyond it are dropped.
    separating_moves
        While several hypotheses are alive, drive (from a closed node) to the nearest place
        where the best and the runner-up disagree about an edge, instead of the strategy's
        next open node (:mod:`hsslam.slam.separation`).
    defer_ambiguous
        Single rule: when several hypotheses pass MLDA, take the likeliest if it is
        ``defer_ratio`` times likelier than the runner-up (otherwise the arrival becomes a
        new node, counted ``ambiguous``).
    defer_ratio
        Likelihood ratio at which the single rule takes the likeliest of several.
    relinearize_threshold, relinearize_skip
        iSAM2 relinearisation. The odometry gate reads marginals at iSAM2's linearisation
        point; with gtsam's defaults (0.1, every 10th update) that point lags the estimate
        after a closure or a re-calibration, the gate passes closures that the optimum then
        rejects, and true closures were lost (a 1500 m world at u = 0.1 with unknown
        systematic error: 24 % of associations correct with the defaults, 100 % with these).
    candidates
        ``open`` (open nodes with a compatible unexplored slot) or ``all`` (every mapped node:
        the naive variant the benchmarks compare against).
    batch_backend
        Re-optimise with batch Levenberg-Marquardt after each closure instead of iSAM2 (the
        naive variant).
    """

    model_config = ConfigDict(extra="forbid", frozen=True, use_enum_values=False)

    strategy: Strategy = Strategy.RNNA
    gamma_o: float = Field(1e-6, gt=0.0, lt=1.0)
    gamma_s: float = Field(0.001, ge=0.0, lt=1.0)
    angle_tolerance: float | None = Field(None, gt=0.0, lt=3.2)
    angle_sigmas: float = Field(4.0, gt=0.0)
    scan_test: bool = True
    new_place_test: bool = True
    new_place_min_tests: int = Field(10, ge=1)
    far_scan_tests: int = Field(3, ge=0)
    calibration: bool = True
    calibration_min_round_trips: int = Field(3, ge=1)
    calibration_noise_round_trips: int = Field(30, ge=2)
    closure_chi2: float | None = Field(None, gt=0.0)
    closure_iterations: int = Field(2, ge=0)
    multi_hypothesis: bool = True
    hypothesis_ratio: float = Field(1e4, gt=1.0)
    max_hypotheses: int = Field(8, ge=1)
    separating_moves: bool = True
    defer_ambiguous: bool = True
    defer_ratio: float = Field(100.0, gt=1.0)
    relinearize_threshold: float = Field(0.01, ge=0.0)
    relinearize_skip: int = Field(1, ge=1)
    candidates: Literal["open", "all"] = "open"
    batch_backend: bool = False

    @field_validator("gamma_o", "gamma_s", "angle_tolerance", "angle_sigmas", "closure_chi2")
    @classmethod
    def _finite(cls, value: float | None) -> float | None:
        if value is not None and value != value:  # NaN
            raise ValueError("must be a finite number")
        return value

    @classmethod
    def from_yaml(cls, path: str | Path) -> SLAMConfig:
        """Load from a YAML file (safe loader); unknown keys and bad values raise
        :class:`ConfigError` naming the file, the field and the value."""
        path = Path(path)
        if not path.is_file():
            raise ConfigError(f"{path}: config file not found")
        try:
            data = yaml.safe_load(path.read_text()) or {}
        except yaml.YAMLError as exc:
            raise ConfigError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
        if not isinstance(data, dict):
            raise ConfigError(f"{path}: expected a mapping of settings, got {type(data).__name__}")
        return cls.from_dict(data, source=str(path))

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, source: str = "config") -> SLAMConfig:
        """Validate a plain mapping; errors name ``source``, the field and the value."""
        try:
            return cls.model_validate(data)
        except ValidationError as exc:
            err = exc.errors()[0]
            field = ".".join(str(p) for p in err["loc"]) or "?"
            value = err.get("input")
            raise ConfigError(
                f"{source}: field '{field}': {err['msg'].lower()} (got {value!r})"
            ) from None

    def with_overrides(self, **overrides: Any) -> SLAMConfig:
        """A copy with some fields changed, validated."""
        data = self.model_dump()
        data.update({k: v for k, v in overrides.items() if v is not None})
        return SLAMConfig.from_dict(data)

    def to_yaml(self, path: str | Path) -> Path:
        """Write the configuration (plain YAML)."""
        path = Path(path)
        path.write_text(yaml.safe_dump(self.model_dump(mode="json"), sort_keys=False))
        return path

    def resolved_closure_chi2(self) -> float:
        """The largest chi-square increase a closure may cause (see ``closure_chi2``)."""
        if self.closure_chi2 is not None:
            return self.closure_chi2
        from scipy.stats import chi2

        return 2.0 * float(chi2.isf(self.gamma_o, 3))

    def resolved_angle_tolerance(self, sensor_angle_sigma: float) -> float:
        """The deterministic test's angle tolerance (radians) for a sensor's angular noise."""
        if self.angle_tolerance is not None:
            return self.angle_tolerance
        return max(self.angle_sigmas * 2**0.5 * sensor_angle_sigma, 1e-3)
