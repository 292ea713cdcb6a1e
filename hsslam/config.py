"""Configuration of the SLAM pipeline (pydantic), loadable from YAML, in sections.

``SLAMConfig`` has one section per part: ``exploration`` (the strategy and the separating
moves), ``association`` (MLDA's thresholds, the new-place test, the single and the
multi-hypothesis rules, the scan model), ``backend`` (closures, iSAM2, the factor floor),
``calibration`` (the PC-method's schedule), ``naive`` (the variants the benchmarks compare
against), ``injection`` (false closures forced on the SLAM, an experiment) and ``limits``
(when the pipeline stops a run; the SLAM does not read them).

Flat files (every setting at the top level, as hsslam wrote them before the sections, and as
the run log in ``data/`` holds them) still load: :func:`migrate_flat` moves each known flat key
into its section, so ``SLAMConfig(gamma_o=1e-4)`` and ``with_overrides(strategy="dfs")`` work
too. Errors name the sectioned field (``association.gamma_o``).

Bounds: every number must be finite (no NaN, no infinity), and each field states its range
where it is declared, with why; a value outside it is refused as ``FILE: field 'NAME': VALUE:
why``. The ranges are wide (the defaults sit well inside them) and exclude only values that
mean nothing physically or would run for ever.

Derived defaults are filled in by :meth:`SLAMConfig.resolved_angle_tolerance` (from the
sensor's angular noise) and :meth:`SLAMConfig.resolved_closure_chi2` (from ``gamma_o``), and
the configuration actually used is written next to every result (``config.yaml``).
"""

from __future__ import annotations

import reprlib
from enum import StrEnum
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from hsslam.errors import ConfigError
from hsslam.safeio import load_yaml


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


class _Section(BaseModel):
    # No float setting is meaningful as NaN or infinity (an infinite chi-square or ratio turns
    # its test off, and summary.json would write null for it): pydantic refuses both.
    model_config = ConfigDict(
        extra="forbid", frozen=True, use_enum_values=False, allow_inf_nan=False
    )


_SHORT = reprlib.Repr()  # keyword arguments only from Python 3.12
_SHORT.maxlevel, _SHORT.maxdict, _SHORT.maxlist, _SHORT.maxtuple = 2, 3, 3, 3
_SHORT.maxstring = _SHORT.maxother = 30


def _abridged(value: Any, limit: int = 40) -> str:
    """A short ``repr`` of ``value`` (nested and long values elided, at most ``limit``
    characters), so that an error stays one short line whatever the file held."""
    text = _SHORT.repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


class ExplorationConfig(_Section):
    """How the robot chooses its moves.

    Attributes
    ----------
    strategy
        ``rnna`` (breadth-first per node, ties between open nodes within a quarter of the
        median edge to the oldest), ``rnna_paper`` (the paper's literal closest open node),
        ``rnna_compact`` (slack 1.5), ``dfs`` (the paper's depth-first baseline) or
        ``dfs_nearest``.
    separating_moves
        While several map hypotheses are alive, drive (from a closed node) to the nearest
        place where the best and the runner-up disagree about an edge, instead of the
        strategy's next open node (:mod:`hsslam.slam.separation`).
    separation_rivals
        How many of the likeliest live hypotheses after the best the separating moves drive
        against (the nearest place where the best disagrees with any of them): 1, the
        runner-up only (the default).
    separation_target
        Which rivals: ``runner_up`` (the likeliest after the best, the default) or
        ``oldest`` (those that departed from the best earliest: the rivals of older
        decisions, which the bound crowds out first; :mod:`hsslam.slam.separation`).
    """

    strategy: Strategy = Strategy.RNNA
    separating_moves: bool = True
    # [1, 1000]: the live hypotheses are at most max_hypotheses (and the reserve).
    separation_rivals: int = Field(1, ge=1, le=1000)
    separation_target: Literal["runner_up", "oldest"] = "runner_up"


class AssociationConfig(_Section):
    """MLDA and what the SLAM makes of its result.

    Attributes
    ----------
    gamma_o
        Odometry-probability threshold: a candidate passes when the chi-square p-value (3
        degrees of freedom) of its Mahalanobis distance exceeds it. 1e-6 (d2 < 30.7): at 20 %
        odometry uncertainty the gate's tails are heavier than chi-square, and with 1e-3 two of
        ten default worlds lost a true closure after ~800 arrivals and broke (seeds 4 and 6 of
        ``hsslam sweep --uncertainty 0.2 --strategy rnna --seeds 10``); the scan layer removes
        the wrong candidates the wider gate lets in.
    gamma_s
        Scan-probability threshold.
    angle_tolerance
        Largest edge-angle residual (radians) of the deterministic test; ``None`` derives it
        as ``angle_sigmas * sqrt(2) * sensor angle noise``.
    angle_sigmas
        Sigmas of angular noise allowed by the derived tolerance.
    scan_test
        Whether to run the scan layer at all.
    scan_cells
        The scan test's range noise is the sensor's and this many map cells in quadrature:
        the simulated scan is cast on a grid, so a wall seen from two headings is sampled at
        different points of its cell staircase (on the 2 m default world, sensor noise alone
        rejects a third of true revisits).
    stop_sigma
        How far the robot stops from a meet point, 1 sigma per axis (metres; 0: on it, the
        paper's assumption). A property of the robot's node detection that its owner states,
        as the odometry's random-error coefficients: a map node is the meet point, so every
        odometry factor gains ``2 stop_sigma^2`` of position variance (a stop at either end;
        isotropic, so in any frame) and the scan test's offset prior widens to
        ``hypot(0.25, sqrt 2 stop_sigma)`` (two stops apart), and the PC-method trims the
        ends of its round trips by three sigma of a stop's radial offset (``3 sqrt 2
        stop_sigma``; :mod:`hsslam.calibrate.roundtrip`): a jittered round trip does not end in
        a turn of pi (the robot bends to its stop, turns back to the meet point and onto the
        way back), and the plain split rejects most such trips and is biased by the rest. The
        simulator's ``--stop-jitter`` is the truth; this is the SLAM's belief. Measured
        (varied world, u = 0.2, seed 0): at a jitter of 0.5 m and 1 m, 63.7 % and 78 % of the
        associations right without it (E_b estimated 0.84 and 0.89 for a true 1.0), 100 %
        and the map right with ``stop_sigma`` set to the jitter (E_b 1.008, 1.005). Above 0
        the scan test also leaves out what the stored stop could not have seen and tests free
        space along each sensor's own rays (:mod:`hsslam.associate.scan`, "Stops apart"):
        at 2 m, where two stops at a crossing are often metres apart, the varied world maps
        right on 10 of 10 sweep seeds with it and 0 of 7 without.
    scan_clutter
        The share of scan beams that moving obstacles may block (0: none, the paper's
        assumption), stated by the robot's owner as ``stop_sigma``: the scan test expects
        ``1 - (1 - scan_clutter)^2`` of its residuals to be outliers (a cluttered beam in
        either scan; :func:`hsslam.associate.scan.clutter_outliers`), leaves them out with its
        usual 5 % and takes the null from the clean ones. The simulator's ``--clutter`` is the
        truth.
    missed_nodes
        The probability that the robot drives through a meet point without detecting it (0:
        never, the paper's assumption), as its owner states it. A known move whose arrival
        does not fit (another degree, or an odometry innovation outside the gate) then forks
        the two ways a missed node explains it, each scored ``log(missed_nodes)``: the robot
        drove through the node undetected and stands at the one beyond, or the edge holds a
        node an earlier drive missed and the robot stands at it (a new node splitting the
        edge); :meth:`hsslam.slam.stepper.HypothesisStepper._missed`. The simulator's
        ``--missed-nodes`` is the truth.
    degree_errors
        The probability that the robot misreads one branch at an arrival (0: never, the
        paper's assumption), as its owner states it: a real branch not seen, or a false one
        seen. An arrival whose degree is one off a node's may then be that node: a known
        move so aligned, or a match whose scan passes (MLDA's deterministic layer offers
        such alignments, :func:`hsslam.associate.deterministic.misread_alignments`), scored
        ``log(degree_errors / 2)`` for the misread. What the map makes of it
        (:meth:`hsslam.slam.stepper.HypothesisStepper._settle_branches`): a branch seen where
        the node has no slot becomes an unexplored slot (false, the robot drives a short
        dead end, or does not see it again); an unexplored slot not seen at two visits in a
        row is dropped. The simulator's ``--degree-errors`` is the truth.
    new_place_test
        Keep a hypothesis that passed every layer only when it explains the odometry better
        than a new place that looks the same would (:mod:`hsslam.associate.novelty`).
    new_place_min_tests
        Scan tests against certainly different places needed before the new-place test is
        used.
    far_scan_tests
        Such tests per arrival.
    new_place_prior
        Multi-hypothesis: the density that scores "a new place" against a match's
        ``N(e; 0, S)``. ``edges``: the predictive density of the traversal's odometry learned
        from the edges driven so far, mixed with the place density
        (:class:`hsslam.associate.novelty.EdgePrior`); ``uniform``: the place density
        ``lambda`` alone (a new place anywhere in the map), which favours merging a new
        place with a look-alike by some 10 nats a move on a lattice.
    multi_hypothesis
        Keep every interpretation of an arrival that passed MLDA (several matches, or a match
        and a new place that looks the same) as a map hypothesis of its own, scored by its
        likelihood and pruned as evidence comes in (:mod:`hsslam.slam.tracker`). On by
        default: where scans tell places apart nothing forks and the run is the single rule's
        (default world, seeds 0-2 at u = 0.2: the same maps at the same cost); where they do
        not (identical blocks, warehouse032) it maps what the single rule breaks. Off: the
        single rule (the new-place test, then ``defer_ratio``).
    innovation_dof
        Multi-hypothesis: score an odometry innovation (match or known move) by a Student-t
        with this many degrees of freedom instead of a Gaussian (``None``, the default). True
        revisits' ``d2`` has heavier tails than chi-square(3) (identical blocks, u = 0.1: mean
        3.9, 7 % beyond the 95 % point) and 8 fits that mean; but measured on the identical
        world it was not better overall: with 8, 10/10, 9/10, 10/10 maps right at u = 0.02,
        0.05, 0.1 and 1 of 3 at 0.2, against 10/10, 10/10, 8/10 and 3 of 3 with the Gaussian.
    hypothesis_ratio
        Hypotheses less likely than the best by more than this factor are dropped (and an
        interpretation of one arrival is not kept when the best is this much likelier).
        1e6 (13.8 nats): a true closure after a long loop has a broad innovation and scores
        some 7 nats below "a new place" at an edge's typical odometry, which the later known
        moves win back at a nat or two each; at 1e4 the true hypothesis was pruned first
        (identical blocks u = 0.1 and 0.2: 4 of 5 failed seeds map right at 1e6; a bound of
        16 at 1e4 mapped 2 of 4).
    max_hypotheses
        The most hypotheses alive at once; the least likely beyond it are dropped. 16: on the
        identical-block world the 5 seeds (of 40, u = 0.02-0.2) that failed with 8 all failed
        the same way, the true hypothesis crowded out by 8 wrong ones within 9 nats after one
        unlikely arrival (a true revisit at d2 = 22.8, a closure of a long loop 7 nats below a
        new place); with 16 all 5 map right, at 1.4-2x the CPU of 8 there. (warehouse032,
        seeds 0-2 at u = 0.02-0.2: 7 of 12 with 16, 10 of 12 with 8; those failures are true
        revisits the true hypothesis misses itself, see ``scan_failure_floor``.) Where a
        repeated region is mapped onto its copy (warehouse032 at u = 0.2), the truth falls up
        to 33 nats behind for some 100 arrivals before topology settles it: ``hypothesis_ratio``
        1e16 with 32 here maps seeds 0-2 right (1 of 3 with the defaults, 0 of 3 with 1e16 and
        16), at some 4-6x the CPU on the identical-block world (one seed: 1376 s).
    revival_pool
        Multi-hypothesis: how many pruned hypotheses (by the ratio, the bound or a flag) are
        kept, latest first, to be revived when every live hypothesis is contradicted by an
        arrival (or flagged: a known move outside the gate, a scan that contradicts it where
        scans are unique, non-planarity): those pruned last are replayed through the
        traversals since, and if none of them survives, those pruned before them
        (:mod:`hsslam.slam.tracker`). A contradiction
        proves the live set wrong, so the interpretation must be among those dropped; without
        the pool such a run ends ``diverged``. 0 turns it off.
    reserve_lineages
        Multi-hypothesis: how many rivals of decisions that every kept hypothesis shares are
        kept alive beyond ``hypothesis_ratio`` and ``max_hypotheses`` (advanced and scored
        like the others, one per lineage; :mod:`hsslam.slam.tracker`, Reserve). Where a
        region is a copy of a mapped one, the hypothesis that takes the copy for a revisit
        earns each known move of the copy's edges, and the truth falls behind it for as long
        as the copies agree and is crowded out; kept, it comes back as best once they
        disagree. 0 (the default) turns it off. With 1: identical blocks at u = 0.2 map
        right on 10 of 10 of the sweep's seeds and 10 of 10 with ``--root-seed 1`` (9 and 9
        with 0: the copy traps of seed index 1 and of ``--root-seed 1``'s seed index 7 are
        mended), at 1.1x the wall time; but warehouse032 at u = 0.2 maps 2 of 3 (seed index 2
        lost, 54.7 % right; 3 of 3 with 0) and identical blocks at u = 0.3 lose seed indices
        0 and 2 (right with 0), so it is not the default. On more seeds it is a wash:
        identical blocks at u = 0.2 28 of 30 (three seed sets) against 27 of 30,
        warehouse032 at u = 0.2 7 of 10 against 6 of 10 (``--seeds 10``; each loses
        seeds the other maps). With 2 and ``reserve_ratio`` 1e100
        the copy traps were mended but as many runs lost (9 of 10; at u = 0.3 3 of 5 as
        with 0, two other seeds): old rivals held their slots for hundreds of arrivals, the
        runs' course changed, and each new loss was a truth crowded out by the bound among
        variants of recent decisions, 4.1 nats behind.
    diverse_bound
        Multi-hypothesis: the bound keeps the likeliest hypothesis of each departure from
        the best (the arrival at which it forked from the best, :func:`hsslam.slam.tracker.
        divergence`) before it fills the rest by score (:mod:`hsslam.slam.tracker`, Bound).
        Off by default: the ``max_hypotheses`` likeliest. Measured on warehouse032 at u = 0.2
        with ten seeds: 4 of 10 maps right against the defaults' 6 (the two seeds it was
        made for mended, four others lost: a truth that is a variant of the best's latest
        decision now gives its slot to the likeliest of an older departure).
    reserve_ratio
        Multi-hypothesis: a reserve lineage less likely than the best by more than this
        factor is dropped. 1e8 (18.4 nats, 100 times ``hypothesis_ratio``): kept by an oracle
        (a script that never dropped it), the truth of the copy trap on the identical blocks
        at u = 0.2 fell at most 15 nats behind before it was best again; a rival that is
        wrong falls further within a few arrivals and leaves (with 1e100 one stayed 400
        arrivals, 215 nats behind). (On warehouse032 at u = 0.3 the oracle's truth fell 96
        nats behind: beyond this ratio, and not mended.)
    scan_near_miss
        Multi-hypothesis: where places look alike (a look-alike rate above 0), a match that
        passed the odometry and failed the scan test with ``p_scan`` above this fraction of
        ``gamma_s`` is still an interpretation, scored down by ``log(p_scan / gamma_s)``
        (1 turns this off; :meth:`hsslam.slam.association.Association.interpretations`).
    scan_failure_floor
        Multi-hypothesis, where places look alike (``f`` above 0): a match that passed the
        odometry and failed the scan test by more than the near-miss margin is still an
        interpretation, and a known move whose scan fails is scored the same way, at the
        likelihood ratio of a clear failure, ``log(gamma_s / (1 - f))`` (the same place fails
        the test with probability ``gamma_s``, another place with ``1 - f``): a failed scan
        is evidence against a revisit, not a veto. On warehouse032 every traced failure
        without it was a true revisit whose scan failed (p = 2e-10, p = 0), which left "a new
        place" the only interpretation: a duplicate node nothing later could undo. On by
        default: warehouse032 (the sweep's seeds 0-2, u = 0.02-0.2) maps right on 10 of 12
        with it (all 9 at u = 0.02-0.1), 7 of 12 without (an earlier version); identical
        blocks 10 of 10 at each of u = 0.02, 0.05, 0.1, 0.2 with it, as without. Where scans are
        unique (``f = 0``) it does nothing. False: a failed scan rules a match out.
    doubt_unique_scans
        Multi-hypothesis. By default a match whose scan passed is doubted (scored with the
        upper bound of the look-alike rate ``f``,
        :attr:`~hsslam.associate.novelty.NewPlaceModel.look_alike_upper`, with "a new place"
        kept beside it) only while neither a look-alike has been seen nor scans are shown
        unique (:attr:`~hsslam.associate.novelty.NewPlaceModel.unique`: ``f``'s upper bound at
        most 3 %, 76 tests without a pass); once they are, the interpretations that took a new
        place beside a passing scan are dropped (the place was the mapped one). True: doubt
        also after scans are shown unique, as long as no look-alike has been seen (the
        earlier rule for u = 0.3 on identical blocks; the varied 100-node world at u = 0.2
        forks 297 times and drives 711 arrivals with it (an earlier version), where doubting
        until shown unique forks 113 times and drives 482). False: the default.
    exclusion
        Multi-hypothesis. After every closure and known move, re-evaluate under the
        hypothesis' current posterior whether two of its map nodes stand on one place, and
        charge ``log(1 - P)`` for each pair (at least ``log 1e-4``;
        :func:`~hsslam.associate.novelty.coincidence_terms`), replacing what the pair was
        charged before. A new place's vacancy is charged once, when the place is made, and a
        duplicate of a true revisit after a long loop is made where its position relative to
        the mapped place is uncertain by the loop's error: it pays a few hundredths of a
        nat, and nothing later. Its region's later loops tie it to the mapped one, and
        re-evaluated, each duplicate pair costs up to 9.2 nats: two-sided evidence against
        duplicates where the scans cannot give it.
    repeat_odometry
        Multi-hypothesis, with ``repeat_credit``: a continuation's odometry is predicted by
        its counterpart's too. Where the robot left a node that looks like mapped node ``X``
        through the edge whose counterpart at ``X`` it has driven, that drive's edge-frame
        odometry predicts this one's (``N(edge; edge_X, C + C_X)``), and the continuation's
        credit is the copy's whole likelihood ratio, ``log((1 - rho) + rho r / f)`` with
        ``r`` that density over the new place's edge-prior density (the scan's credit alone
        is ``r = 1``). Why: in a copy trap the hypothesis that took the copy for the block
        drives the block's edges as known moves, whose odometry its map predicts to a few
        centimetres, while the truth maps the copy's places scored by the edge prior (every
        edge of the world): 2-5 nats a move (warehouse032 u = 0.2, sweep seed index 1, 1e16
        and 32 alive: 63 nats in 26 arrivals, the truth dropped 37 behind). A copy predicts
        its own edges as well as the block does.
    look_alike_score
        Multi-hypothesis. Which estimate of the look-alike rate ``f`` scores a scan that
        passes (``-log f``, a match's and a known move's) once a look-alike has been seen:
        ``lower``, its one-sided 90 % lower bound (the new-place test's, which may only
        reject a match where look-alikes are shown common), or ``mean``, its posterior mean
        under Jeffreys' prior, ``(passes + 1/2) / (tests + 1)``
        (:attr:`~hsslam.associate.novelty.NewPlaceModel.look_alike_mean`): the probability
        that the next other place passes, which is what the likelihood ratio needs. The
        lower bound is low while few tests stand behind it (one pass in 20 makes it 0.005,
        the mean 0.07), and every passing scan then earns ``-log f`` 2.6 nats too much: a
        false match of warehouse032 (u = 0.2, sweep seed index 9, traversal 62) gained 5.3
        nats from its scan with ``f`` 0.005, and the truth never caught up before the ratio
        dropped it. The new-place test keeps the lower bound either way.
    repeat_credit
        Multi-hypothesis, where places look alike: a new place whose scan passes the test
        against the neighbour of the mapped node its previous place looked like (the world
        repeating around a look-alike) earns the credit of
        :class:`~hsslam.associate.novelty.RepeatModel`, learned from places certainly
        different, so that a map that took a copy of a block for the block does not gain
        ``-log f`` with each known move over the true one mapping the copy. Off by default:
        measured (the sweeps' seeds, u = 0.2 unless said) it maps the sparse identical world
        10 of 10 (9 without), the identical grid 9 of 10 (9 without, another seed lost: a
        true revisit's duplicate earns the credit too), warehouse032 at u = 0.02-0.2 2, 2, 3,
        2 of 3 (3, 3, 3, 1 without: true known moves whose scans fail, and duplicates with
        credit beside them), identical blocks at u = 0.3 3 of 5 (3 of 5 without, other seeds).
        With ``max_hypotheses`` 24 beside it: identical blocks at u = 0.2 10 of 10,
        warehouse032 2, 2, 3, 3, but identical blocks at u = 0.3 0 of 5. The varied world
        makes no chain test: no change there. (The warehouse032 figures predate the scan
        test's heading start, whose wrong minimum failed those true known moves: with it
        warehouse032 maps 12 of 12 with and without the credit.)
    defer_ambiguous
        Single rule: when several hypotheses pass MLDA, take the likeliest if it is
        ``defer_ratio`` times likelier than the runner-up (otherwise the arrival becomes a
        new node, counted ``ambiguous``).
    defer_ratio
        Likelihood ratio at which the single rule takes the likeliest of several.
    associator
        ``mlda`` (the layers above, then the single or the multi rule) or ``robust`` (every
        deterministic candidate, the best ``robust_candidates`` by odometry, as a robust loop
        closure that the optimiser keeps or drops: :mod:`hsslam.slam.robust`; one map
        hypothesis, no odometry gate, no scan test).
    robust_kernel
        The robust back end: ``dcs`` (dynamic covariance scaling), ``gnc`` (graduated
        non-convexity, truncated least squares), ``switchable`` (switchable constraints) or
        ``pcm`` (pairwise consistency maximisation) (:mod:`hsslam.backend.robust`).
    robust_candidates
        Candidate closures offered per exploring arrival: the deterministic layer's
        hypotheses with the smallest odometry ``d2``.
    robust_tie_sigma
        Position standard deviation (metres) of a closure's "the robot is at that node":
        where the robot stops at a meet point, about a cell of the 2 m default world.
    """

    # Probabilities: p-value thresholds in (0, 1) ([0, 1) for the scan: 0 passes every scan).
    gamma_o: float = Field(1e-6, gt=0.0, lt=1.0)
    gamma_s: float = Field(0.001, ge=0.0, lt=1.0)
    # Radians in [1e-4, 3.2): below 0.1 mrad no sensor resolves an edge direction (the derived
    # tolerance is at least 1 mrad); pi and more passes every angle.
    angle_tolerance: float | None = Field(None, ge=1e-4, lt=3.2)
    # (0, 20]: at 20 sigma the deterministic test passes any angle a sensor measures.
    angle_sigmas: float = Field(4.0, gt=0.0, le=20.0)
    scan_test: bool = True
    # Map cells in [0, 10]: more blurs the scan test past any wall's position.
    scan_cells: float = Field(0.25, ge=0.0, le=10.0)
    # Metres in [0, 100]: a robot that stops farther than that from a junction is not at it.
    stop_sigma: float = Field(0.0, ge=0.0, le=100.0)
    # A probability in [0, 0.5]: a robot that misses half its junctions is not following a GVG.
    missed_nodes: float = Field(0.0, ge=0.0, le=0.5)
    # A probability in [0, 0.5]: a robot that misreads half its junctions sees no GVG.
    degree_errors: float = Field(0.0, ge=0.0, le=0.5)
    # A share of beams in [0, 0.25]: beyond, the test would leave out half its residuals.
    scan_clutter: float = Field(0.0, ge=0.0, le=0.25)
    new_place_test: bool = True
    # [1, 10 000]: a run of the default world makes a few hundred such tests.
    new_place_min_tests: int = Field(10, ge=1, le=10_000)
    new_place_prior: Literal["edges", "uniform"] = "edges"
    # Per arrival in [0, 100]: each is a scan alignment; 1e8 would take a day per arrival.
    far_scan_tests: int = Field(3, ge=0, le=100)
    multi_hypothesis: bool = True
    # Degrees of freedom in (2, 1000]: the variance is infinite at 2, and past a few hundred
    # the t is the Gaussian (None).
    innovation_dof: float | None = Field(None, gt=2.0, le=1000.0)
    # Likelihood ratios: > 1 and finite (log 1e300 = 691 nats; infinity keeps everything).
    hypothesis_ratio: float = Field(1e6, gt=1.0, le=1e300)
    # [1, 1000]: each hypothesis holds a pose graph of its own.
    max_hypotheses: int = Field(16, ge=1, le=1000)
    # [0, 10 000]: each pruned hypothesis kept holds its pose graph.
    revival_pool: int = Field(64, ge=0, le=10_000)
    # [0, 100]: each reserve lineage is one more hypothesis advanced at every arrival.
    reserve_lineages: int = Field(0, ge=0, le=100)
    reserve_ratio: float = Field(1e8, gt=1.0, le=1e300)
    diverse_bound: bool = False
    scan_near_miss: float = Field(0.01, gt=0.0, le=1.0)
    scan_failure_floor: bool = True
    doubt_unique_scans: bool = False
    look_alike_score: Literal["lower", "mean"] = "lower"
    exclusion: bool = False
    repeat_credit: bool = False
    repeat_odometry: bool = False
    defer_ambiguous: bool = True
    # > 1 and finite: an infinite ratio never takes the likeliest, which defer_ambiguous
    # false says plainly.
    defer_ratio: float = Field(100.0, gt=1.0, le=1e300)
    associator: Literal["mlda", "robust"] = "mlda"
    robust_kernel: Literal["dcs", "gnc", "switchable", "pcm"] = "dcs"
    # [1, 64]: an arrival has a few open candidates with one or a few alignments each; each
    # closure is a factor in every later optimisation.
    robust_candidates: int = Field(3, ge=1, le=64)
    # Metres in (0, 1000]: beyond a kilometre a closure constrains only the heading.
    robust_tie_sigma: float = Field(2.0, gt=0.0, le=1000.0)


class BackendConfig(_Section):
    """The pose graph.

    Attributes
    ----------
    closure_chi2
        Undo a closure when, once the graph is re-optimised, it has raised the graph's
        chi-square (twice gtsam's error) by more than this; ``None`` derives it as twice the
        odometry gate ``chi2.isf(gamma_o, 3)``. The gate tests the closure against the
        linearised prediction; this catches the closures that only fail once the nonlinear
        optimum moves.
    closure_iterations
        Extra iSAM2 updates after a loop closure, so that the estimate converges before the
        next association reads it.
    relinearize_threshold, relinearize_skip
        iSAM2 relinearisation. The odometry gate reads marginals at iSAM2's linearisation
        point; with gtsam's defaults (0.1, every 10th update) that point lags the estimate
        after a closure or a re-calibration, the gate passes closures that the optimum then
        rejects, and true closures were lost (a 1500 m world at u = 0.1 with unknown
        systematic error: 24 % of associations correct with the defaults, 100 % with these).
    floor_cells, floor_heading
        A floor (map cells, radians; at least the robot's own) added in quadrature to every
        factor's covariance, for the errors outside the wheel model: each node's stored edge
        angles are one noisy measurement shared by every later visit, and the meet point is
        known to a cell. Without it u = 0 lost three revisits in four (800 m world: 26 %
        correct with a 1 mm / 1e-5 rad floor, 100 % with a quarter cell and 5 mrad, and
        unchanged at u = 0.02 and 0.2).
    """

    # A chi-square increase, > 0 and finite (infinity never undoes a closure).
    closure_chi2: float | None = Field(None, gt=0.0, le=1e300)
    # [0, 100]: iSAM2 converges in a few updates; 1e6 would take hours per closure.
    closure_iterations: int = Field(2, ge=0, le=100)
    # [0, 10] (radians, metres): above about 1 nothing is ever relinearised.
    relinearize_threshold: float = Field(0.01, ge=0.0, le=10.0)
    # [1, 1000] updates between relinearisations.
    relinearize_skip: int = Field(1, ge=1, le=1000)
    # [0, 100] map cells, [0, pi] radians: more than pi of heading floor says nothing.
    floor_cells: float = Field(0.25, ge=0.0, le=100.0)
    floor_heading: float = Field(0.005, ge=0.0, le=3.15)


class CalibrationConfig(_Section):
    """The PC-method's schedule.

    Attributes
    ----------
    enabled
        Re-calibrate odometry with the PC-method when RNNA completes a longer round trip.
    min_round_trips
        Round trips needed before the first calibration.
    noise_round_trips
        Round trips needed before the PC-method's random-error estimate (k_R, k_L) replaces
        the prior one; fewer give too noisy an estimate of a variance.
    """

    enabled: bool = True
    # [1, 10 000] and [2, 10 000]: a run drives at most a few thousand round trips; to turn
    # the calibration off say enabled: false.
    min_round_trips: int = Field(3, ge=1, le=10_000)
    noise_round_trips: int = Field(30, ge=2, le=10_000)


class NaiveConfig(_Section):
    """The naive variants the benchmarks compare against.

    Attributes
    ----------
    candidates
        ``open`` (open nodes with a compatible unexplored slot) or ``all`` (every mapped
        node).
    batch_backend
        Re-optimise with batch Levenberg-Marquardt after each closure instead of iSAM2.
    """

    candidates: Literal["open", "all"] = "open"
    batch_backend: bool = False


class LimitsConfig(_Section):
    """When the pipeline stops a run (the harness knows the world; the SLAM never reads
    these).

    Attributes
    ----------
    traversals_per_edge
        A run stops after this many traversals per GVG edge even if nodes are still open (a
        map broken by a wrong association can make the strategy wander for ever).
    map_growth
        A run also stops once the map holds this many times the world's GVG nodes (it is
        then certainly wrong). Success rates of runs stopped here count the associations up
        to the stop; ``first_error`` and ``clean_fraction`` do not depend on it (default
        world, DFS at u = 0.3: 1.1 s per arrival at 390 mapped nodes without it).
    """

    # [1, 1000] traversals per edge and (1, 100] times the world: beyond, a broken run
    # wanders for days.
    traversals_per_edge: int = Field(12, ge=1, le=1000)
    map_growth: float = Field(1.5, gt=1.0, le=100.0)


class InjectionConfig(_Section):
    """False closures forced on the SLAM, to measure whether it detects and undoes them
    (:mod:`hsslam.slam.injection`). An experiment on the SLAM's decisions, not a fault of the
    robot: the records are what the robot sensed, so a log of a run with injections replays
    with them (its config) or without (``false_closures: 0``) on the same data.

    Attributes
    ----------
    false_closures
        How many exploring arrivals, after the first loop closure, are made to take a wrong
        mapped node as the match. 0: none.
    min_gap, max_gap
        The exploring arrivals from the first closure (then from each injection) to the next
        injection: uniform in ``[min_gap, max_gap]``, drawn from a generator of the run seed.
        5-15: a wrong closure has some arrivals to show before the next is made.
    """

    # [0, 1000]: a run of the default world makes a few hundred associations.
    false_closures: int = Field(0, ge=0, le=1000)
    # Exploring arrivals in [1, 10 000].
    min_gap: int = Field(5, ge=1, le=10_000)
    max_gap: int = Field(15, ge=1, le=10_000)

    @model_validator(mode="after")
    def _gaps_in_order(self) -> InjectionConfig:
        if self.min_gap > self.max_gap:
            raise ValueError(f"min_gap ({self.min_gap}) must not exceed max_gap ({self.max_gap})")
        return self


#: Where each setting of the flat (pre-section) layout lives now: flat name -> (section, field).
FLAT_KEYS: dict[str, tuple[str, str]] = {
    "strategy": ("exploration", "strategy"),
    "separating_moves": ("exploration", "separating_moves"),
    "separation_rivals": ("exploration", "separation_rivals"),
    **{name: ("association", name) for name in AssociationConfig.model_fields},
    **{name: ("backend", name) for name in BackendConfig.model_fields},
    "calibration": ("calibration", "enabled"),
    "calibration_min_round_trips": ("calibration", "min_round_trips"),
    "calibration_noise_round_trips": ("calibration", "noise_round_trips"),
    "candidates": ("naive", "candidates"),
    "batch_backend": ("naive", "batch_backend"),
    "inject_false_closures": ("injection", "false_closures"),
}


def migrate_flat(data: dict[str, Any]) -> dict[str, Any]:
    """A settings mapping with every flat key moved into its section (a flat key wins over
    the same setting given in its section); sectioned mappings pass unchanged, unknown keys
    stay where they are (and fail validation, naming them)."""
    out: dict[str, Any] = {}
    flat: list[tuple[str, str, Any]] = []
    for key, value in data.items():
        if key in FLAT_KEYS and not (key == "calibration" and isinstance(value, dict)):
            flat.append((*FLAT_KEYS[key], value))
        else:
            out[key] = dict(value) if isinstance(value, dict) else value
    for section, name, value in flat:
        target = out.setdefault(section, {})
        if isinstance(target, dict):
            target[name] = value
    return out


class SLAMConfig(BaseModel):
    """Settings of :class:`hsslam.slam.HSSLAM`, in sections (see the module docstring)."""

    model_config = ConfigDict(extra="forbid", frozen=True, use_enum_values=False)

    exploration: ExplorationConfig = Field(default_factory=ExplorationConfig)
    association: AssociationConfig = Field(default_factory=AssociationConfig)
    backend: BackendConfig = Field(default_factory=BackendConfig)
    calibration: CalibrationConfig = Field(default_factory=CalibrationConfig)
    naive: NaiveConfig = Field(default_factory=NaiveConfig)
    injection: InjectionConfig = Field(default_factory=InjectionConfig)
    limits: LimitsConfig = Field(default_factory=LimitsConfig)

    @model_validator(mode="after")
    def _injection_needs_mlda(self) -> SLAMConfig:
        if self.injection.false_closures and self.association.associator != "mlda":
            raise ValueError(
                "injection.false_closures needs association.associator mlda (the robust "
                "associator takes no single match to force)"
            )
        return self

    @model_validator(mode="before")
    @classmethod
    def _migrate(cls, data: Any) -> Any:
        return migrate_flat(data) if isinstance(data, dict) else data

    @classmethod
    def from_yaml(cls, path: str | Path) -> SLAMConfig:
        """Load from a YAML file (:func:`hsslam.safeio.load_yaml`: a regular UTF-8 file,
        no aliases, YAML 1.2 numbers); unknown keys and bad values raise
        :class:`ConfigError` naming the file, the field and the value."""
        path = Path(path)
        data = load_yaml(path, ConfigError, "config file") or {}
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
            if not err["loc"]:  # a check across sections: its message names the fields
                why = str(err["msg"]).removeprefix("Value error, ")
                raise ConfigError(f"{str(source)[:120]}: {why[:160]}") from None
            field = ".".join(str(p) for p in err["loc"])
            value = _abridged(err.get("input"))
            raise ConfigError(
                f"{str(source)[:120]}: field '{field[:60]}': {value}: {err['msg'].lower()[:80]}"
            ) from None

    def with_overrides(self, **overrides: Any) -> SLAMConfig:
        """A copy with some settings changed (flat names, as on the command line, or whole
        sections), validated; ``None`` values are ignored."""
        data = self.model_dump()
        changes = migrate_flat({k: v for k, v in overrides.items() if v is not None})
        for key, value in changes.items():
            if isinstance(value, dict) and isinstance(data.get(key), dict):
                data[key] = {**data[key], **value}
            else:
                data[key] = value
        return SLAMConfig.from_dict(data)

    def to_yaml(self, path: str | Path) -> Path:
        """Write the configuration (plain YAML)."""
        path = Path(path)
        path.write_text(yaml.safe_dump(self.model_dump(mode="json"), sort_keys=False))
        return path

    def resolved_closure_chi2(self) -> float:
        """The largest chi-square increase a closure may cause (see ``backend.closure_chi2``)."""
        if self.backend.closure_chi2 is not None:
            return self.backend.closure_chi2
        from scipy.stats import chi2

        return 2.0 * float(chi2.isf(self.association.gamma_o, 3))

    def resolved_angle_tolerance(self, sensor_angle_sigma: float) -> float:
        """The deterministic test's angle tolerance (radians) for a sensor's angular noise."""
        a = self.association
        if a.angle_tolerance is not None:
            return a.angle_tolerance
        return max(a.angle_sigmas * 2**0.5 * sensor_angle_sigma, 1e-3)
