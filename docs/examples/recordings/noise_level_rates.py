"""How ``choiceset.generators.input_noise_level`` depends on the recording rate.

The same Panda motions (``record_panda.simulate``) at 100 Hz, subsampled to 10 Hz, and
resampled to 11 waypoints; the noise level of the raw samples, of the per-sample increments
and of a ``TrajectoryModel``'s inputs (11 and 21 waypoints).

    python docs/examples/recordings/noise_level_rates.py [--demos 6]
"""

from __future__ import annotations

import argparse

import numpy as np
from record_panda import simulate

from choiceset.generators import input_noise_level
from choiceset.robots import panda
from choiceset.trajectories import Trajectory, TrajectoryModel, ee_height, resample_time


def main(n: int) -> None:
    lo, hi = panda.joint_limits()
    recs = [Trajectory(t, x) for t, x in simulate(n, 100.0, seed=0)]
    variants = [(r, Trajectory(r.time[::10], r.states[::10]), resample_time(r, 11)) for r in recs]
    kinds = {
        "positions, per sample": lambda tr: tr.states[1:],
        "increments, per sample": lambda tr: np.diff(tr.states, axis=0),
    }
    for w in (11, 21):
        m = TrajectoryModel(w, (ee_height(),), [[1.0]], lo, hi, origin=panda.HOME, upsample=True)
        kinds[f"model inputs, {w} waypoints"] = lambda tr, m=m: m.demonstration(tr).inputs
    print(f"{'noise level of':28s} {'100 Hz':>9s} {'10 Hz':>9s} {'11 wp':>9s}  max ratio")
    for name, fn in kinds.items():
        v = np.array([[input_noise_level(fn(tr)) for tr in row] for row in variants])
        med = np.median(v, axis=0)
        ratio = float(np.max(v.max(axis=1) / v.min(axis=1)))
        print(f"{name:28s} {med[0]:9.2e} {med[1]:9.2e} {med[2]:9.2e}  {ratio:9.2f}")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--demos", type=int, default=6)
    main(ap.parse_args().demos)
