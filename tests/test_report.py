"""Report and claims: known effects on constructed tables, a report folder that is complete."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from choiceset import ConfigError
from choiceset.cli import main
from choiceset.experiments import (
    build_report,
    compute_claims,
    load_spec,
    paired_stats,
    run_experiment,
    theory_claims,
)

PLUGIN = str(Path(__file__).with_name("_experiments_plugin.py"))
N_REPS = 8
BETAS = (0.0, 0.5, 1.0)


def constructed_table() -> pd.DataFrame:
    """Known per-repetition differences d_r (beta = 0 rows are deliberately wild)."""
    rows = []
    for r in range(N_REPS):
        for b in BETAS:
            delta = 0.1 + (0.01 if b == 0.5 else 0.03) * r  # mean over beta>0: 0.1 + 0.02 r
            belief = {"noise": 0.3, "ours": 0.3 + delta, "birl": 0.3 + 1.5 * delta, "ideal": 0.9}
            entropy = {"ideal": 1.0, "birl": 0.5, "noise": 1.0 + (0.1 if r % 2 else -0.1)}
            entropy["ours"] = 1.0 + 0.2 + 0.01 * r
            if b == 0.0:  # would flip every claim if beta = 0 were not excluded
                belief = {k: (5.0 if k == "noise" else v) for k, v in belief.items()}
                entropy = {k: (-9.0 if k != "ideal" else 9.0) for k, v in entropy.items()}
            for m in ("ours", "noise", "birl", "ideal"):
                rows.append(
                    {
                        "task": "toy-v0",
                        "task_params": "{}",
                        "generators": "{}",
                        "method": m,
                        "rationality": b,
                        "repetition": r,
                        "belief_true": belief[m],
                        "entropy": entropy[m],
                    }
                )
    return pd.DataFrame(rows)


def test_claims_on_a_known_effect():
    c = compute_claims(constructed_table()).set_index("claim")
    d = 0.1 + 0.02 * np.arange(N_REPS)
    row = c.loc["Ours > Noise on belief in the true reward"]
    assert row["effect"] == pytest.approx(d.mean(), abs=1e-12)
    assert row["se"] == pytest.approx(d.std(ddof=1) / math.sqrt(N_REPS), abs=1e-12)
    assert row["n"] == N_REPS
    # all 8 differences positive: exact two-sided Wilcoxon p = 2 / 2**8
    assert row["wilcoxon_p"] == pytest.approx(2 / 2**N_REPS, rel=1e-9)
    assert row["ttest_p"] == pytest.approx(stats.ttest_1samp(d, 0).pvalue, rel=1e-9)
    assert row["verdict"] == "reproduced"

    birl = c.loc["Ours > BIRL on belief in the true reward"]
    assert birl["effect"] == pytest.approx(-0.5 * d.mean(), abs=1e-12)
    assert birl["verdict"] == "not reproduced"  # wrong direction, however significant

    risk = c.loc["BIRL entropy < Ideal entropy (risk-seeking)"]
    assert risk["effect"] == pytest.approx(-0.5) and risk["ttest_p"] == 0.0
    assert risk["verdict"] == "reproduced"

    noise = c.loc["Noise entropy > Ideal entropy (risk-averse)"]
    assert noise["effect"] == pytest.approx(0.0, abs=1e-12)
    assert noise["verdict"] == "not reproduced"

    ours = c.loc["Ours entropy > Ideal entropy (risk-averse)"]
    assert ours["effect"] == pytest.approx(0.2 + 0.01 * (N_REPS - 1) / 2)
    assert ours["verdict"] == "reproduced"


def test_missing_learner_is_not_tested_and_small_n_is_not_reproduced():
    t = constructed_table()
    c = compute_claims(t[t["method"] != "birl"]).set_index("claim")
    assert c.loc["Ours > BIRL on belief in the true reward", "verdict"] == "not tested"
    assert "BIRL" in c.loc["Ours > BIRL on belief in the true reward", "detail"]
    one = compute_claims(t[t["repetition"] == 0]).set_index("claim")
    assert one.loc["Ours > Noise on belief in the true reward", "verdict"] == "not reproduced"
    assert "fewer than 2" in one.loc["Ours > Noise on belief in the true reward", "detail"]


def test_paired_stats_zero_differences():
    s = paired_stats(np.zeros(5))
    assert s["effect"] == 0.0 and s["wilcoxon_p"] == 1.0 and s["ttest_p"] == 1.0


def test_theory_rows():
    t = theory_claims(
        [
            {
                "proposition": "Prop. 1",
                "check": "underestimating is risk-averse",
                "setting": "s",
                "prior": "uniform",
                "worlds": 100,
                "holds": True,
                "violations": 0,
                "verdict": "holds",
                "detail": "",
            }
        ]
    )
    assert list(t["verdict"]) == ["holds"] and t.loc[0, "claim"].startswith("Prop. 1: ")


def test_report_folder_is_complete_and_self_contained(tmp_path, capsys):
    spec = tmp_path / "s.toml"
    spec.write_text(
        f"""learners = ["ours", "noise", "birl", "ideal"]
rationalities = [0.0, 0.5, 1.0]
n_demos = 2
[experiment]
repetitions = 5
output = "{tmp_path / "res"}"
kind = "synthetic"
plugins = ["{PLUGIN}"]
[[tasks]]
id = "synthetic-v0"
"""
    )
    r = run_experiment(load_spec(spec), jobs=1, progress=False)
    theory = {
        "status": "ok",
        "config": {"num_worlds": 3, "seed": 0},
        "results": [{"proposition": "Prop. 2", "check": "c", "verdict": "holds", "worlds": 3}],
    }
    (r.folder / "theory.json").write_text(json.dumps(theory))
    index = build_report(r.folder, tmp_path / "report")
    text = index.read_text()
    assert "<style>" in text and "Claims" in text and "Prop. 2: c" in text
    refs = re.findall(r'(?:src|href)="([^"]+)"', text)
    assert any(x.endswith(".png") for x in refs) and any(x.endswith(".svg") for x in refs)
    for ref in refs:
        assert not re.match(r"^[a-z]+://", ref), ref  # no server, no network
        assert (index.parent / ref).is_file(), ref
    claims = pd.read_csv(index.parent / "tables" / "claims.csv")
    assert len(claims) == 6  # five task claims + one theory row
    expected = compute_claims(r.table)  # the report shows exactly what the table gives
    pd.testing.assert_frame_equal(
        claims.iloc[:5][["claim", "effect", "se", "wilcoxon_p", "verdict"]],
        expected[["claim", "effect", "se", "wilcoxon_p", "verdict"]],
    )
    summary = pd.read_csv(index.parent / "tables" / "summary.csv")
    assert set(summary["n"]) == {5} and len(summary) == 4 * 3

    # the CLI rebuilds from a results folder without recomputing
    before = (r.folder / "results.parquet").stat().st_mtime_ns
    try:
        main(["report", str(r.folder), "--out", str(tmp_path / "again")])
    except SystemExit as exc:
        assert not exc.code
    assert (tmp_path / "again" / "index.html").is_file()
    assert (r.folder / "results.parquet").stat().st_mtime_ns == before
    with pytest.raises(SystemExit) as ex:
        main(["report", str(tmp_path / "nothing")])
    assert ex.value.code == 2
    assert "not a results folder" in capsys.readouterr().err


def test_reproduce_end_to_end_with_a_skipped_task(tmp_path):
    from choiceset.experiments import reproduce

    spec = tmp_path / "s.toml"
    spec.write_text(
        f"""learners = ["ours", "noise", "birl", "ideal"]
rationalities = [0.0, 1.0]
n_demos = 2
[experiment]
repetitions = 3
kind = "synthetic"
plugins = ["{PLUGIN}"]
[[tasks]]
id = "synthetic-v0"
[[tasks]]
id = "synthetic-extra-v0"
optional = true
[[tasks]]
id = "not-yet-v0"
optional = true
[theory]
num_worlds = 5
"""
    )
    r = reproduce(["synthetic"], out=tmp_path / "rep", jobs=1, progress=False, spec=spec)
    assert r.index == tmp_path / "rep" / "index.html" and r.index.is_file()
    assert r.run.cells_total == 3 and set(r.run.table["task"]) == {"synthetic-v0"}
    skipped = dict(r.run.skipped_tasks)
    assert "pip install" in skipped["synthetic-extra-v0"] and "not-yet-v0" in skipped
    assert (tmp_path / "rep" / "results" / "theory.json").is_file()
    html = r.index.read_text()
    assert "Skipped tasks" in html and "synthetic-extra-v0" in html
    assert r.theory["status"] in ("ok", "unavailable")
    if r.theory["status"] == "ok":
        assert (r.claims["task"] == "theory").sum() == len(r.theory["results"])
    with pytest.raises(ConfigError, match="no entry in spec"):
        reproduce(["lavaworld"], out=tmp_path / "rep2", jobs=1, progress=False, spec=spec)


def test_by_beta_column_says_where_a_pooled_claim_fails():
    t = constructed_table()
    # make Ours worse than Noise at beta = 0.5 only, better at beta = 1.0 by more
    sel = (t["method"] == "ours") & (t["rationality"] == 0.5)
    t.loc[sel, "belief_true"] = 0.25
    c = compute_claims(t).set_index("claim")
    row = c.loc["Ours > Noise on belief in the true reward"]
    assert row["verdict"] == "reproduced"  # pooled over beta > 0 it still holds
    assert row["by_beta"] == "1/2 (not at beta = 0.5)"
    assert c.loc["BIRL entropy < Ideal entropy (risk-seeking)", "by_beta"] == "2/2"
