"""Benchmark of Swarm's two simulators side by side, their agreement, and the cost of a cell.

* **Steps per second**: PyBullet (``p.DIRECT``, 60 Hz, the three race cars and the cubes,
  each trajectory in a freshly built world) against the kinematic twin (NumPy, batched over
  trajectories), on the same command sequences; one "car-second" is one car simulated for one
  second of simulation time.
* **Agreement**: position error (metres) of the twin against PyBullet at 2, 4 and 8 s, on
  random held commands (no obstacles: the robot's broad random set) and on the person's
  demonstrations (with the course: crashes and parking are the shared geometric events).
* **Per-cell cost**: one repetition of the quick spec's Swarm cell (10 demos, beta 0..1 in
  steps of 0.1, the five learners) for each simulated person, split into simulate / generate /
  plan / infer.

Never asserts on time. Run: ``python benchmarks/bench_swarm.py [--quick] [--out PATH]``.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from choiceset import tasks  # noqa: E402
from choiceset.learners import run_repetition  # noqa: E402
from choiceset.tasks import _swarm_physics as phys  # noqa: E402
from choiceset.tasks.swarm import SwarmModel, SwarmParams  # noqa: E402


def _errors(a: np.ndarray, b: np.ndarray, steps: list[int]) -> dict[str, float]:
    e = np.linalg.norm(a[..., 0:2] - b[..., 0:2], axis=-1)  # (B, T + 1, 3)
    out = {f"mean_at_{s * 0.25:g}s": float(e[:, s].mean()) for s in steps}
    out["median_at_end"] = float(np.median(e[:, -1]))
    out["max"] = float(e.max())
    out["mean"] = float(e.mean())
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "swarm.json"))
    args = ap.parse_args()
    n = 2 if args.quick else 10
    res: dict = {"machine": platform.platform(), "quick": bool(args.quick)}

    # -- speed and agreement on random held commands, no obstacles
    model = SwarmModel(SwarmParams(n_obstacles=0))
    world = model.world(np.zeros(0))
    T = model.horizon
    cmd = model.robot.random_inputs(n, np.zeros(0), np.random.default_rng(0))
    cmd = cmd.reshape(n, T, 3, 2)
    t0 = time.perf_counter()
    xb = phys.bullet_rollout(cmd, world)
    t_b = time.perf_counter() - t0
    t0 = time.perf_counter()
    reps = 20
    for _ in range(reps):
        xt = phys.twin_rollout(cmd, world)
    t_t = (time.perf_counter() - t0) / reps
    sim_s = n * T * model.params.dt * 3  # car-seconds
    res["speed"] = {
        "bullet_physics_steps_per_s": n * T * round(model.params.dt * 60) / t_b,
        "bullet_car_seconds_per_s": sim_s / t_b,
        "twin_car_seconds_per_s": sim_s / t_t,
        "twin_over_bullet": t_b / t_t,
        "bullet_s_per_trajectory": t_b / n,
        "twin_s_per_batch": t_t,
    }
    res["agreement_random"] = _errors(xt, xb, [8, 16, T])

    # -- agreement on the person's demonstrations (with the course)
    task = tasks.make("swarm-v0")
    ctx = task.sample_contexts(n, np.random.default_rng(1))
    eb, et = [], []
    for j in range(n):
        u = task.human.choice_set(ctx[j], np.random.default_rng(j))[:: 8 if args.quick else 4]
        held = task.model.held_commands(u)
        w = task.model.world(ctx[j])
        eb.append(phys.bullet_rollout(held, w))
        et.append(phys.twin_rollout(held, w))
    res["agreement_person"] = _errors(np.concatenate(et), np.concatenate(eb), [8, 16, T])

    # -- the cost of one quick cell per person
    betas = [round(0.1 * i, 1) for i in range(11)]
    res["cell"] = {}
    for tid in ("swarm-v0", "swarm-intended-v0"):
        t0 = time.perf_counter()
        r = run_repetition(
            tid,
            learners=("ours", "noise", "birl", "ideal", "ours-robust"),
            rationalities=betas,
            n_demos=10,
        )
        res["cell"][tid] = {"wall_s": time.perf_counter() - t0, **r.timings}

    print(json.dumps(res, indent=2))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
