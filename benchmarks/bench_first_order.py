"""The first-order push of a learner's choice sets: what its posterior does as beta -> 0.

For a demonstration xi in its set C, ``log P(xi | theta) = beta theta . (Phi(xi) - mean_C Phi)
+ O(beta^2)``. With a uniformly random person (beta = 0 picks from their choice set Xi_H) the
demonstration carries no information about the truth, so whatever a learner's posterior does
at a tiny beta is its sets' own push. Ideal's set is Xi_H itself: the push averages to zero
over the person's choices. Ours' sets are built around each demonstration: the push is a
direction fixed by the generators and the task (docs/experiments.md, "Ours at the lowest
betas").

Per task and truth, this draws ``--demos`` uniformly random members of Xi_H (each in its own
context), learns Ours and Ideal at ``beta = --beta`` (1e-3) and prints, per hypothesis, the
mean over ``--seeds`` of ``(log b(h) - log prior(h)) / beta / N``: the first-order push per
demonstration (nats per unit of beta), and the hypothesis it favours; for Ours also each
generator kind's term of it (rows ``ours:<kind>``). Never asserts.

    python benchmarks/bench_first_order.py [--tasks lavaworld-v0 lander-v0 swarm-v0]
        [--demos 10] [--seeds 4] [--beta 1e-3]

Writes benchmarks/results/first_order.json.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from choiceset.learners import learn  # noqa: E402
from choiceset.learners._builders import human_choice_set  # noqa: E402
from choiceset.tasks import Demonstration, make  # noqa: E402

HERE = Path(__file__).resolve().parent


def push(task_id: str, truth: int, n: int, seed: int, beta: float) -> dict[str, np.ndarray]:
    """Per learner, ``(log b - log prior) / beta / n`` per hypothesis for ``n`` uniformly
    random demonstrations of the person of ``task_id`` with the truth ``truth``."""
    tk = make(task_id, truth=truth)
    model, human = tk.model, tk.human
    rng = np.random.default_rng([seed, truth, 11])
    demos = []
    for ctx in np.asarray(tk.sample_contexts(n, rng), dtype=np.float64):
        xi = human_choice_set(human, model, ctx, rng)
        i = int(rng.integers(len(xi)))  # beta = 0: a uniform pick from Xi_H
        demos.append(Demonstration(ctx, xi.inputs[i], xi.states[i]))
    h = len(model.hypotheses)
    hyps = np.asarray(model.hypotheses, dtype=np.float64)
    out = {}
    for name in ("ours", "ideal"):
        res = learn(
            name,
            demos,
            model,
            beta,
            np.random.default_rng([seed, truth, 12]),
            human=human if name == "ideal" else None,
        )
        out[name] = (np.log(np.asarray(res.posterior.probs)) + np.log(h)) / beta / n
        if name == "ours" and res.info.row_kinds:
            # the push's first-order term split by kind: theta . sum_k (n_k / |C|)
            # (Phi(xi) - mean_k Phi), per demonstration, averaged over them
            cs = res.choice_sets
            for j, kinds in enumerate(res.info.row_kinds):
                f = np.asarray(cs.features[cs.offsets[j] : cs.offsets[j + 1]], np.float64)
                kinds = np.asarray(kinds)
                for kind in dict.fromkeys(kinds.tolist()):
                    if kind == "demo":
                        continue
                    sel = kinds == kind
                    part = (sel.sum() / len(kinds)) * (f[0] - f[sel].mean(axis=0)) @ hyps.T
                    key = f"ours:{kind}"
                    out[key] = out.get(key, np.zeros(h)) + part / n
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", nargs="+", default=["lavaworld-v0", "lander-v0", "swarm-v0"])
    ap.add_argument("--demos", type=int, default=10)
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--beta", type=float, default=1e-3)
    ap.add_argument("--out", type=Path, default=HERE / "results" / "first_order.json")
    args = ap.parse_args(argv)
    rows = []
    for task_id in args.tasks:
        n_h = len(make(task_id).model.hypotheses)
        for truth in range(n_h):
            t0 = time.perf_counter()
            got = [push(task_id, truth, args.demos, s, args.beta) for s in range(args.seeds)]
            names = ["ours", "ideal", *sorted({k for g in got for k in g if ":" in k})]
            for name in names:
                if not all(name in g for g in got):
                    continue
                p = np.stack([g[name] for g in got])  # (seeds, H)
                mean = p.mean(axis=0)
                row = {
                    "task": task_id,
                    "truth": truth,
                    "learner": name,
                    "push_per_demo": mean.tolist(),
                    "push_se": (p.std(axis=0, ddof=1) / np.sqrt(len(p))).tolist(),
                    "favoured": int(np.argmax(mean)),
                    "spread": float(mean.max() - mean.min()),
                }
                rows.append(row)
                print(
                    f"{task_id} truth {truth} {name:16s}: push per demo "
                    + " ".join(f"{v:+7.3f}" for v in mean)
                    + f"  favours {row['favoured']} (spread {row['spread']:.3f}; "
                    f"{time.perf_counter() - t0:.1f} s)",
                    flush=True,
                )
    args.out.parent.mkdir(exist_ok=True)
    meta = {"demos": args.demos, "seeds": args.seeds, "beta": args.beta}
    args.out.write_text(json.dumps({"settings": meta, "rows": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
