"""The report's "What the learners compared" pictures (private).

A task whose model has the optional method ``draw(ax, context, trajectories)`` (``trajectories``:
kind -> ``(B, T + 1, d)`` states) gets one figure: the demonstration of the first context of
repetition 0 at the top beta of the grid, beside the alternatives Ours and BIRL compared it
with. Everything is recomputed from the same seed streams as
:func:`~choiceset.learners.run_repetition`, so the pictured sets are the ones the learners used:
Ours' counterfactuals (by generator: ``"noisy"``, ``"sparse"``, ``"consistent"``), BIRL's random
feasible set (``"birl"``) and the planner optima (``"optimum"``).
"""

from __future__ import annotations

import html
import json
from pathlib import Path
from typing import Any

import numpy as np

from ...._errors import ChoiceSetError, ConfigError
from ...._figures import save_svg

__all__ = ["compared_section", "compared_trajectories"]


def compared_trajectories(
    task: str,
    *,
    task_params: dict | None = None,
    learners: tuple[str, ...] = ("ours", "birl"),
    rationality: float = 1.0,
    n_demos: int = 10,
    seed: int = 0,
    generators: dict | None = None,
    learner_config: dict | None = None,
    repetition: int = 0,
    context_index: int = 0,
) -> tuple[Any, np.ndarray, dict[str, np.ndarray]]:
    """``(model, context, {kind: (B, T + 1, d) states})`` of one demonstration and the sets of
    Ours and BIRL for it, exactly as :func:`~choiceset.learners.run_repetition` drew them."""
    from dataclasses import replace

    from ....learners._builders import (
        human_choice_set,
        ours_alternatives,
        planner_optima,
        random_feasible,
        resolve_generator_config,
    )
    from ....learners._config import LearnerConfig
    from ....learners._repetition import (
        demonstration_indices,
        keyed,
        learner_stream,
        repetition_streams,
    )
    from ....tasks import make
    from ....tasks._protocol import Demonstration

    if not 0 <= int(context_index) < int(n_demos):
        raise ConfigError(f"context_index must be in [0, {n_demos}), got {context_index}")
    cfg = LearnerConfig.from_dict(learner_config)
    if generators:
        cfg = replace(cfg, generators=generators)
    cfg = replace(cfg, generators=resolve_generator_config(cfg))
    tk = make(task, **(task_params or {}))
    model = tk.model
    streams = repetition_streams(task, seed, repetition)
    j = int(context_index)
    contexts = np.asarray(tk.sample_contexts(n_demos, keyed(streams["contexts"], 0)), float)
    ctx = contexts[j]
    xi_h = human_choice_set(tk.human, model, ctx, keyed(streams["human"], 0, j))
    rewards = xi_h.features @ np.asarray(model.hypotheses)[tk.true_index]
    u = keyed(streams["human"], 1, j).random()
    i = int(demonstration_indices(tk.human, rewards, np.array([float(rationality)]), u)[0])
    out: dict[str, np.ndarray] = {"demo": xi_h.states[i : i + 1]}
    if "ours" in learners:
        demo = Demonstration(ctx, xi_h.inputs[i], xi_h.states[i])
        rng = keyed(learner_stream(task, seed, repetition, "ours"), j, i)
        cf = ours_alternatives(demo, model, rng, cfg, source=j)
        labels = np.asarray([str(g) for g in cf.meta.get("generator", ["ours"] * len(cf))])
        for kind in dict.fromkeys(labels.tolist()):
            out[kind] = cf.states[labels == kind]
    if "birl" in learners:
        n = cfg.birl_size if cfg.birl_size is not None else len(xi_h)
        rng = keyed(learner_stream(task, seed, repetition, "birl"), j)
        out["birl"] = random_feasible(model, ctx, n, rng).states
        out["optimum"] = planner_optima(model, ctx).states
    return model, ctx, out


def compared_section(table: Any, manifest: dict[str, Any], out: Path) -> str:
    """HTML of the section (empty when no task in ``table`` has a ``draw`` hook); writes the
    figures to ``out/figures/<task>-compared.{png,svg}``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ....tasks import make

    config = manifest.get("config", {}) or {}
    if not len(table) or config.get("experiment", {}).get("kind", "repetition") != "repetition":
        return ""
    betas = [float(b) for b in config.get("rationalities", [])] or [1.0]
    seed = int(config.get("experiment", {}).get("seed", 0))
    learners = tuple(config.get("learners", ("ours", "birl")))
    parts = []
    seen: set[tuple[str, str]] = set()
    cols = [c for c in ("task", "task_params", "generators") if c in table.columns]
    for _, row in table[cols].drop_duplicates(subset=cols[:2]).iterrows():
        key = (str(row["task"]), str(row.get("task_params", "{}")))
        if key in seen:
            continue
        seen.add(key)
        params = json.loads(key[1] or "{}")
        try:  # a plugin's task not imported here, or its extra missing: no picture
            model = make(key[0], **params).model
        except (ChoiceSetError, ImportError):
            continue
        if not callable(getattr(model, "draw", None)):
            continue
        gens = json.loads(str(row.get("generators", "{}")) or "{}")
        model, ctx, trajs = compared_trajectories(
            key[0],
            task_params=params,
            learners=learners,
            rationality=max(betas),
            n_demos=int(config.get("n_demos", 10)),
            seed=seed,
            generators=gens or None,
            learner_config=config.get("learner_config") or None,
        )
        fig, ax = plt.subplots(figsize=(6.0, 5.5))
        model.draw(ax, ctx, trajs)
        ax.set_title(f"{key[0]}: demonstration at beta = {max(betas):g} and its alternatives")
        stem = f"{key[0].replace('/', '-')}-compared"
        if key[1] not in ("", "{}"):
            stem += f"-{len(seen)}"
        (out / "figures").mkdir(parents=True, exist_ok=True)
        png, svg = out / "figures" / f"{stem}.png", out / "figures" / f"{stem}.svg"
        fig.tight_layout()
        fig.savefig(png, dpi=110)
        save_svg(fig, svg)
        plt.close(fig)
        counts = ", ".join(f"{k}: {v.shape[0]}" for k, v in trajs.items())
        parts.append(
            f"<h3>{html.escape(key[0])}</h3>"
            f'<p><img src="figures/{png.name}" alt="{html.escape(key[0])} compared"><br>'
            f"<small>Repetition 0, context 0 ({html.escape(counts)}). "
            f'<a href="figures/{svg.name}">SVG</a></small></p>'
        )
    if not parts:
        return ""
    return (
        "<h2>What the learners compared</h2><p>For each task that can draw itself: one"
        " demonstration (the first context of repetition 0, at the top beta of the grid) and"
        " the alternatives it was compared with: Ours' noisy, sparse and consistent"
        " counterfactuals, BIRL's random feasible trajectories and the planner optima, recomputed"
        " from the run's seeds.</p>" + "".join(parts)
    )
