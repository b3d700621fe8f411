"""How often the discrete response rows misread the person's aim (harness-side diagnostic:
it reads the truth after the rows are made).

For ``--n`` demonstrations at ``--beta`` of a task with the truth set to ``--truth``, the
discrete response rows (``generators._discrete_response.discrete_response_rows``, the library's
default config) are made from the demonstration and the robot's model alone. A demonstration
whose rows include one for the truth had its aim read as another hypothesis; the script
prints how many, and how many of those truth rows beat the demonstration under the truth
(and by how much on average, in reward units).

    PYTHONPATH=src python benchmarks/bench_discrete_aims.py lander-intended-v0 --truth 1
"""

from __future__ import annotations

import argparse

import numpy as np

from choiceset import tasks
from choiceset.generators import ResponseConfig
from choiceset.generators._discrete_response import discrete_response_rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("task")
    ap.add_argument("--truth", type=int, default=0)
    ap.add_argument("--n", type=int, default=20)
    ap.add_argument("--beta", type=float, default=5.0)
    ap.add_argument("--seed", type=int, default=11)
    a = ap.parse_args()
    task = tasks.make(a.task, truth=a.truth)
    m, hu = task.model, task.human
    rng = np.random.default_rng(a.seed)
    misread, gains = 0, []
    for c in task.sample_contexts(a.n, rng):
        u = np.asarray(hu.demonstrate(c, a.beta, rng)).reshape(m.horizon, m.input_dim)
        x = m.rollout(u[None], c)[0]
        K, cols = discrete_response_rows(tasks.Demonstration(c, u, x), m, ResponseConfig(), 0)
        aims = [int(p) for p in cols["param"]]
        if a.truth in aims:
            misread += 1
            fk = m.features(m.rollout(K[[aims.index(a.truth)]], c), c)[0]
            gains.append(float((fk - m.features(x[None], c)[0]) @ m.hypotheses[a.truth]))
    g = np.asarray(gains)
    beats = g[g > 0]
    print(
        f"{a.task} truth {a.truth} beta {a.beta:g}: aim misread in {misread} of {a.n}; the "
        f"truth's row beats the demonstration in {beats.size}"
        + (f" (by {beats.mean():.2f} on average)" if beats.size else "")
    )


if __name__ == "__main__":
    main()
