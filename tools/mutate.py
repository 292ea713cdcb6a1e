"""Mutation checks of the SLAM's decisions: does some test fail when a decision is broken?

Each mutation below is a one-line text substitution in one function of ``hsslam/``. For each,
the script copies the package to a temporary directory, applies the substitution there, and
runs pytest on the mutation's test files with the copy first on the import path
(``-p no:cacheprovider -x -q``, ``--import-mode=append`` so that the repository's own
``hsslam`` stays behind the copy, no bytecode written). It prints one row per mutation:
``killed`` with the first failing test, or ``survived``. The working tree is never modified.

Why. A decision that no test forces can be broken without anyone noticing: issue 10 found
four such (the single rule's ``defer_ratio``, resolving an ambiguity at all, the closure's
chi-square undo, the arrival heading's variance in the gate) that survived every SLAM test.
The table in ``docs/architecture.md`` ("Mutation checks") is this script's output; re-run it
after changing a decision or its tests.

Usage (from the repository root)::

    python tools/mutate.py                 # every mutation, after a baseline run
    python tools/mutate.py --list          # the mutations, nothing run
    python tools/mutate.py --only never-commit --only ignore-revival-pool
    python tools/mutate.py --only never-flag-chi2 --tests tests/test_slam.py  # other tests

A substitution that no longer matches its file exactly once stops the script: the mutation
must then be rewritten for the new code.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

PARTS = "tests/test_slam_parts.py"


@dataclass(frozen=True)
class Mutation:
    """Replace ``old`` (which must occur once) by ``new`` in ``path`` (under ``hsslam/``),
    inside ``function``; ``tests``: the test files that should kill it."""

    name: str
    path: str
    function: str
    old: str
    new: str
    tests: tuple[str, ...] = (PARTS,)


MUTATIONS = (
    Mutation(
        "ignore-defer-ratio",
        "slam/association.py",
        "Association._resolve_ambiguity",
        "if best - second >= math.log(self.cfg.defer_ratio):",
        "if best - second >= 0.0:",
    ),
    Mutation(
        "never-resolve-ambiguity",
        "slam/association.py",
        "Association.single",
        "match = self._resolve_ambiguity(decision)",
        "match = None",
    ),
    Mutation(
        "no-chi-square-undo",
        "slam/mapping.py",
        "MapBackEnd.close",
        "if self._increase(h, before) <= self.closure_chi2:",
        "if self._increase(h, before) <= float('inf'):",
    ),
    Mutation(
        "no-heading-variance-in-gate",
        "slam/frontend.py",
        "ArrivalFrontend.odometry_test",
        "depart.heading_var,\n            heading_variance(self.angle_sigma, degree),",
        "depart.heading_var,\n            0.0,",
    ),
    Mutation(
        "no-heading-variance-in-visit",
        "slam/frontend.py",
        "ArrivalFrontend.arrival_visit",
        "tuple(alignment.slot_of),\n            heading_variance(self.angle_sigma, degree),",
        "tuple(alignment.slot_of),\n            0.0,",
    ),
    Mutation(
        "never-commit",
        "slam/tracker.py",
        "HypothesisTracker.step",
        "if len(self.alive) == 1:",
        "if False:",
    ),
    Mutation(
        "ignore-revival-pool",
        "slam/tracker.py",
        "HypothesisTracker.step",
        "kept = self._revive(move)",
        "kept = []",
    ),
    Mutation(
        "keep-flagged",
        "slam/tracker.py",
        "HypothesisTracker._prune",
        "if clean and len(clean) < len(ranked):",
        "if False:",
    ),
    Mutation(
        "no-ratio-prune",
        "slam/tracker.py",
        "HypothesisTracker._prune",
        "floor = ranked[0][0].score - self.log_ratio",
        "floor = -math.inf",
    ),
    Mutation(
        "contradiction-ends-run",
        "slam/stepper.py",
        "HypothesisStepper._known",
        "if self.config.association.multi_hypothesis:  # (several alive implies it)",
        "if False:",
    ),
    Mutation(
        "never-flag-chi2",
        "slam/stepper.py",
        "HypothesisStepper._known",
        "if gate.p_value <= self.config.association.gamma_o:",
        "if False:",
    ),
    Mutation(
        "never-flag-planarity",
        "slam/stepper.py",
        "HypothesisStepper._child",
        "if genus(child.belief) > 0:",
        "if False:",
    ),
)


def apply(package: Path, m: Mutation) -> None:
    """Patch the copy ``package`` of ``hsslam/`` with ``m``; stops when ``m.old`` is not in
    its file exactly once."""
    path = package / m.path
    text = path.read_text()
    count = text.count(m.old)
    if count != 1:
        sys.exit(f"mutation {m.name}: {m.old!r} occurs {count} times in hsslam/{m.path}")
    path.write_text(text.replace(m.old, m.new))


def run_tests(copy: Path, tests: tuple[str, ...]) -> tuple[int, str]:
    """pytest on ``tests`` (repository paths) with the package under ``copy`` imported:
    the return code and the first failing test (empty when none failed)."""
    env = dict(os.environ, PYTHONPATH=str(copy), PYTHONDONTWRITEBYTECODE="1")
    cmd = [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-x", "-q"]
    cmd += ["--import-mode=append", f"--rootdir={ROOT}", *(str(ROOT / t) for t in tests)]
    proc = subprocess.run(cmd, cwd=copy, env=env, capture_output=True, text=True, check=False)
    first = ""
    for line in proc.stdout.splitlines():
        hit = re.match(r"(FAILED|ERROR) \S*?(tests/\S+)", line)  # (paths relative to cwd)
        if hit:
            first = hit.group(2)
            break
    if proc.returncode not in (0, 1):
        tail = "\n".join((proc.stdout + proc.stderr).splitlines()[-15:])
        sys.exit(f"pytest could not run {tests} (code {proc.returncode}):\n{tail}")
    return proc.returncode, first


def fresh_copy(tmp: Path) -> Path:
    """A clean copy of ``hsslam/`` under ``tmp/pkg``; checks that it is what Python imports
    there (cwd and PYTHONPATH ahead of the installed package and the repository)."""
    copy = tmp / "pkg"
    if copy.exists():
        shutil.rmtree(copy)
    shutil.copytree(ROOT / "hsslam", copy / "hsslam", ignore=shutil.ignore_patterns("__pycache__"))
    env = dict(os.environ, PYTHONPATH=str(copy), PYTHONDONTWRITEBYTECODE="1")
    probe = f"import sys; sys.path.append({str(ROOT)!r}); import hsslam; print(hsslam.__file__)"
    where = subprocess.run(
        [sys.executable, "-c", probe], cwd=copy, env=env, capture_output=True, text=True, check=True
    ).stdout.strip()
    if not where.startswith(str(copy)):
        sys.exit(f"the copy is not what imports: hsslam from {where}")
    return copy


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", action="append", default=[], help="run this mutation only")
    parser.add_argument("--list", action="store_true", help="list the mutations and stop")
    parser.add_argument("--no-baseline", action="store_true", help="skip the unmutated run")
    parser.add_argument(
        "--tests",
        action="append",
        default=[],
        help="run these test files (repository paths) for every mutation instead of its own",
    )
    args = parser.parse_args(argv)
    names = {m.name for m in MUTATIONS}
    unknown = set(args.only) - names
    if unknown:
        parser.error(f"unknown mutation(s): {', '.join(sorted(unknown))}")
    chosen = [m for m in MUTATIONS if not args.only or m.name in args.only]
    if args.tests:
        chosen = [replace(m, tests=tuple(args.tests)) for m in chosen]
    if args.list:
        for m in chosen:
            print(f"{m.name:30} hsslam/{m.path}:{m.function}  {m.old!r} -> {m.new!r}")
        return 0
    with tempfile.TemporaryDirectory(prefix="hsslam-mutate-") as tmp:
        if not args.no_baseline:
            files = tuple(dict.fromkeys(t for m in chosen for t in m.tests))
            code, first = run_tests(fresh_copy(Path(tmp)), files)
            if code != 0:
                print(f"baseline fails ({first}): fix the tests before mutating")
                return 1
            print(f"baseline: {', '.join(files)} pass unmutated")
        print("| mutation | file:function | result | first failing test |")
        print("|---|---|---|---|")
        survivors = 0
        for m in chosen:
            copy = fresh_copy(Path(tmp))
            apply(copy / "hsslam", m)
            code, first = run_tests(copy, m.tests)
            result = "killed" if code == 1 else "SURVIVED"
            survivors += code == 0
            print(f"| {m.name} | hsslam/{m.path}:{m.function} | {result} | {first or '-'} |")
    return 1 if survivors else 0


if __name__ == "__main__":
    raise SystemExit(main())
