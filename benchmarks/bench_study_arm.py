"""The study server's costs for the arm tasks (in-process, the example study arm.toml).

Per arm task: the scene (``/scene``: the rest rollout and the objects), one live-preview step
(``/preview`` of a prefix: one rollout of the padded inputs plus the trace, what the page asks
for every 100 ms at the task's 10 Hz) through FastAPI's test client, and one participant's
learning (BIRL / Noise / Ours at the example's defaults on 3 demonstrations of simulated
participant 0, then the robot's plans in the 2 replay contexts, all in the learning worker's
call ``StudyRuntime.learn``); then, as the server does between a participant's
demonstrations, each learner's alternatives of the first demonstrations prefetched
(``StudyRuntime.prefetch``) and the learning after the last one with them
(``per_learner_after_last_demo_s``: what the participant waits for, plus the queue), with the
rows compared.

    python benchmarks/bench_study_arm.py

Writes benchmarks/results/study_arm.json. Never asserts on time.
"""

from __future__ import annotations

import json
import os
import platform
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from choiceset.study import example_study, load_study
from choiceset.study._app import StudyServer, create_app
from choiceset.study._runtime import StudyRuntime
from choiceset.study._simulate import act_as_page
from choiceset.tasks import make

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

HERE = Path(__file__).resolve().parent


def _median_ms(fn, n: int) -> float:
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(ts))


def main() -> int:
    load_before = os.getloadavg()[0]
    cfg = load_study(example_study("arm"))
    out: dict = {"tasks": {}}
    with tempfile.TemporaryDirectory() as tmp:
        server = StudyServer(cfg, Path(tmp) / "b.sqlite", "tok")
        try:
            c = act_as_page(TestClient(create_app(server), base_url="http://127.0.0.1:8000"))
            c.post("/api/consent", json={"agree": True})
            rt = server.runtime
            for i, t in enumerate(cfg.tasks):
                u = np.random.default_rng(i).uniform(-1, 1, (20, 2)).tolist()
                scene_ms = _median_ms(lambda i=i: c.get(f"/api/tasks/{i}/scene?demo=0"), 20)
                preview_ms = _median_ms(
                    lambda i=i, u=u: c.post(f"/api/tasks/{i}/preview?demo=0", json={"inputs": u}),
                    40,
                )
                task = make(t.id, participant=0)
                demos = []
                for k, ctx in enumerate(rt.tasks[i].contexts):
                    inputs = task.human.demonstrate(ctx, cfg.rationality, np.random.default_rng(k))
                    x = task.model.rollout(np.asarray(inputs)[None], ctx)[0]
                    demos.append({"context": ctx, "inputs": inputs, "states": x})
                t0 = time.perf_counter()
                rows, _ = rt.learn(i, 0, [0, 1, 2], demos)
                learn_s = time.perf_counter() - t0
                # the server's prefetch: each learner's alternatives of the first demonstrations
                # while the participant records the last one, then the learning after it (fresh
                # runtimes: no cache of the learning above helps)
                # both as the server has them (``study serve`` warms every task up first): a
                # warmed runtime learning at the end, and another prefetching between the demos
                at_end = StudyRuntime(cfg)
                at_end.warm(i)
                t1 = time.perf_counter()
                at_end.learn(i, 0, [0, 1, 2], demos)
                warm_end_s = time.perf_counter() - t1
                fresh = StudyRuntime(cfg)
                fresh.warm(i)
                prefetch_s, after_s, kept = {}, {}, []
                for j, entry in enumerate(cfg.learners):
                    t1 = time.perf_counter()
                    memo = fresh.prefetch(i, 0, j, demos[:-1], {})
                    prefetch_s[entry.name] = round(time.perf_counter() - t1, 2)
                    kept.append(fresh.learn_one(i, 0, j, j, demos, memo))
                    after_s[entry.name] = round(kept[-1]["seconds"], 2)
                t1 = time.perf_counter()
                kept, _ = fresh.finish(i, 0, kept)  # the check (and its redraws) of the rows
                finish_s = time.perf_counter() - t1
                same = all(
                    a["probs"] == b["probs"] and a["replays"] == b["replays"]
                    for a, b in zip(kept, rows, strict=True)
                )
                out["tasks"][t.id] = {
                    "scene_ms": round(scene_ms, 2),
                    "preview_step_ms": round(preview_ms, 2),
                    "learn_and_plan_s": round(learn_s, 2),
                    "per_learner_s": {r["learner"]: round(r["seconds"], 2) for r in rows},
                    "prefetched_first_demos_s": prefetch_s,
                    "per_learner_after_last_demo_s": after_s,
                    "warmed_learn_and_plan_s": round(warm_end_s, 2),
                    "warmed_all_after_last_demo_s": round(sum(after_s.values()) + finish_s, 2),
                    "identical_rows": bool(same),
                }
                print(t.id, out["tasks"][t.id], flush=True)
        finally:
            server.close()
    out["machine"] = {
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
        "load_average_before": round(load_before, 2),
        "load_average_after": round(os.getloadavg()[0], 2),
    }
    (HERE / "results").mkdir(exist_ok=True)
    (HERE / "results" / "study_arm.json").write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
