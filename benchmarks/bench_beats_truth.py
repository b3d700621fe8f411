"""Which of Ours' generators produce alternatives that beat the demonstration under the truth,
per person limitation of the generated worlds (harness-side diagnostic: it reads the truth).

Under Eq. 3 one alternative that beats the demonstration by Δ under the true reward costs
exp(-beta Δ) of the truth's likelihood, so at high beta it alone can make Ours confidently
wrong. For worlds ``0 .. n-1`` (both people), three contexts each, one demonstration at
``--beta`` per context, Ours' counterfactuals (the default sets, or those of a
``bench_truths.DESIGNS`` design) are generated from the demonstration and the robot's model
alone; per (limitation, person, generator) the script prints the mean over demonstrations of
the largest reward gain of a row over the demonstration under the truth (0 when none beats it)
and the share of demonstrations with such a row.

    PYTHONPATH=src python benchmarks/bench_beats_truth.py --n 24 [--design envelope]
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import collections  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from choiceset import tasks  # noqa: E402
from choiceset.generators import GeneratorConfig, generate_counterfactuals  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from bench_truths import DESIGNS  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=24)
    ap.add_argument("--beta", type=float, default=16.0)
    ap.add_argument("--design", default="default", choices=sorted(DESIGNS))
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    design = DESIGNS[a.design] or {}
    cfg = GeneratorConfig.from_dict(design.get("generators", {}))
    gains: dict[tuple[str, str], dict[str, list[float]]] = collections.defaultdict(
        lambda: collections.defaultdict(list)
    )
    for w in range(a.n):
        for tid in ("world-v0", "world-intended-v0"):
            task = tasks.make(tid, world=w, seed=a.seed)
            m, hu = task.model, task.human
            rng = np.random.default_rng([a.seed, w])
            truth = m.hypotheses[task.true_index]
            for c in task.sample_contexts(3, rng):
                u = np.asarray(hu.demonstrate(c, a.beta, rng)).reshape(m.horizon, m.input_dim)
                demo = tasks.Demonstration(c, u, m.rollout(u[None], c)[0])
                out = generate_counterfactuals(demo, m, rng, cfg)
                gain = (out.features - m.features(demo.states[None], c)[0]) @ truth
                labels = np.asarray(out.meta["generator"])
                for g in sorted(set(labels)):
                    gains[(hu.limitation.kind, tid)][g].append(
                        max(0.0, float(gain[labels == g].max()))
                    )
    kinds = sorted({g for v in gains.values() for g in v})
    print(f"design {a.design}, beta {a.beta}, worlds 0-{a.n - 1}: mean best gain / share > 0")
    print("| limitation | person | " + " | ".join(kinds) + " |")
    print("|---|---|" + "---|" * len(kinds))
    for (lim, tid), gs in sorted(gains.items()):
        cells = []
        for g in kinds:
            v = np.asarray(gs.get(g, []))
            cells.append(f"{v.mean():.2f} / {np.mean(v > 0):.2f}" if v.size else "-")
        print(f"| {lim} | {tid} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
