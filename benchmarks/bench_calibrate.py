"""PC-method against UMBmark on the same simulated robot: accuracy against metres driven.

Robot: wheelbase 0.5 m, E_d = 1.02, E_b = 1.05, u = 0.1 random error (k = 1.875e-5 m from the
straight-edge formula at a 200 m median edge). PC-method: N round trips of HSE-like curved
edges (lognormal lengths, median 200 m), kinematics-generated (the simulator's physics).
UMBmark: n CW + n CCW runs of a 4 m square, classical one-shot and iterated on the same
encoders. RMS relative errors over seeds. Run: ``python benchmarks/bench_calibrate.py``.
"""

from __future__ import annotations

import numpy as np

from hsslam.calibrate import pc_method, umbmark
from hsslam.calibrate.synthetic import k_for_uncertainty, rnna_like_round_trips
from hsslam.robot.kinematics import SystematicError

B = 0.5
TRUE = SystematicError(E_d=1.02, E_b=1.05)
K = k_for_uncertainty(0.1, 200.0, B)
SEEDS = 40


def _row(name: str, metres: float, errs: np.ndarray) -> str:
    rms = 100 * np.sqrt(np.mean(errs**2, axis=0))
    return f"{name:34s} {metres:10.0f} {rms[0]:10.4f} {rms[1]:10.4f}"


def main() -> None:
    print(f"robot: E_d 1.02, E_b 1.05, b 0.5 m, k_R = k_L = {K:.3e} m (u = 0.1); {SEEDS} seeds")
    print(f"{'method':34s} {'metres':>10s} {'E_d rms %':>10s} {'E_b rms %':>10s}")
    for n in (5, 25, 125):
        for it, label in ((1, "classic"), (6, "iterated")):
            errs, metres = [], 0.0
            for seed in range(SEEDS):
                r = umbmark(TRUE, K, K, B, n=n, rng=np.random.default_rng(seed), iterations=it)
                errs.append([r.E_d / 1.02 - 1, r.E_b / 1.05 - 1])
                metres = r.driven_length
            print(_row(f"UMBmark n={n} {label}", metres, np.array(errs)))
    variants = [
        ("PC N={n}", {}),
        ("PC N={n} whole-loop closure", {"rows_mode": "loop"}),
        ("PC N={n} + shape (w=1)", {"shape_weight": 1.0}),
    ]
    for n in (1, 3, 10, 20, 50):
        for label, kw in variants:
            if kw and n != 20:
                continue
            errs, metres, kerr = [], [], []
            for seed in range(SEEDS):
                trips = rnna_like_round_trips(n, TRUE, B, K, K, np.random.default_rng(seed))
                r = pc_method(trips, B, min_round_trips=1, **kw)
                errs.append([r.E_d / 1.02 - 1, r.E_b / 1.05 - 1])
                kerr.append(r.k_r / K - 1)
                metres.append(r.driven_length)
            line = _row(label.format(n=n), float(np.mean(metres)), np.array(errs))
            print(f"{line}   k rms {100 * np.sqrt(np.mean(np.square(kerr))):.1f} %")


if __name__ == "__main__":
    main()
