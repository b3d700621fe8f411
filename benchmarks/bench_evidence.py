"""What each demonstration's choice set tells the robot, with the truth permuted.

For each task and EVERY truth, demonstrations are drawn (the task's own simulated person at
rationality ``--beta``) and each learner's set is built per demonstration with the public
builders. Per demonstration, its log-likelihood over the hypotheses at ``--beta`` is
``l_h = beta theta_h . Phi(xi) - log sum_{xi' in set} exp(beta theta_h . Phi(xi'))``; the
script reports, averaged over demonstrations and truths:

- ``range``: median of max_h l_h - min_h l_h (nats): how informative one demo is at all;
- ``mono_up`` / ``mono_down``: share of demos whose likelihood is non-decreasing /
  non-increasing in the hypothesis index (Lavaworld: in the lava weight), i.e. one-sided;
- ``map_demo``: share of demos whose own likelihood peaks at the truth;
- ``beat_above`` / ``beat_below``: share of alternatives that beat the demonstration under
  some hypothesis above / below the truth (index order) but not under the truth itself;
- where the hypotheses are a one-parameter family ``a + w e`` (Lavaworld; docs/theory.md,
  "One-sided sets"): ``more``, the share of alternatives with more of ``e`` than their
  demonstration (``choiceset.sidedness``; the only evidence against large weights);
  ``more_live``, those of them that also beat the demonstration under some hypothesis (the
  others change the likelihood by a rounding error at most); ``one_sided`` /
  ``one_sided_live``, the share of demonstrations with no such alternative (for a set of only
  those the truth-averaged MAP hit rate cannot exceed H_H / H).

Run::

    PYTHONPATH=src python benchmarks/bench_evidence.py --tasks lavaworld-v0 cartpole-v0

Results go to ``benchmarks/results/evidence.json`` (or ``--out``).
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
from scipy.special import logsumexp  # noqa: E402

from bench_truths import TRUTHS  # noqa: E402  (benchmarks/ is on sys.path)
from choiceset import learners, one_parameter_family, sidedness, tasks  # noqa: E402
from choiceset.tasks import Demonstration  # noqa: E402


def _before_03(**mirror: Any) -> dict[str, Any]:
    """A learner config of the designs measured before 0.3: no response rows, no envelope."""
    return {
        "generators": {
            "mirror": mirror,
            "response": {"enabled": False},
            "envelope": {"enabled": False},
        }
    }


#: (row name, builder, learner config) compared side by side.
SETS: tuple[tuple[str, str, dict[str, Any] | None], ...] = (
    ("ours", "ours", None),
    # the default of 0.2: without the demonstrated envelope
    ("ours-0.2", "ours", {"generators": {"envelope": {"enabled": False}}}),
    ("ours-paper", "ours", _before_03(of=[], keep_noise=False)),
    ("ours-keep", "ours", _before_03(of=[], keep_noise=True)),
    ("ours-mirror", "ours", _before_03(of=["sparse", "consistent"])),
    ("noise", "noise", None),
    ("ideal", "ideal", None),
    (
        "noise-white",
        "noise",
        {"noise_deformations": {"scales": [4.0, 8.0, 16.0], "order": 0, "reference": "noise"}},
    ),
)


def _demos(task: Any, n: int, beta: float, rng: np.random.Generator) -> list[Demonstration]:
    ctx = task.sample_contexts(n, rng)
    out = []
    for c in ctx:
        u = np.asarray(task.human.demonstrate(c, beta, rng), dtype=np.float64)
        x = task.model.rollout(u[None], c)[0]
        out.append(Demonstration(c, u, x))
    return out


def _scores(cs: Any, theta: np.ndarray, beta: float, true: int) -> dict[str, float]:
    F, off = cs.features, cs.offsets
    ranges, up, down, hit, above, below = [], [], [], [], [], []
    for g in range(len(off) - 1):
        S = F[off[g] : off[g + 1]]  # first row: the demonstration
        r = beta * S @ theta.T  # (n, H)
        ll = r[0] - logsumexp(r, axis=0)
        ranges.append(float(ll.max() - ll.min()))
        d = np.diff(ll)
        up.append(float(np.all(d >= -1e-12)))
        down.append(float(np.all(d <= 1e-12)))
        hit.append(float(int(np.argmax(ll)) == true))
        alt = r[1:] > r[0][None] + 1e-12  # (n-1, H): the alternative beats the demo
        ok = ~alt[:, true]
        H = theta.shape[0]
        if alt.shape[0]:
            above.append(float(np.mean(ok & alt[:, true + 1 :].any(axis=1))) if true < H - 1 else 0)
            below.append(float(np.mean(ok & alt[:, :true].any(axis=1))) if true > 0 else 0)
    out: dict[str, float] = {}
    fam = one_parameter_family(theta)
    if fam is not None:
        groups = [F[off[g] : off[g + 1]] for g in range(len(off) - 1)]
        sd = sidedness(np.array([s[0] for s in groups]), [s[1:] for s in groups], fam.direction)
        # "more" alternatives that beat their demonstration under some hypothesis: the only
        # ones that move the likelihood against large weights by more than a rounding error
        live = [
            ((s[1:] - s[0]) @ fam.direction > 0) & np.any((s[1:] - s[0]) @ theta.T > 0, axis=1)
            for s in groups
        ]
        out = {
            "more": sd.share_more,
            "more_live": float(np.mean(np.concatenate(live))) if live else 0.0,
            "one_sided": sd.one_sided_demos / max(sd.demos, 1),
            "one_sided_live": float(np.mean([not v.any() for v in live])),
        }
    return {
        **out,
        "range": float(np.median(ranges)),
        "mono_up": float(np.mean(up)),
        "mono_down": float(np.mean(down)),
        "map_demo": float(np.mean(hit)),
        "beat_above": float(np.mean(above)) if above else 0.0,
        "beat_below": float(np.mean(below)) if below else 0.0,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", nargs="+", default=["lavaworld-v0", "cartpole-v0"])
    ap.add_argument("--n-demos", type=int, default=10)
    ap.add_argument("--beta", type=float, default=2.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    res: dict[str, Any] = {"beta": a.beta, "n_demos": a.n_demos, "seed": a.seed, "tasks": {}}
    for tid in a.tasks:
        key, values = TRUTHS[tid]
        per: dict[str, dict[str, dict[str, float]]] = {}
        for v in values:
            task = tasks.make(tid, **{key: v})
            rng = np.random.default_rng([a.seed, 7])
            demos = _demos(task, a.n_demos, a.beta, rng)
            theta = np.asarray(task.model.hypotheses, dtype=np.float64)
            for name, builder, cfg in SETS:
                lc = learners.LearnerConfig.from_dict(cfg)
                rng_b = np.random.default_rng([a.seed, 11])
                if builder == "ideal":  # the only builder handed the simulated person
                    cs, _ = learners.build_ideal(demos, task.model, task.human, rng_b, lc)
                else:
                    build = getattr(learners, f"build_{builder}")
                    cs, _ = build(demos, task.model, rng_b, lc)
                per.setdefault(name, {})[str(v)] = _scores(cs, theta, a.beta, task.true_index)
        avg = {
            name: {
                s: float(np.mean([t[s] for t in rows.values()])) for s in next(iter(rows.values()))
            }
            for name, rows in per.items()
        }
        res["tasks"][tid] = {"per_truth": per, "averaged": avg}
        print(f"## {tid} (beta {a.beta}, averaged over truths)")
        print(f"{'set':<12}" + "".join(f"{s:>11}" for s in next(iter(avg.values()))))
        for name, sc in avg.items():
            print(f"{name:<12}" + "".join(f"{x:11.3g}" for x in sc.values()))
    path = Path(a.out or Path(__file__).parent / "results" / "evidence.json")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(res, indent=1, sort_keys=True) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
