"""How large the demonstrations' inputs are in each generated world, against how the learners do.

Ours' counterfactuals stay within the input envelope of their demonstration (docs/generators.md,
"The demonstrated envelope"). A person who barely moves, because the truth dislikes effort,
gives demonstrations whose envelope leaves no room for what they would do under another
hypothesis: Ours cannot tell "will not push" from "cannot push" and stays unsure, where BIRL
(any feasible trajectory) is certain. This redraws each world's demonstrations exactly as the
benchmark does (the same streams), measures the largest absolute input over a world's
demonstrations, and joins it with a results table's scores at the top beta.

Usage::

    python benchmarks/bench_worlds_envelope.py --results RUN/results/results.parquet \\
        [--n 100] [--small 0.3] [--out benchmarks/results/worlds_envelope.json]

``--results`` is a results folder's ``results.parquet`` (rows with ``task = "worlds"``) or a
``choiceset worlds`` ``table.parquet``; the worlds' seed, demonstrations and betas must be the
shipped spec's (seed 0, 4 demonstrations, top beta 16).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd

from choiceset.learners import repetition_streams
from choiceset.learners._builders import human_choice_set
from choiceset.learners._repetition import demonstration_indices, keyed
from choiceset.tasks import make
from choiceset.worlds._benchmark import _TASK_OF, run_seed


def demo_max_input(world: int, person: str, n_demos: int, beta: float, seed: int) -> dict:
    """The largest |input| over the world's demonstrations at ``beta`` and the truth's effort
    weight (the draws of ``run_repetition``, repetition 0)."""
    tid = _TASK_OF[person]
    tk = make(tid, world=world, seed=seed)
    model = tk.model
    streams = repetition_streams(tid, run_seed(world, seed), 0)
    ctx = np.asarray(tk.sample_contexts(n_demos, keyed(streams["contexts"], 0)), float)
    truth = np.asarray(model.hypotheses)[tk.true_index]
    top = 0.0
    for j in range(n_demos):
        xi_h = human_choice_set(tk.human, model, ctx[j], keyed(streams["human"], 0, j))
        u = keyed(streams["human"], 1, j).random()
        i = int(demonstration_indices(tk.human, xi_h.features @ truth, np.array([beta]), u)[0])
        top = max(top, float(np.abs(xi_h.inputs[i]).max()))
    names = list(model.feature_names)
    effort = float(truth[names.index("effort0")]) if "effort0" in names else float("nan")
    return {"world": world, "person": person, "demo_max_input": top, "effort_weight": effort}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--results", required=True)
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--small", type=float, default=0.3, help="'small' demonstrations: below")
    default_out = Path(__file__).with_name("results") / "worlds_envelope.json"
    ap.add_argument("--out", default=str(default_out))
    args = ap.parse_args()
    rows = pd.read_parquet(args.results)
    if "task" in rows.columns:
        rows = rows[rows["task"] == "worlds"]
    top_beta = float(rows["rationality"].max())
    at = rows[rows["rationality"] == top_beta]
    g = at.groupby(["person", "world", "method"]).agg(
        lb=("log_belief", "mean"), ent=("entropy", "mean"), h=("n_hypotheses", "first")
    )
    wide = g.unstack("method")
    scores = pd.DataFrame(
        {
            "ours": wide["lb"]["ours"],
            "birl": wide["lb"]["birl"],
            "ours_entropy_share": wide["ent"]["ours"] / np.log(wide["h"]["ours"]),
        }
    ).reset_index()
    scores["world"] = scores["world"].astype(int)
    sizes = pd.DataFrame(
        [
            demo_max_input(w, p, 4, top_beta, 0)
            for w in range(args.n)
            for p in sorted(set(scores["person"]))
        ]
    )
    m = sizes.merge(scores, on=["person", "world"])
    m["birl_wins"] = (m["birl"] - m["ours"]) > 1e-3
    m["small"] = m["demo_max_input"] < args.small
    out: dict = {
        "results": Path(args.results).name,
        "top_beta": top_beta,
        "small_below": args.small,
    }
    for (person, small), sub in m.groupby(["person", "small"]):
        key = f"{person}/{'small' if small else 'large'}"
        out[key] = {
            "worlds": len(sub),
            "birl_beats_ours": float(sub["birl_wins"].mean()),
            "ours_entropy_share": float(sub["ours_entropy_share"].mean()),
            "truth_effort_weight": float(sub["effort_weight"].mean()),
            "ours_log_belief": float(sub["ours"].mean()),
            "birl_log_belief": float(sub["birl"].mean()),
        }
        print(key, json.dumps(out[key]))
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
