"""The world benchmark: every learner on many generated worlds, compared world by world.

``world_rows(world, config)`` is the pure unit of work (``(world index, config) -> rows``):
each person of ``config.people`` demonstrates in world ``world`` of ``config.seed`` and
:func:`~choiceset.learners.run_repetition` runs the learners. :func:`benchmark` maps it over
worlds (in processes when ``jobs > 1``; the rows do not depend on ``jobs``) and
:func:`summarize` compares the learners per (person, beta):

* ``mean_log_belief``: the mean over worlds of the log score log b(theta*) (the prior scores
  ``prior_log_belief`` = mean of -log H);
* ``beats_<other>``: the share of worlds in which this learner's log score is above
  ``<other>``'s (scores within :data:`TIE_NATS` are a tie and count one half);
* ``share_of_ideal``: mean belief in the truth over mean belief of Ideal;
* ``map_hit``: mean MAP hit (ties fractional); ``confidently_wrong``: the share of worlds in
  which the MAP is wrong while the entropy is below Ideal's.
"""

from __future__ import annotations

import dataclasses
import numbers
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._errors import ConfigError
from .._validation import check_rationality
from ._world import world_sequence

#: The per-row columns of a benchmark table (besides the learner's own).
WORLD_COLUMNS = (
    "world",
    "person",
    "limitation",
    "n_hypotheses",
    "n_features",
    "state_dim",
    "input_dim",
    "horizon",
    "truth",
)
_RUN_COLUMNS = (
    "method",
    "rationality",
    "repetition",
    "belief_true",
    "log_belief",
    "map_hit",
    "entropy",
    "risk",
    "choice_set_size",
)
#: Log scores closer than this (nats) are a tie in ``beats_*`` (half a win each): at high beta
#: several learners score ~0 and their differences are rounding, not evidence.
TIE_NATS = 1e-3
_TASK_OF = {"boltzmann": "world-v0", "intended": "world-intended-v0"}


@dataclass(frozen=True)
class BenchmarkConfig:
    """What every world of a benchmark runs.

    Attributes:
        learners: learner names (``choiceset learners``); Ideal is needed for
            ``share_of_ideal`` and ``confidently_wrong``.
        rationalities: the learners' (and the Boltzmann person's) betas.
        n_demos: demonstrations (contexts) per world and repetition.
        people: ``"boltzmann"`` and/or ``"intended"``.
        seed: the benchmark seed; world i is ``world_sequence(i, seed)``.
        repetitions: repetitions per world and person.
    """

    learners: tuple[str, ...] = ("ours", "noise", "birl", "ideal")
    rationalities: tuple[float, ...] = (1.0, 5.0, 20.0)
    n_demos: int = 5
    people: tuple[str, ...] = ("boltzmann", "intended")
    seed: int = 0
    repetitions: int = 1

    def __post_init__(self) -> None:
        fix = object.__setattr__
        for name in ("learners", "people"):
            v = getattr(self, name)
            if isinstance(v, str) or not all(isinstance(s, str) for s in v) or not v:
                raise ConfigError(f"{name} must be a non-empty sequence of names, got {v!r}")
            if len(set(v)) != len(v):
                raise ConfigError(f"{name} has duplicates: {list(v)}")
            fix(self, name, tuple(v))
        for p in self.people:
            if p not in _TASK_OF:
                raise ConfigError(f"people must be among {', '.join(_TASK_OF)}, got {p!r}")
        if isinstance(self.rationalities, str) or not len(self.rationalities):
            raise ConfigError("rationalities must be a non-empty sequence of betas")
        fix(self, "rationalities", tuple(check_rationality(b) for b in self.rationalities))
        for name, low in (("n_demos", 1), ("seed", 0), ("repetitions", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < low:
                raise ConfigError(f"{name} must be an integer >= {low}, got {v!r}")
            fix(self, name, int(v))

    def to_dict(self) -> dict[str, Any]:
        return {
            k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> BenchmarkConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        bad = sorted(set(data) - known)
        if bad:
            raise ConfigError(f"unknown benchmark setting(s) {bad}; known: {sorted(known)}")
        return cls(**data)


def _config(config: BenchmarkConfig | dict[str, Any] | None) -> BenchmarkConfig:
    if config is None:
        return BenchmarkConfig()
    if isinstance(config, BenchmarkConfig):
        return config
    if isinstance(config, dict):
        return BenchmarkConfig.from_dict(config)
    raise ConfigError(f"config must be a BenchmarkConfig or a mapping, got {type(config).__name__}")


def run_seed(world: int, seed: int) -> int:
    """The ``run_repetition`` seed of world ``world``: its own stream, so worlds share no
    random numbers (their contexts, demonstrations and counterfactuals are independent)."""
    return int(world_sequence(world, seed).generate_state(1, dtype=np.uint32)[0])


def world_rows(
    world: int,
    config: BenchmarkConfig | dict[str, Any] | None = None,
    *,
    generators: dict | None = None,
    learner_config: dict | None = None,
) -> list[dict]:
    """All rows of one world: every person, repetition, learner and beta (a pure function).

    Each row has :data:`WORLD_COLUMNS` (the world's sizes, its person and their limitation,
    recorded by the harness: no learner sees them) and the learner's ``method, rationality,
    repetition, belief_true, log_belief, map_hit, entropy, risk, choice_set_size``.
    ``generators`` and ``learner_config`` are passed to
    :func:`~choiceset.learners.run_repetition` (``None``: its defaults).
    """
    from ..learners import run_repetition
    from ..tasks import make

    cfg = _config(config)
    if isinstance(world, bool) or not isinstance(world, numbers.Integral) or world < 0:
        raise ConfigError(f"world must be an integer >= 0, got {world!r}")
    out: list[dict] = []
    for person in cfg.people:
        task_id = _TASK_OF[person]
        params = {"world": int(world), "seed": cfg.seed}
        task = make(task_id, **params)
        model = task.model
        info = {
            "world": int(world),
            "person": person,
            "limitation": task.human.limitation.kind,
            "n_hypotheses": int(model.hypotheses.shape[0]),
            "n_features": len(model.feature_names),
            "state_dim": int(model.position_dim),
            "input_dim": int(model.input_dim),
            "horizon": int(model.horizon),
            "truth": int(task.true_index),
        }
        for rep in range(cfg.repetitions):
            res = run_repetition(
                task_id,
                task_params=params,
                learners=cfg.learners,
                rationalities=list(cfg.rationalities),
                n_demos=cfg.n_demos,
                repetition=rep,
                seed=run_seed(int(world), cfg.seed),
                generators=generators or None,
                learner_config=learner_config or None,
            )
            for row in res.rows:
                out.append({**info, **{k: row[k] for k in _RUN_COLUMNS}})
    return out


@dataclass(frozen=True)
class WorldBenchmark:
    """A benchmark's rows (``table``, one per world, person, repetition, learner and beta),
    its comparison (``summary``, :func:`summarize`) and its ``config``."""

    table: Any  # pandas.DataFrame
    summary: Any  # pandas.DataFrame
    config: BenchmarkConfig


def benchmark(
    n_worlds: int,
    learners: Sequence[str] = ("ours", "noise", "birl", "ideal"),
    rationalities: Sequence[float] = (1.0, 5.0, 20.0),
    n_demos: int = 5,
    seed: int = 0,
    jobs: int = 1,
    people: Sequence[str] = ("boltzmann", "intended"),
    repetitions: int = 1,
    first_world: int = 0,
    progress: bool = False,
) -> WorldBenchmark:
    """Run the learners on worlds ``first_world .. first_world + n_worlds - 1``.

    The same arguments give the same table with any ``jobs`` (each world is computed by the
    pure :func:`world_rows`; rows are ordered by world). ``progress``: worlds done on stderr
    (a bar on a terminal, else a plain line at least every 30 s).
    """
    import pandas as pd

    cfg = BenchmarkConfig(
        tuple(learners), tuple(rationalities), n_demos, tuple(people), seed, repetitions
    )
    for name, v, low in (
        ("n_worlds", n_worlds, 1),
        ("jobs", jobs, 1),
        ("first_world", first_world, 0),
    ):
        if isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < low:
            raise ConfigError(f"{name} must be an integer >= {low}, got {v!r}")
    from ..learners import get_learner

    for name in cfg.learners:  # an unknown name fails here, before any world is computed
        get_learner(name)
    worlds = list(range(int(first_world), int(first_world) + int(n_worlds)))
    from ..experiments._engine import _progress

    parts = []
    with _progress(len(worlds), progress, unit="worlds") as advance:
        if int(jobs) == 1:
            for w in worlds:
                parts.append(world_rows(w, cfg))
                advance()
        else:
            import multiprocessing

            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(int(jobs), mp_context=ctx) as ex:
                for part in ex.map(world_rows, worlds, [cfg] * len(worlds)):
                    parts.append(part)
                    advance()
    table = pd.DataFrame([r for part in parts for r in part])
    return WorldBenchmark(table, summarize(table), cfg)


def summarize(table: Any, by: Sequence[str] = ()) -> Any:
    """Per (person, rationality, method): the comparison of the module doc, as a DataFrame.

    Per world a learner's score is its mean over repetitions; shares are over worlds. A row's
    own ``beats_<method>`` is missing (NaN in pandas, null in JSON), as are ``share_of_ideal``
    and ``confidently_wrong`` when Ideal did not run. ``by``
    adds grouping columns of the table, e.g. ``("limitation",)`` for one comparison per kind
    of person.
    """
    import pandas as pd

    t = pd.DataFrame(table)
    extra = [by] if isinstance(by, str) else list(by)
    need = {
        "world",
        "person",
        "rationality",
        "method",
        "log_belief",
        "belief_true",
        "map_hit",
        "entropy",
        "n_hypotheses",
        *extra,
    }
    missing = sorted(need - set(t.columns))
    if missing:
        raise ConfigError(f"the benchmark table lacks columns {missing}")
    if t.empty:
        raise ConfigError("the benchmark table is empty")
    risk = t["risk"].astype(float) if "risk" in t else pd.Series(np.nan, index=t.index)
    t = t.assign(
        prior=-np.log(t["n_hypotheses"].astype(float)),
        wrong_confident=(t["map_hit"] == 0.0) & (risk < 0.0),
    )
    keys = ["person", *extra, "rationality"]
    per_world = (
        t.groupby([*keys, "method", "world"], sort=False)[
            ["log_belief", "belief_true", "map_hit", "prior", "wrong_confident", "entropy"]
        ]
        .mean()
        .reset_index()
    )
    methods = list(dict.fromkeys(t["method"]))
    rows = []
    for key, grp in per_world.groupby(keys, sort=False):
        wide = grp.pivot(index="world", columns="method", values="log_belief")
        bel = grp.pivot(index="world", columns="method", values="belief_true")
        for m in methods:
            if m not in wide:
                continue
            g = grp[grp["method"] == m]
            row: dict[str, Any] = dict(zip(keys, key, strict=True))
            row["rationality"] = float(row["rationality"])
            row.update(
                {
                    "method": m,
                    "n_worlds": int(g.shape[0]),
                    "mean_log_belief": float(g["log_belief"].mean()),
                    "prior_log_belief": float(g["prior"].mean()),
                    "mean_belief": float(g["belief_true"].mean()),
                    "map_hit": float(g["map_hit"].mean()),
                    "share_of_ideal": float(bel[m].mean() / bel["ideal"].mean())
                    if "ideal" in bel and bel["ideal"].mean() > 0
                    else None,
                    "confidently_wrong": float(g["wrong_confident"].mean())
                    if "ideal" in methods
                    else None,
                }
            )
            for other in methods:
                if other == m or other not in wide:
                    continue
                a, b = wide[m].to_numpy(), wide[other].to_numpy()
                tie = np.abs(a - b) <= TIE_NATS
                row[f"beats_{other}"] = float(np.mean((a > b) & ~tie) + 0.5 * np.mean(tie))
            rows.append(row)
    return pd.DataFrame(rows)


#: Labelled values of the log score's symmetric-log axis (nats).
_LOG_SCORE_TICKS = (0.0, -0.5, -1.0, -2.0, -5.0, -10.0, -20.0, -50.0, -100.0, -200.0, -500.0)


def plot_benchmark(summary: Any, path: Any = None) -> Any:
    """A figure of a summary: mean log score (top) and the confidently-wrong share (bottom)
    against beta, one column per person, one line per learner; saved to ``path`` if given.

    The log score's axis is symmetric-log (linear within 1 nat of 0): a learner that is
    certain and wrong in some worlds has a mean of tens of nats below the prior, and on a
    linear axis the others' differences from the prior (tenths of a nat) would not show."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pandas as pd

    s = pd.DataFrame(summary)
    people = list(dict.fromkeys(s["person"]))
    fig, axes = plt.subplots(2, len(people), figsize=(5 * len(people), 7), squeeze=False)
    for col, person in enumerate(people):
        sp = s[s["person"] == person]
        top, bottom = axes[0, col], axes[1, col]
        for m in dict.fromkeys(sp["method"]):
            g = sp[sp["method"] == m].sort_values("rationality")
            top.plot(g["rationality"], g["mean_log_belief"], marker="o", label=m)
            if g["confidently_wrong"].notna().all():
                bottom.plot(g["rationality"], g["confidently_wrong"], marker="o", label=m)
        prior = sp.groupby("rationality")["prior_log_belief"].mean()
        top.plot(prior.index, prior.to_numpy(), "k--", label="prior")
        n = int(sp["n_worlds"].max())
        top.set_title(f"{person} person, {n} worlds")
        top.set_ylabel("mean log belief in the truth (symlog)")
        top.set_yscale("symlog", linthresh=1.0)
        low = float(np.nanmin(sp["mean_log_belief"].to_numpy(np.float64), initial=-1.0))
        ticks = [t for t in _LOG_SCORE_TICKS if t >= min(low, -1.0) * 1.5]
        top.set_yticks(ticks, [f"{t:g}" for t in ticks])
        bottom.set_ylabel("share confidently wrong")
        for ax in (top, bottom):
            ax.set_xscale("log")
            ax.set_xlabel("beta")
            ax.grid(alpha=0.3)
        top.legend(fontsize=8)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=120)
    return fig


def save_benchmark(result: WorldBenchmark, folder: Any) -> dict[str, str]:
    """Write a benchmark to ``folder``: ``table.parquet`` (every row), ``summary.csv`` and
    ``summary.json`` (:func:`summarize`), ``config.json`` and ``figure.png``. Returns the paths."""
    import json
    from pathlib import Path

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    paths = {
        "table": out / "table.parquet",
        "summary_csv": out / "summary.csv",
        "summary_json": out / "summary.json",
        "config": out / "config.json",
        "figure": out / "figure.png",
    }
    result.table.to_parquet(paths["table"], index=False)
    result.summary.to_csv(paths["summary_csv"], index=False, float_format="%.4f")
    paths["summary_json"].write_text(
        result.summary.to_json(orient="records", indent=1, double_precision=6) + "\n"
    )
    paths["config"].write_text(json.dumps(result.config.to_dict(), indent=1) + "\n")
    import matplotlib.pyplot as plt

    plt.close(plot_benchmark(result.summary, paths["figure"]))
    return {k: str(v) for k, v in paths.items()}


def load_table(*folders: Any) -> Any:
    """The concatenated ``table.parquet`` of benchmark folders (e.g. two runs of disjoint
    world ranges), for :func:`summarize`."""
    from pathlib import Path

    import pandas as pd

    if not folders:
        raise ConfigError("give at least one benchmark folder")
    return pd.concat(
        [pd.read_parquet(Path(f) / "table.parquet") for f in folders], ignore_index=True
    )
