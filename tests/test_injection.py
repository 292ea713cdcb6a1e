"""Tests of hsslam.slam.injection: which arrivals and which node a forced false closure takes,
its account in summary.json, and that a replay of the run's log is the same run."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from hsslam.associate import Alignment, Decision
from hsslam.associate.records import Hypothesis
from hsslam.config import InjectionConfig, SLAMConfig
from hsslam.errors import ConfigError
from hsslam.pipeline import WorldSpec, replay, run
from hsslam.records import Arrival
from hsslam.slam.hypothesis import MapHypothesis
from hsslam.slam.injection import FalseClosureInjector, wrong_candidate

from .helpers import ROOT

MAP = ROOT / "data" / "small_world" / "map.yaml"
ALIGN = Alignment(0.0, (0, 1, 2), 0.0)


def hyp(node: int, d2: float) -> Hypothesis:
    return Hypothesis(node, ALIGN, d2, math.exp(-d2 / 2))


def test_the_wrong_candidate_is_the_likeliest_node_mlda_did_not_keep():
    kept = hyp(3, 0.5)
    decision = Decision(
        "match", (3, ALIGN), passing=(kept,), scanned=(kept,),
        tested=(kept, hyp(5, 40.0), hyp(7, 12.0), hyp(3, 9.0)),
    )  # fmt: skip
    assert wrong_candidate(decision) == (7, ALIGN)  # node 3 is MLDA's, whatever its alignment
    only_kept = Decision("match", (3, ALIGN), passing=(kept,), scanned=(kept,), tested=(kept,))
    assert wrong_candidate(only_kept) is None
    assert wrong_candidate(Decision("new", None)) is None


class _Stub:
    """Just what the injector reads of a hypothesis."""

    def __init__(self, outcome: str = "new") -> None:
        self.arrivals = [Arrival(0, True, outcome, 1)]
        self.injected: frozenset[int] = frozenset()


def schedule(seed: int, n: int, gaps: tuple[int, int], arrivals: int = 400) -> list[int]:
    """The exploring arrivals the injector picks when every one has a wrong candidate and
    the first closure is at arrival 10."""
    inj = FalseClosureInjector(
        InjectionConfig(false_closures=n, min_gap=gaps[0], max_gap=gaps[1]), seed
    )
    h = _Stub()
    picked = []
    for step in range(arrivals):
        inj.before(step, exploring=True)
        if inj.force(step, Decision("new", None, tested=(hyp(2, 1.0),))) is not None:
            inj.taken(h, step, 2, held=True)
            picked.append(step)
        h.arrivals = [Arrival(step, True, "match" if step == 10 else "new", 1)]
        inj.after(step, [h], [], revived=False)
    return picked


def test_injections_come_after_the_first_closure_at_seeded_gaps():
    picked = schedule(seed=4, n=6, gaps=(5, 15))
    assert len(picked) == 6 and picked[0] > 10
    gaps = np.diff([10, *picked])
    assert gaps.min() >= 5 and gaps.max() <= 15
    assert schedule(seed=4, n=6, gaps=(5, 15)) == picked
    assert schedule(seed=5, n=6, gaps=(5, 15)) != picked
    assert schedule(seed=4, n=2, gaps=(3, 3)) == [13, 16]


def test_a_closure_no_live_hypothesis_holds_is_detected_and_why():
    inj = FalseClosureInjector(InjectionConfig(false_closures=1, min_gap=1, max_gap=1), 0)
    h, other = _Stub("match"), _Stub()
    inj.after(0, [h], [], revived=False)  # the first closure: countdown 1
    inj.before(1, exploring=True)
    inj.taken(h, 1, 9, held=True)
    inj.after(1, [h, other], [], revived=False)
    for step in (2, 3):
        inj.before(step, exploring=True)
        inj.after(step, [h, other], [(other, "ratio")], revived=False)  # not a holder
    inj.before(4, exploring=True)
    inj.after(4, [other], [(h, "chi2")], revived=False)  # the holder's known move failed
    stats = inj.stats(other)
    assert (stats.injected, stats.detected, stats.undone) == (1, 1, 1)
    assert stats.arrivals_to_detect == (3,) and stats.detected_by == ("chi2",)
    assert inj.stats(h).undone == 0  # had h stayed best, the closure would be in the map


def test_injection_needs_mlda_and_sane_gaps():
    with pytest.raises(ConfigError, match=r"needs association\.associator mlda"):
        SLAMConfig().with_overrides(inject_false_closures=2, associator="robust")
    with pytest.raises(ConfigError, match=r"min_gap \(9\) must not exceed max_gap \(2\)"):
        SLAMConfig.from_dict({"injection": {"min_gap": 9, "max_gap": 2}})
    with pytest.raises(ConfigError, match=r"injection\.false_closures"):
        SLAMConfig().with_overrides(inject_false_closures=-1)
    assert MapHypothesis.__dataclass_fields__["injected"].default == frozenset()


@pytest.fixture(scope="module")
def injected(tmp_path_factory):
    out = tmp_path_factory.mktemp("inject") / "run"
    config = SLAMConfig().with_overrides(
        inject_false_closures=3, injection={"false_closures": 3, "min_gap": 1, "max_gap": 2}
    )
    return run(WorldSpec(map=MAP), uncertainty=0.1, seed=2, config=config, out=out, progress=False)


def test_forced_closures_are_reported_and_truly_wrong(injected):
    s = injected.summary["injected_false_closures"]
    assert s["injected"] == 3 == len(s["steps"]) == len(s["arrivals_to_detect"])
    assert s["wrong_by_truth"] == 3  # every forced node is another place than the robot's
    assert s["detected"] == sum(n is not None for n in s["arrivals_to_detect"])
    for after, by in zip(s["arrivals_to_detect"], s["detected_by"], strict=True):
        assert (after is None) == (by is None)
        assert by != "closure_chi2" or after == 0  # the back end's test is at once
    assert s["undone"] >= s["detected"]  # a detected one is in no live map
    # One the SLAM kept is a wrong association in the final map.
    assert injected.summary["associations"]["false_match"] >= s["injected"] - s["undone"]
    first_match = next(a.step for a in injected.slam_report.arrivals if a.outcome == "match")
    assert min(s["steps"]) > first_match


def test_a_replay_of_an_injected_run_is_the_same_run(injected, tmp_path):
    again = replay(injected.out / "run.mcap", out=tmp_path / "again", progress=False)
    assert again.summary["injected_false_closures"] == injected.summary["injected_false_closures"]
    assert [(a.outcome, a.map_node) for a in again.slam_report.arrivals] == [
        (a.outcome, a.map_node) for a in injected.slam_report.arrivals
    ]
    clean = replay(
        injected.out / "run.mcap",
        out=tmp_path / "clean",
        progress=False,
        overrides={"inject_false_closures": 0},
    )
    assert clean.summary["injected_false_closures"]["injected"] == 0
    with open(tmp_path / "clean" / "associations.csv", newline="") as f:
        assert all(r["outcome"] != "ambiguous" for r in csv.DictReader(f))


@pytest.mark.slow
def test_a_wrong_closure_that_a_known_scan_exposes_is_undone_by_revival():
    """Varied blocks (every scan its own), u = 0.2, three forced closures (steps 64, 74, 81),
    all kept by the back end. Each is followed within four arrivals by a known move whose
    scan fails: the first while another interpretation is alive beside the forced one (it is
    dropped by its flag), the second and third in a lone hypothesis, whose flag sends the
    tracker to its pool: the hypothesis the force replaced, revived and replayed through the
    forced move unforced, takes over. (Two versions back the first was undone only 189
    arrivals later, by ``Association.recognized``: no interpretation was alive beside it.)
    Pinned: a change of any decision shows in the counts."""
    config = SLAMConfig().with_overrides(
        inject_false_closures=3, injection={"false_closures": 3, "min_gap": 3, "max_gap": 10}
    )
    world = WorldSpec(size_m=1500, nodes=60, seed=2, blocks="varied")
    r = run(world, uncertainty=0.2, seed=2, config=config, out=None, progress=False)
    s = r.summary["injected_false_closures"]
    assert (s["injected"], s["detected"], s["undone"], s["wrong_by_truth"]) == (3, 3, 3, 3)
    assert s["detected_by"] == ["scan", "revival+scan", "revival+scan"]
    assert (s["steps"], s["arrivals_to_detect"]) == ([64, 74, 81], [4, 4, 2])
    assert r.summary["map_correct"] is True and r.summary["arrivals"] == 327
    assert r.summary["associations"]["false_match"] == 0
    assert r.summary["hypotheses"]["pruned"]["scan"] == 6
