"""The world benchmark's spec section, cells, claims and report section (private).

``[worlds]`` runs :func:`choiceset.worlds.world_rows` on worlds ``first .. first + n - 1`` of
``seed``: one ``"worlds"`` cell per world (every person, repetition, learner and beta of that
world), pure and seeded by ``(world, seed)`` alone, so the rows are the same with any number of
workers. Its rows carry ``cell_kind = "worlds"``, ``task = "worlds"``, ``repetition`` = the
world index (the engine's unit) and ``world_repetition`` (the repetition within the world).

Claims, per person at the top beta, one unit per world (a world's score is its mean over
repetitions):

* "Ours beats Noise / BIRL on mean log score in >= 75 % of worlds": Ours wins a world when its
  log score log b(theta*) is more than :data:`~choiceset.worlds._benchmark.TIE_NATS` above the
  other's; ties are dropped and the wins are tested with an exact one-sided binomial test of
  H0 "share of wins <= 0.75";
* "Ours is confidently wrong (MAP wrong, entropy below Ideal's) in <= 10 % of worlds": a world
  counts when it is so in more than half its repetitions; exact one-sided binomial test of H0
  "share >= 0.10";
* "Ours' mean log score is above the prior's" (-log H): a paired t-test of the mean over worlds
  of Ours' log score minus the prior's (a claim about a proper score's expectation; the
  Wilcoxon p, the median and how many worlds are above the prior beside it).

A share claim is *underpowered* when even the most favourable count over that many worlds
could not reach p < alpha (at 0.05: 11 non-tied worlds for 75 %, 29 worlds for 10 %); the
mean's claim below 6 worlds.
"""

from __future__ import annotations

import html
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ...._errors import ConfigError
from ..._checks import LIMITS, boolean, check_keys, err, integer, rationality_grid, table
from ..._checks import names as _core_names

#: The ``cell_kind`` of the benchmark's rows.
WORLDS_ROW_KIND = "worlds"

_KEYS = {
    "enabled",
    "n",
    "first",
    "seed",
    "learners",
    "rationalities",
    "n_demos",
    "people",
    "repetitions",
    "optional",
}
#: Most worlds one spec may ask for (documented in docs/experiments.md).
MAX_WORLDS = 100_000
#: The person of each world task.
_TASK_OF = {"boltzmann": "world-v0", "intended": "world-intended-v0"}

#: ``(claim, test, other learner, threshold)`` of every world-benchmark claim.
WORLDS_CLAIMS: tuple[tuple[str, str, str | None, float | None], ...] = (
    ("Ours beats Noise on mean log score in >= 75 % of worlds", "beats", "noise", 0.75),
    ("Ours beats BIRL on mean log score in >= 75 % of worlds", "beats", "birl", 0.75),
    (
        "Ours is confidently wrong (MAP wrong, entropy below Ideal's) in <= 10 % of worlds",
        "wrong",
        "ideal",
        0.10,
    ),
    ("Ours' mean log score is above the prior's", "prior", None, None),
)


@dataclass(frozen=True)
class WorldEntry:
    """The world task of one person (``world-v0``, ``world-intended-v0``): an entry that is
    skipped, and listed, when ``optional`` and the task cannot run here."""

    id: str
    optional: bool = False


@dataclass(frozen=True)
class WorldsConfig:
    """``[worlds]`` (see ``docs/experiments.md``).

    Attributes:
        enabled: run the cells (``false`` keeps the section in the spec and runs nothing).
        n: number of worlds; ``first``: the index of the first.
        seed: the benchmark seed (world i is ``world_sequence(i, seed)``).
        learners, rationalities, n_demos, people, repetitions: the
            :class:`~choiceset.worlds.BenchmarkConfig` of every world.
        optional: skip (and report) a world task that cannot run here instead of an error.
    """

    enabled: bool = True
    n: int = 20
    first: int = 0
    seed: int = 0
    learners: tuple[str, ...] = ("ours", "noise", "birl", "ideal")
    rationalities: tuple[float, ...] = (1.0, 5.0, 20.0)
    n_demos: int = 5
    people: tuple[str, ...] = ("boltzmann", "intended")
    repetitions: int = 1
    optional: bool = False

    def benchmark(self, people: tuple[str, ...] | None = None) -> dict[str, Any]:
        """The :class:`~choiceset.worlds.BenchmarkConfig` of every cell, as a dict."""
        from ....worlds import BenchmarkConfig

        return BenchmarkConfig(
            learners=self.learners,
            rationalities=self.rationalities,
            n_demos=self.n_demos,
            people=self.people if people is None else people,
            seed=self.seed,
            repetitions=self.repetitions,
        ).to_dict()


@dataclass(frozen=True)
class WorldsSection:
    """The benchmark's part of a spec (``spec.section("worlds")``): ``None`` when the spec has
    no ``[worlds]``."""

    worlds: WorldsConfig | None = None

    def entries(self) -> tuple[WorldEntry, ...]:
        w = self.worlds
        if w is None or not w.enabled:
            return ()
        return tuple(WorldEntry(_TASK_OF[p], w.optional) for p in w.people)


def parse_worlds(raw: Any, src: str) -> WorldsSection:
    """``[worlds]`` validated (errors name the key path, e.g. ``worlds.n_demos``)."""
    if raw is None:
        return WorldsSection()
    from ....learners import LEARNERS

    w = table(src, "worlds", raw)
    check_keys(src, "worlds", w, _KEYS)
    d = WorldsConfig()
    cfg = WorldsConfig(
        enabled=boolean(src, "worlds.enabled", w.get("enabled", d.enabled)),
        n=integer(src, "worlds.n", w.get("n", d.n), 1, MAX_WORLDS),
        first=integer(src, "worlds.first", w.get("first", d.first), 0, 2**31 - 1),
        seed=integer(src, "worlds.seed", w.get("seed", d.seed), 0, 2**63 - 1),
        learners=_core_names(
            src, "worlds.learners", w.get("learners", list(d.learners)), LEARNERS, "learner"
        ),
        rationalities=rationality_grid(
            w.get("rationalities", list(d.rationalities)), src, "worlds.rationalities"
        ),
        n_demos=integer(src, "worlds.n_demos", w.get("n_demos", d.n_demos), 1, LIMITS["n_demos"]),
        people=_core_names(
            src, "worlds.people", w.get("people", list(d.people)), _TASK_OF, "person"
        ),
        repetitions=integer(
            src,
            "worlds.repetitions",
            w.get("repetitions", d.repetitions),
            1,
            LIMITS["experiment.repetitions"],
        ),
        optional=boolean(src, "worlds.optional", w.get("optional", d.optional)),
    )
    if "ours" not in cfg.learners:
        raise err(src, "worlds.learners", "must include 'ours' (every claim is about Ours)")
    try:
        cfg.benchmark()
    except ConfigError as exc:
        raise err(src, "worlds", str(exc)) from None
    return WorldsSection(cfg)


def worlds_to_dict(section: WorldsSection) -> dict[str, Any]:
    """The section as spec keys; ``{}`` for a spec without ``[worlds]``."""
    w = section.worlds
    if w is None:
        return {}
    return {
        "worlds": {
            "enabled": w.enabled,
            "n": w.n,
            "first": w.first,
            "seed": w.seed,
            "learners": list(w.learners),
            "rationalities": list(w.rationalities),
            "n_demos": w.n_demos,
            "people": list(w.people),
            "repetitions": w.repetitions,
            "optional": w.optional,
        }
    }


def expand_world_cells(section: WorldsSection, spec: Any, ids: list[str]) -> list[dict[str, Any]]:
    """One ``"worlds"`` cell per (generator setting, world), for the people whose world task
    is in ``ids``; the spec's ``[generators]`` and ``[learner_config]`` reach the learners as
    in the simulation's cells."""
    from ..._cells import SCHEMA_VERSION

    w = section.worlds
    if w is None or not w.enabled:
        return []
    people = tuple(p for p in w.people if _TASK_OF[p] in ids)
    if not people:
        return []
    bench = w.benchmark(people)
    return [
        {
            "schema": SCHEMA_VERSION,
            "kind": "worlds",
            "task": "worlds",
            "world": i,
            "repetition": i,
            "benchmark": bench,
            "generators": dict(gen),
            "learner_config": dict(spec.learner_config),
        }
        for gen in spec.generators
        for i in range(w.first, w.first + w.n)
    ]


def world_cell(cell: dict[str, Any]) -> tuple[list[dict[str, Any]], dict[str, float]]:
    """The ``"worlds"`` cell kind: :func:`~choiceset.worlds.world_rows` of one world."""
    import time

    from ...._threads import single_blas_thread
    from ....worlds import BenchmarkConfig, world_rows

    cfg = BenchmarkConfig.from_dict(dict(cell["benchmark"]))

    @single_blas_thread
    def run() -> tuple[list[dict[str, Any]], dict[str, float]]:
        t0 = time.perf_counter()
        rows = world_rows(
            int(cell["world"]),
            cfg,
            generators=cell.get("generators") or None,
            learner_config=cell.get("learner_config") or None,
        )
        # the engine's unit is the world: ``repetition`` is the world index (the store checks
        # that a cell's rows carry its repetition); world_rows' own is ``world_repetition``
        out = [
            {
                "cell_kind": WORLDS_ROW_KIND,
                "task": "worlds",
                "seed": cfg.seed,
                **{k: v for k, v in r.items() if k != "repetition"},
                "repetition": int(cell["world"]),
                "world_repetition": r["repetition"],
            }
            for r in rows
        ]
        return out, {"world": time.perf_counter() - t0}

    return run()


# --------------------------------------------------------------------------------------------
# claims


def _min_worlds(p0: float, alpha: float) -> int:
    """Fewest units at which the most favourable count gives a one-sided binomial p < alpha
    (all wins against H0 share <= p0: p = p0**n; no hit against H0 share >= p0: (1-p0)**n)."""
    return math.floor(math.log(alpha) / math.log(p0)) + 1


def _per_world(t: Any, values: str) -> Any:
    """``world x method`` table of the mean of ``values`` over repetitions."""
    return t.pivot_table(index="world", columns="method", values=values, aggfunc="mean")


def _beats(t: Any, other: str, method: str = "ours") -> dict[str, Any]:
    from ....worlds._benchmark import TIE_NATS

    wide = _per_world(t, "log_belief")
    pair = wide[[method, other]].dropna()
    d = (pair[method] - pair[other]).to_numpy(np.float64)
    wins, losses = int(np.sum(d > TIE_NATS)), int(np.sum(d < -TIE_NATS))
    n = int(d.size)
    return {
        "n": n,
        "wins": wins,
        "losses": losses,
        "ties": n - wins - losses,
        "share": (wins + 0.5 * (n - wins - losses)) / n if n else math.nan,
        "d": d,
    }


def _wrong(t: Any) -> dict[str, Any]:
    ours = t[t["method"] == "ours"]
    risk = ours["risk"].astype(np.float64)
    flag = ((ours["map_hit"].astype(np.float64) == 0.0) & (risk < 0.0)).astype(np.float64)
    frac = flag.groupby(ours["world"]).mean()
    n = int(frac.size)
    return {"n": n, "k": int(np.sum(frac.to_numpy() > 0.5)), "share": float(frac.mean())}


def _prior_diff_by_world(t: Any) -> Any:
    """Per world (a pandas Series): Ours' log score minus the prior's, ``-log H``."""
    ours = t[t["method"] == "ours"]
    g = ours.groupby("world")
    score = g["log_belief"].mean()
    prior = -np.log(g["n_hypotheses"].first().astype(np.float64))
    return score - prior


def _prior_diff(t: Any) -> np.ndarray:
    return _prior_diff_by_world(t).to_numpy(np.float64)


def _worst_worlds(t: Any, k: int = 3) -> str:
    """The ``k`` worlds where Ours' log score is lowest against the prior's, with their
    limitation: where a mean is carried by a few confident errors, which worlds they are."""
    ours = t[t["method"] == "ours"]
    lim = ours.groupby("world")["limitation"].first() if "limitation" in ours.columns else None
    worst = _prior_diff_by_world(t).sort_values().head(k)
    parts = [
        f"{int(w)} ({lim[w]}, {v:+.3g})" if lim is not None else f"{int(w)} ({v:+.3g})"
        for w, v in worst.items()
        if math.isfinite(float(v))
    ]
    if not parts:
        return ""
    return f"; lowest worlds (limitation, nats above the prior): {', '.join(parts)}"


def _binom_p(k: int, n: int, p0: float, alternative: str) -> float:
    from scipy import stats

    return float(stats.binomtest(k, n, p0, alternative=alternative).pvalue) if n else math.nan


def _fmt(v: float) -> str:
    return "nan" if not math.isfinite(v) else f"{v:.3g}"


def _groups(rows: Any) -> list[tuple[str, str, Any]]:
    """``(generator-setting label, person, rows)`` per generator setting and person."""
    from ..._claims import setting_label

    gens = rows["generators"] if "generators" in rows else None
    out = []
    for g in dict.fromkeys(gens) if gens is not None else [None]:
        part = rows if g is None else rows[gens == g]
        label = setting_label("", str(g)) if g is not None else ""
        for person in dict.fromkeys(part["person"]):
            out.append((label, str(person), part[part["person"] == person]))
    return out


def worlds_claims(rows: Any, alpha: float = 0.05) -> Any:
    """Claims rows (:data:`~choiceset.experiments._claims.CLAIM_COLUMNS`) of benchmark rows:
    the :data:`WORLDS_CLAIMS` per person at the top beta (see the module doc for the tests)."""
    import pandas as pd

    from ..._claims import (
        CLAIM_COLUMNS,
        MIN_WILCOXON_N,
        bulk_text,
        not_tested,
        paired_stats,
        stat_columns,
        verdict,
    )

    out: list[dict[str, Any]] = []
    if not len(rows):
        return pd.DataFrame(out, columns=list(CLAIM_COLUMNS))
    for gen, person, sub in _groups(rows):
        betas = sorted({float(b) for b in sub["rationality"]})
        top = betas[-1]
        at = {b: sub[sub["rationality"].astype(float) == b] for b in betas}
        methods = set(sub["method"].unique())
        for text, test, other, thr in WORLDS_CLAIMS:
            row: dict[str, Any] = {
                "task": "worlds",
                "setting": f"{person} person, beta={top:g}" + (f"; {gen}" if gen else ""),
                "claim": text,
            }
            need = ["ours"] + ([other] if other else [])
            missing = [m for m in need if m not in methods]
            if missing:
                out.append(not_tested(row, f"learner(s) {', '.join(missing)} not run"))
                continue
            t = at[top]
            if test == "beats":
                assert other is not None and thr is not None
                b = _beats(t, other)
                n_eff = b["wins"] + b["losses"]
                p = _binom_p(b["wins"], n_eff, thr, "greater")
                low = _min_worlds(thr, alpha)
                s = paired_stats(b["d"])
                ok = math.isfinite(p) and p < alpha
                v = "underpowered" if n_eff < low else ("reproduced" if ok else "not reproduced")
                share = b["share"]
                se = math.sqrt(share * (1 - share) / b["n"]) if b["n"] else math.nan
                by = "; ".join(f"{x:g}: {_fmt(_beats(at[x], other)['share'])}" for x in betas)
                detail = (
                    f"share of worlds Ours wins (ties half) = {share:.3f}: {b['wins']} wins,"
                    f" {b['ties']} ties (|difference| <= 1e-3 nats), {b['losses']} losses of"
                    f" {b['n']} worlds; verdict: exact one-sided binomial test of"
                    f" wins/(wins + losses) > {thr:g} (ties dropped), p = {_fmt(p)},"
                    f" underpowered below {low} non-tied worlds; mean difference"
                    f" {_fmt(s['effect'])} nats (Wilcoxon p of the per-world differences"
                    " beside it, not the verdict's test)"
                )
                if "ideal" in methods and other != "ideal":
                    # the exact Bayes posterior for the Boltzmann person: how far the share
                    # itself can be reached by inference that is right on average
                    from ..._spec import METHODS

                    ref = _beats(t, other, "ideal")
                    detail += (
                        f"; for reference Ideal beats {METHODS.get(other, other)} in"
                        f" {_fmt(ref['share'])} of the"
                        f" worlds ({ref['wins']} wins, {ref['ties']} ties, {ref['losses']}"
                        " losses)"
                    )
                row.update(
                    effect=share,
                    se=se,
                    n=b["n"],
                    wilcoxon_p=s["wilcoxon_p"],
                    ttest_p=s["ttest_p"],
                    verdict=v,
                    by_beta=by,
                    detail=detail,
                )
            elif test == "wrong":
                assert thr is not None
                w = _wrong(t)
                p = _binom_p(w["k"], w["n"], thr, "less")
                low = _min_worlds(1.0 - thr, alpha)
                ok = math.isfinite(p) and p < alpha
                v = "underpowered" if w["n"] < low else ("reproduced" if ok else "not reproduced")
                by = "; ".join(f"{x:g}: {_fmt(_wrong(at[x])['share'])}" for x in betas)
                row.update(
                    effect=w["share"],
                    se=math.sqrt(w["share"] * (1 - w["share"]) / w["n"]) if w["n"] else math.nan,
                    n=w["n"],
                    wilcoxon_p=math.nan,
                    ttest_p=math.nan,
                    verdict=v,
                    by_beta=by,
                    detail=(
                        f"{w['k']} of {w['n']} worlds confidently wrong (in more than half"
                        f" their repetitions); verdict: exact one-sided binomial test of the"
                        f" share < {thr:g}, p = {_fmt(p)}, underpowered below {low} worlds"
                    ),
                )
            else:
                d = _prior_diff(t)
                s = paired_stats(d)
                by = "; ".join(f"{x:g}: {_fmt(float(np.mean(_prior_diff(at[x]))))}" for x in betas)
                note = f"; {s['note']}" if s.get("note") else ""
                row.update(
                    **stat_columns(s),
                    verdict=verdict(s, +1, alpha, "mean"),
                    by_beta=by,
                    detail=(
                        "effect: mean over worlds of Ours' log score minus the prior's (-log H),"
                        " nats; verdict: paired t-test of the mean over worlds (a proper"
                        " score's claim is about its expectation), underpowered below"
                        f" {MIN_WILCOXON_N} worlds{note}"
                        + bulk_text(d, s, +1, "Ours", "worlds")
                        + _worst_worlds(t)
                    ),
                )
            out.append(row)
    return pd.DataFrame(out, columns=list(CLAIM_COLUMNS))


def worlds_guard(rows: Any, alpha: float = 0.05) -> Any:
    """The fixed-answer guard of benchmark rows (``choiceset.experiments._guard``): per
    generator setting and person, the answer "hypothesis k" in every world (k below the
    smallest hypothesis count of the worlds) in place of Ours, and the claims it passes."""
    from ..._guard import guard_frame, guard_rows

    if not len(rows) or "n_hypotheses" not in rows.columns:
        return guard_frame([])
    groups = []
    for gen, person, sub in _groups(rows):
        top = max(float(b) for b in sub["rationality"])
        setting = f"{person} person, beta={top:g}" + (f"; {gen}" if gen else "")
        n_h = int(sub["n_hypotheses"].min())
        groups.append(("worlds", setting, sub, list(range(n_h))))
    out = guard_rows(
        "worlds",
        groups,
        lambda t: worlds_claims(t, alpha),
        lambda text: text.startswith("Ours"),
        note="hypothesis k of every world (each world draws its own hypotheses)",
    )
    return guard_frame(out)


# --------------------------------------------------------------------------------------------
# report


_SHOW = (
    "person",
    "rationality",
    "method",
    "n_worlds",
    "mean_log_belief",
    "prior_log_belief",
    "map_hit",
    "share_of_ideal",
    "confidently_wrong",
)


def worlds_section(rows: Any, out: Path) -> str:
    """The report's world-benchmark section: the :func:`~choiceset.worlds.summarize` table
    (``tables/worlds.csv``), the figure (``figures/worlds.png``) and the comparison per kind
    of person's limitation (``tables/worlds_by_limitation.csv``)."""
    from ....worlds import plot_benchmark, summarize
    from ..._report import html_table

    if not len(rows):
        return ""
    import matplotlib.pyplot as plt

    by = ("generators",) if "generators" in rows and rows["generators"].nunique() > 1 else ()
    summary = summarize(rows, by=by)
    by_lim = summarize(rows, by=(*by, "limitation"))
    (out / "tables").mkdir(parents=True, exist_ok=True)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    summary.to_csv(out / "tables" / "worlds.csv", index=False)
    by_lim.to_csv(out / "tables" / "worlds_by_limitation.csv", index=False)
    figures = []
    for j, g in enumerate(dict.fromkeys(summary["generators"]) if by else [None]):
        part = summary if g is None else summary[summary["generators"] == g]
        name = "worlds.png" if g is None else f"worlds-{j}.png"
        plt.close(plot_benchmark(part, out / "figures" / name))
        label = "" if g is None else f"<br><small>generators: {html.escape(str(g))}</small>"
        figures.append(f'<img src="figures/{name}" alt="world benchmark">{label}')
    cols = [c for c in (*by, *_SHOW) if c in summary]
    cols += [c for c in summary if c.startswith("beats_")]
    show = summary[cols].round(4)
    lim_cols = [*by, "limitation", *[c for c in cols if c not in by]]
    n_worlds = int(rows["world"].nunique())
    first, last = int(rows["world"].min()), int(rows["world"].max())
    seeds = ", ".join(str(s) for s in sorted(set(rows["seed"].unique()))) if "seed" in rows else "?"
    return (
        "<h2>World benchmark (generated worlds)</h2><p>"
        f"{n_worlds} procedurally generated worlds (indices {first}..{last}, seed"
        f" {html.escape(seeds)}): random affine dynamics, features, reward directions, truth"
        " and a person with a random limitation (docs/worlds.md). Per person, beta and"
        " learner: the mean over worlds of the log score log b(θ*) (prior: -log H), the MAP"
        " hit, the belief in the truth as a share of Ideal's, the share of worlds confidently"
        " wrong (MAP wrong, entropy below Ideal's) and beats_X, the share of worlds whose log"
        " score is above X's (ties within 1e-3 nats count one half). Claims are in the claims"
        " table (one unit per world).</p>"
        "<p>" + "<br>".join(figures) + "<br><small>"
        '<a href="tables/worlds.csv">CSV</a>; <a href="tables/worlds_by_limitation.csv">'
        "by limitation (CSV)</a></small></p>"
        + html_table(show)
        + "<details><summary>by the person's limitation</summary>"
        + html_table(by_lim[[c for c in lim_cols if c in by_lim]].round(4))
        + "</details>"
        + _losses_html(rows, out)
    )


#: Belief in the truth from which a learner is called near-certain of it.
NEAR_CERTAIN = 0.99
#: Entropy, as a share of the prior's (log H), from which a posterior is called uninformed.
UNINFORMED = 0.9


def worlds_losses(rows: Any) -> Any:
    """Per person and world at the top beta (scores averaged over the world's repetitions),
    every world where Ours' log score is more than ``TIE_NATS`` below Noise's or BIRL's: the
    other learner, the person's limitation, H, each learner's log score and belief in the
    truth, and Ours' and Ideal's entropy as a share of the prior's (a pandas DataFrame; empty
    when Ours or both others were not run)."""
    import pandas as pd

    from ....worlds._benchmark import TIE_NATS

    cols = [
        "person", "other", "world", "limitation", "n_hypotheses", "ours_log_score",
        "other_log_score", "ideal_log_score", "ours_belief", "other_belief",
        "ours_entropy_share", "ideal_entropy_share",
    ]  # fmt: skip
    need = {"method", "rationality", "world", "person", "log_belief", "entropy", "n_hypotheses"}
    if not len(rows) or not need <= set(rows.columns) or "ours" not in set(rows["method"].unique()):
        return pd.DataFrame([], columns=cols)
    top = rows[rows["rationality"] == rows["rationality"].max()]
    keys = ["person", "world", "method"]
    lim = "limitation" if "limitation" in top.columns else None
    agg = top.groupby(keys, sort=True).agg(
        log_belief=("log_belief", "mean"),
        entropy=("entropy", "mean"),
        n_h=("n_hypotheses", "first"),
        **({"limitation": (lim, "first")} if lim else {}),
    )
    wide = agg.unstack("method")
    out = []
    for other in ("birl", "noise"):
        if other not in set(top["method"].unique()):
            continue
        ours, theirs = wide[("log_belief", "ours")], wide[("log_belief", other)]
        lost = wide[(ours < theirs - TIE_NATS).to_numpy()]
        for (person, world), r in lost.iterrows():
            log_h = math.log(max(float(r[("n_h", "ours")]), 2.0))
            ideal_log = r.get(("log_belief", "ideal"), math.nan)
            ideal_ent = r.get(("entropy", "ideal"), math.nan)
            out.append(
                {
                    "person": person,
                    "other": other,
                    "world": int(world),
                    "limitation": r[("limitation", "ours")] if lim else "",
                    "n_hypotheses": int(r[("n_h", "ours")]),
                    "ours_log_score": float(r[("log_belief", "ours")]),
                    "other_log_score": float(r[("log_belief", other)]),
                    "ideal_log_score": float(ideal_log),
                    "ours_belief": math.exp(float(r[("log_belief", "ours")])),
                    "other_belief": math.exp(float(r[("log_belief", other)])),
                    "ours_entropy_share": float(r[("entropy", "ours")]) / log_h,
                    "ideal_entropy_share": float(ideal_ent) / log_h,
                }
            )
    return pd.DataFrame(out, columns=cols)


def _losses_html(rows: Any, out: Path) -> str:
    """Where Ours loses to BIRL or Noise at the top beta, and what its posterior looks like
    there (``tables/worlds_losses.csv``)."""
    from ..._report import html_table

    lost = worlds_losses(rows)
    if not len(lost):
        return ""
    lost.to_csv(out / "tables" / "worlds_losses.csv", index=False)
    top = float(rows["rationality"].max())
    items = []
    for (person, other), g in lost.groupby(["person", "other"], sort=True):
        n = int(rows[rows["person"] == person]["world"].nunique())
        sure = g[(g["other_belief"] >= NEAR_CERTAIN) & (g["ours_belief"] < NEAR_CERTAIN)]
        ideal_sure = sure[np.exp(sure["ideal_log_score"]) >= NEAR_CERTAIN]
        blank = g[g["ours_entropy_share"] >= UNINFORMED]
        name = {"birl": "BIRL", "noise": "Noise"}[str(other)]
        who = html.escape(str(person))
        text = f"<b>{who} person</b>: Ours loses to {name} in {len(g)} of {n} worlds."
        if len(sure):
            text += (
                f" In {len(sure)} of them {name} is near-certain of the truth (belief &ge;"
                f" {NEAR_CERTAIN:g}) and Ours is not (belief {sure['ours_belief'].min():.2f}"
                f"-{sure['ours_belief'].max():.2f}); Ideal is near-certain in"
                f" {len(ideal_sure)} of these, so there the demonstrations hold the evidence"
                " and Ours' sets do not draw it out."
            )
        if len(blank):
            worlds = ", ".join(
                f"{int(w)} ({html.escape(str(lm))})"
                for w, lm in zip(blank["world"], blank["limitation"], strict=True)
            )
            text += (
                f" In {len(blank)} Ours' entropy is at least {UNINFORMED:.0%} of the prior's:"
                f" its sets carry almost no evidence there (worlds {worlds})."
            )
        items.append(f"<li>{text}</li>")
    show = lost.copy()
    for c in show.columns:
        if show[c].dtype.kind == "f":
            show[c] = show[c].round(3)
    return (
        f"<h3>Where Ours loses (β = {top:g})</h3><ul>"
        + "".join(items)
        + "</ul><details><summary>every world Ours loses (CSV: "
        '<a href="tables/worlds_losses.csv">worlds_losses.csv</a>)</summary>'
        + html_table(show)
        + "</details>"
    )
