"""Benchmark of the Franka Panda arm tasks (extra ``bullet``).

1. Forward kinematics + Jacobian of the tool: the library's batched NumPy chain against
   PyBullet (``resetJointState`` x 7, ``getLinkState`` with forward kinematics and
   ``calculateJacobian`` over the nine movable joints, one configuration at a time, as a
   per-step teleoperation loop would call it), per configuration, side by side; the largest
   difference is printed too.
2. ``model.rollout`` throughput (T = 20 control steps) for B = 1, 12, 100 and 400
   trajectories, interface and robot capability.
3. ``plan`` time (interface and robot) and the person's cost: one ``choice_set`` (which plans
   the four hypotheses once per context) and one demonstration from a cached context.
4. One ``generate_counterfactuals`` call per demonstration (noisy, sparse, consistent) and the
   number of rollouts it made.

Run: ``python benchmarks/bench_arm.py [--quick] [--out benchmarks/results/arm.json]``. Each
number is the best of a few repeats; timings on a shared machine are noisy.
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

IDS = ("arm-constraint-v0", "arm-precision-v0", "arm-coupling-v0")


def best(f, repeat: int, number: int = 1) -> float:
    """Best wall time of ``number`` calls, over ``repeat`` repeats, per call (s)."""
    out = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            f()
        out = min(out, (time.perf_counter() - t0) / number)
    return float(out)


def bench_kinematics(n: int, repeat: int) -> dict:
    import pybullet as p
    import pybullet_data

    from choiceset.tasks.arm import _panda

    ch = _panda.panda()
    q = np.random.default_rng(0).uniform(ch.lower, ch.upper, size=(n, 7))
    cid = p.connect(p.DIRECT)
    arm = p.loadURDF(
        pybullet_data.getDataPath() + "/franka_panda/panda.urdf",
        useFixedBase=True,
        physicsClientId=cid,
    )

    def bullet() -> tuple[np.ndarray, np.ndarray]:
        pos, jac = np.empty((n, 3)), np.empty((n, 6, 7))
        for k in range(n):
            for i in range(7):
                p.resetJointState(arm, i, q[k, i], physicsClientId=cid)
            s = p.getLinkState(arm, 11, computeForwardKinematics=True, physicsClientId=cid)
            lin, ang = p.calculateJacobian(
                arm, 11, [0, 0, 0], [*q[k], 0.0, 0.0], [0.0] * 9, [0.0] * 9, physicsClientId=cid
            )
            pos[k] = s[4]
            jac[k] = np.vstack([lin, ang])[:, :7]
        return pos, jac

    pb_pos, pb_jac = bullet()
    np_pos, _, np_jac = ch.jacobian(q)
    t_np = best(lambda: ch.jacobian(q), repeat)
    t_np1 = best(lambda: ch.jacobian(q[:1]), repeat, number=50)
    t_pb = best(bullet, repeat)
    p.disconnect(physicsClientId=cid)
    return {
        "configurations": n,
        "numpy_batched_us_per_config": 1e6 * t_np / n,
        "numpy_single_us": 1e6 * t_np1,
        "pybullet_us_per_config": 1e6 * t_pb / n,
        "speedup_batched": t_pb / t_np,
        "speedup_single": (t_pb / n) / t_np1,
        "max_position_difference_m": float(np.max(np.abs(np_pos - pb_pos))),
        "max_jacobian_difference": float(np.max(np.abs(np_jac - pb_jac))),
    }


def bench_task(task_id: str, repeat: int, n_ctx: int) -> dict:
    import choiceset.tasks as tasks
    from choiceset.generators import generate_counterfactuals
    from choiceset.tasks import Demonstration
    from choiceset.tasks.arm._model import _Engine

    task = tasks.make(task_id, participant=0)
    model, robot = task.model, task.model.robot
    ctxs = task.sample_contexts(n_ctx, np.random.default_rng(0))
    ctx = ctxs[0]
    out: dict = {"rollout": {}}
    for name, mdl in (("interface", model), ("robot", robot)):
        for b in (1, 12, 100, 400):
            u = mdl.random_inputs(b, ctx, np.random.default_rng(1))
            t = best(lambda mdl=mdl, u=u: mdl.rollout(u, ctx), repeat)
            out["rollout"][f"{name}_B{b}"] = {"ms": 1e3 * t, "trajectories_per_s": b / t}
    plans = {"interface": [], "robot": []}
    for c in ctxs:
        for w in model.hypotheses:
            for name, mdl in (("interface", model), ("robot", robot)):
                t0 = time.perf_counter()
                mdl.plan(w, c)
                plans[name].append(time.perf_counter() - t0)
    out["plan_s"] = {k: float(np.mean(v)) for k, v in plans.items()}
    human = task.human
    t0 = time.perf_counter()
    human.choice_set(ctxs[-1], np.random.default_rng(2))
    out["choice_set_new_context_s"] = time.perf_counter() - t0
    out["demonstration_cached_context_s"] = best(
        lambda: human.demonstrate(ctxs[-1], 1.0, np.random.default_rng(3)), repeat
    )
    calls: list[int] = []
    orig = _Engine.rollout

    def counted(self, u, c):
        calls.append(u.shape[0])
        return orig(self, u, c)

    gen_t, n_calls, n_traj = [], [], []
    for i, c in enumerate(ctxs):
        u = human.demonstrate(c, 1.0, np.random.default_rng(10 + i))
        demo = Demonstration(c, u, model.rollout(u[None], c)[0])
        calls.clear()
        _Engine.rollout = counted  # type: ignore[method-assign]
        try:
            t0 = time.perf_counter()
            generate_counterfactuals(demo, model, np.random.default_rng(i))
            gen_t.append(time.perf_counter() - t0)
        finally:
            _Engine.rollout = orig  # type: ignore[method-assign]
        n_calls.append(len(calls))
        n_traj.append(sum(calls))
    out["generators_per_demo_s"] = float(np.mean(gen_t))
    out["generators_rollout_calls_per_demo"] = float(np.mean(n_calls))
    out["generators_trajectories_per_demo"] = float(np.mean(n_traj))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "arm.json"))
    args = ap.parse_args()
    repeat, n_cfg, n_ctx = (2, 50, 1) if args.quick else (5, 200, 3)
    res = {
        "machine": platform.platform(),
        "python": platform.python_version(),
        "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
        "quick": args.quick,
        "kinematics": bench_kinematics(n_cfg, repeat),
        "tasks": {tid: bench_task(tid, repeat, n_ctx) for tid in IDS},
    }
    k = res["kinematics"]
    print(f"FK + Jacobian of the tool, {k['configurations']} configurations:")
    print(
        f"  NumPy batched {k['numpy_batched_us_per_config']:.1f} us/config, "
        f"NumPy one config {k['numpy_single_us']:.1f} us, "
        f"PyBullet {k['pybullet_us_per_config']:.1f} us/config -> "
        f"{k['speedup_batched']:.1f}x batched, {k['speedup_single']:.2f}x single"
    )
    print(
        f"  max |p_numpy - p_bullet| = {k['max_position_difference_m']:.1e} m, "
        f"max |J_numpy - J_bullet| = {k['max_jacobian_difference']:.1e}"
    )
    for tid, r in res["tasks"].items():
        print(f"{tid}:")
        ro = r["rollout"]
        print(
            "  rollout T=20 (ms): "
            + ", ".join(f"{key} {v['ms']:.1f}" for key, v in ro.items() if "interface" in key)
        )
        print(
            "                     "
            + ", ".join(f"{key} {v['ms']:.1f}" for key, v in ro.items() if "robot" in key)
        )
        print(
            f"  B=100: {ro['interface_B100']['trajectories_per_s']:.0f} trajectories/s; "
            f"plan {r['plan_s']['interface']:.3f} s (interface), "
            f"{r['plan_s']['robot']:.3f} s (robot)"
        )
        print(
            f"  person: choice set in a new context {r['choice_set_new_context_s']:.3f} s, "
            f"a demonstration in a cached one {r['demonstration_cached_context_s']:.3f} s"
        )
        print(
            f"  generators (noisy+sparse+consistent) per demonstration: "
            f"{r['generators_per_demo_s']:.3f} s, {r['generators_rollout_calls_per_demo']:.0f} "
            f"rollout calls, {r['generators_trajectories_per_demo']:.0f} trajectories"
        )
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(res, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
