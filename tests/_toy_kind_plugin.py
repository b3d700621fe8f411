"""Test plugin: a kind of work defined outside the package (``[[coins]]``).

Each ``[[coins]]`` entry names a coin and its probability of heads; the kind expands into one
cell per (coin, repetition), a cell flips the coin ``flips`` times with a Generator seeded by
(seed, repetition, coin), its claims test "the coin is fair" with an exact two-sided binomial
test on the pooled flips, and its report section is a table of head rates. Importing this file
registers the kind and its cell kind (spawned workers import it again: registering twice
replaces).
"""

from __future__ import annotations

import html
import zlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from choiceset.experiments import Kind, register_cell_kind, register_kind
from choiceset.experiments._checks import check_keys, err, integer, string, table

ROW_KIND = "coin"


@dataclass(frozen=True)
class Coin:
    id: str
    p_heads: float
    optional: bool = False


@dataclass(frozen=True)
class CoinSection:
    coins: tuple[Coin, ...] = ()
    flips: int = 50


def flip_cell(cell: dict[str, Any]) -> tuple[list[dict[str, Any]], dict[str, float]]:
    rng = np.random.default_rng(
        [cell["seed"], cell["repetition"], zlib.crc32(cell["task"].encode())]
    )
    heads = int((rng.random(cell["flips"]) < cell["p_heads"]).sum())
    row = {
        "cell_kind": ROW_KIND,
        "task": cell["task"],
        "repetition": cell["repetition"],
        "heads": heads,
        "flips": cell["flips"],
    }
    return [row], {"flip": 0.0}


class CoinKind(Kind):
    name = "coins"
    keys = ("coins", "coin_flips")
    row_kind = ROW_KIND
    claims_label = "Coin claims"
    claims_note = "<p><b>Coin claims</b>: exact two-sided binomial test of fairness.</p>"

    def parse(self, data: dict[str, Any], ctx: Any) -> CoinSection:
        src = ctx.source
        raw = data.get("coins", [])
        if not isinstance(raw, list):
            raise err(src, "coins", "must be an array of tables ([[coins]])")
        coins = []
        for i, c in enumerate(raw):
            c = table(src, f"coins[{i}]", c)
            check_keys(src, f"coins[{i}]", c, {"id", "p_heads"})
            p = c.get("p_heads", 0.5)
            if not isinstance(p, float | int) or isinstance(p, bool) or not 0 <= p <= 1:
                raise err(src, f"coins[{i}].p_heads", f"must be a probability, got {p!r}")
            coins.append(Coin(string(src, f"coins[{i}].id", c.get("id")), float(p)))
        flips = integer(src, "coin_flips", data.get("coin_flips", 50), 1, 10_000)
        return CoinSection(tuple(coins), flips)

    def to_dict(self, section: CoinSection) -> dict[str, Any]:
        if not section.coins:
            return {}
        return {
            "coins": [{"id": c.id, "p_heads": c.p_heads} for c in section.coins],
            "coin_flips": section.flips,
        }

    def n_cells(self, section: CoinSection, ctx: Any) -> int:
        return len(section.coins) * ctx.repetitions

    def cells(self, section: CoinSection, spec: Any, ids: list[str]) -> list[dict[str, Any]]:
        return [
            {
                "schema": 2,
                "kind": "coin-flips",
                "task": c.id,
                "p_heads": c.p_heads,
                "flips": section.flips,
                "seed": spec.seed,
                "repetition": r,
            }
            for c in section.coins
            for r in range(spec.repetitions)
        ]

    def claims(self, rows: Any, alpha: float = 0.05) -> Any:
        import pandas as pd
        from scipy import stats

        from choiceset.experiments._claims import CLAIM_COLUMNS

        out = []
        for coin, g in rows.groupby("task", sort=True):
            k, n = int(g["heads"].sum()), int(g["flips"].sum())
            p = float(stats.binomtest(k, n, 0.5).pvalue)
            out.append(
                {
                    "task": coin,
                    "setting": "",
                    "claim": "the coin is fair",
                    "effect": k / n - 0.5,
                    "se": float(np.sqrt(0.25 / n)),
                    "n": n,
                    "wilcoxon_p": float("nan"),
                    "ttest_p": p,
                    "verdict": "reproduced" if p >= alpha else "not reproduced",
                    "by_beta": "",
                    "detail": f"{k} heads of {n} flips; exact binomial p = {p:.3g}",
                }
            )
        return pd.DataFrame(out, columns=list(CLAIM_COLUMNS))

    def report(self, ctx: Any) -> str:
        if not len(ctx.rows):
            return ""
        rates = ctx.rows.groupby("task")[["heads", "flips"]].sum()
        rates["rate"] = rates["heads"] / rates["flips"]
        rates.reset_index().to_csv(ctx.out / "tables" / "coins.csv", index=False)
        items = "".join(
            f"<li>{html.escape(str(t))}: {r['rate']:.3f}</li>" for t, r in rates.iterrows()
        )
        return f"<h2>Coins</h2><ul>{items}</ul>"


register_cell_kind("coin-flips", flip_cell)
register_kind(CoinKind())
