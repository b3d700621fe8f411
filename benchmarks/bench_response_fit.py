"""How well the response fit recovers the limited Lavaworld person (harness-side diagnostic).

For each person (``lavaworld-v0``: correction rate 0.3; ``lavaworld-intended-v0``: 0.1) and
``--n`` random contexts, one noise draw of the person's limited policy is run for every
hypothesis (the true *siblings*: same noise, each aimed at another hypothesis), one of them
aimed uniformly at random is the demonstration, and :func:`fit_response` (which sees the
demonstration and the model only) is compared with what the harness knows: the share of
demonstrations whose aimed hypothesis, gain (within 10 %) and onset are recovered, and the
reward error of a counterfactual against its true sibling under the truth (nats at
beta = 1): the share within 1 nat, the median and the 90 % quantile; and the aim evidence
(``ResponseFit.evidence``): the share of demonstrations whose aimed hypothesis is rejected by
at least 2 nats, and the mean number of the H - 1 other hypotheses that are.

    PYTHONPATH=src python benchmarks/bench_response_fit.py --n 60
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402

import numpy as np  # noqa: E402

from choiceset import tasks  # noqa: E402
from choiceset.generators import ResponseConfig, response_counterfactuals  # noqa: E402
from choiceset.generators._response import fit_response  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=60)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    cfg = ResponseConfig(enabled=True)
    print(
        "| person | aimed h recovered | gain within 10 % | onset recovered "
        "| reward error: share < 1 nat / median / 90 % (nats, beta 1) "
        "| aimed h rejected at 2 nats | others rejected (of H - 1) |"
    )
    print("|---|---|---|---|---|---|---|")
    for tid in ("lavaworld-v0", "lavaworld-intended-v0"):
        task = tasks.make(tid)
        m, hu = task.model, task.human
        rng = np.random.default_rng(a.seed)
        H = m.hypotheses.shape[0]
        rate = hu.params.correction_rate
        hit_h = hit_k = hit_t = rej_aim = rej_other = 0
        errs: list[float] = []
        n = 0
        for c in task.sample_contexts(a.n, rng):
            eps = hu.params.noise_std * rng.standard_normal((1, m.horizon, 2))
            sib = hu.policy(c, hu.optimal_states(c), np.repeat(eps, H, axis=0))
            moved = np.flatnonzero(np.abs(sib[-1] - sib[0]).sum(axis=1) > 1e-12)
            if moved.size == 0:
                continue  # the lava never seen: every sibling is the same run
            n += 1
            onset = int(moved[0])
            aimed = int(rng.integers(H))
            u = sib[aimed]
            demo = tasks.Demonstration(c, u, m.rollout(u[None], c)[0])
            fit = fit_response(demo, m, cfg)
            h, k, t0 = fit.aimed, fit.gain, fit.onset
            rej_aim += bool(fit.evidence[aimed] >= 2.0)
            rej_other += int(np.sum(np.delete(fit.evidence, aimed) >= 2.0))
            cf = response_counterfactuals(demo, m, cfg)
            hit_h += h == aimed
            hit_k += abs(k - rate) <= 0.1 * rate
            hit_t += t0 == onset
            p = cf.meta["param"].astype(int)
            true_f = m.features(m.rollout(sib[p], c), c)
            errs.extend(np.abs((cf.features - true_f) @ m.hypotheses[task.true_index]).tolist())
        e = np.asarray(errs)
        print(
            f"| {tid} | {hit_h / n:.2f} | {hit_k / n:.2f} | {hit_t / n:.2f} "
            f"| {np.mean(e < 1.0):.2f} / {np.median(e):.2f} / {np.quantile(e, 0.9):.2f} "
            f"| {rej_aim / n:.2f} | {rej_other / n:.2f} of {H - 1} |"
        )


if __name__ == "__main__":
    main()
