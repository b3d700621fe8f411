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
    CLAIMS,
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
    assert one.loc["Ours > Noise on belief in the true reward", "verdict"] == "underpowered"
    assert "fewer than 2" in one.loc["Ours > Noise on belief in the true reward", "detail"]
    five = compute_claims(t[t["repetition"] < 5]).set_index("claim")
    row = five.loc["Ours > Noise on belief in the true reward"]
    assert row["verdict"] == "underpowered" and row["wilcoxon_p"] == pytest.approx(2 / 2**5)
    assert "at least 6" in row["detail"]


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
    r = _synthetic_run(tmp_path)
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
    ids = set(re.findall(r' id="([^"]+)"', text))
    for ref in refs:
        assert not re.match(r"^[a-z]+://", ref), ref  # no server, no network
        path, _, anchor = ref.partition("#")
        target = index.parent / path if path else index
        assert target.is_file(), ref
        if anchor:  # in-page links to claims rows, and anchors of the rendered docs
            assert anchor in (ids if not path else re.findall(r' id="([^"]+)"', target.read_text()))
    claims = pd.read_csv(index.parent / "tables" / "claims.csv")
    assert len(claims) == len(CLAIMS) + 1  # the task claims + one theory row
    expected = compute_claims(r.table)  # the report shows exactly what the table gives
    pd.testing.assert_frame_equal(
        claims.iloc[: len(CLAIMS)][["claim", "effect", "se", "wilcoxon_p", "verdict"]],
        expected[["claim", "effect", "se", "wilcoxon_p", "verdict"]],
    )
    assert f"of {len(CLAIMS)} " in text  # the verdict line counts every claim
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


def shaped_table(ours_curve, ideal_curve, ours_map, ours_entropy, ideal_entropy, noise=0.01):
    """Curves over beta with known shapes (plus small per-repetition noise), 8 repetitions."""
    betas = (0.0, 0.25, 0.5, 1.0, 2.0)
    rng = np.random.default_rng(0)
    rows = []
    for r in range(N_REPS):
        for i, b in enumerate(betas):
            for m, belief, ent, mp in (
                ("ours", ours_curve[i], ours_entropy[i], ours_map[i]),
                ("ideal", ideal_curve[i], ideal_entropy[i], 5),
                ("noise", 1 / 6, 1.79, 0),
                ("birl", 0.0, 0.1, 2),
            ):
                rows.append(
                    {
                        "task": "toy-v0",
                        "task_params": "{}",
                        "generators": "{}",
                        "method": m,
                        "rationality": b,
                        "repetition": r,
                        "belief_true": belief + noise * rng.standard_normal(),
                        "entropy": ent,
                        "map_index": mp,
                        "true_index": 5,
                    }
                )
    return pd.DataFrame(rows)


RISES = "Ours' belief in the true reward rises with beta (extrapolation)"
APPROACHES = "Ours approaches Ideal as beta grows"
NOT_WRONG = "Ours is not confidently wrong (MAP is the truth, or entropy above Ideal's)"


def test_shape_claims_see_a_curve_that_peaks_and_falls():
    """The failure the pooled claims hid: Ours peaks early and ends confidently wrong."""
    falling = shaped_table(
        ours_curve=(1 / 6, 0.35, 0.3, 0.12, 0.01),
        ideal_curve=(1 / 6, 0.5, 0.7, 0.9, 0.95),
        ours_map=(0, 5, 5, 3, 3),
        ours_entropy=(1.79, 1.2, 1.0, 0.6, 0.5),
        ideal_entropy=(1.79, 1.3, 1.0, 0.7, 0.6),
    )
    c = compute_claims(falling).set_index("claim")
    assert c.loc[RISES, "verdict"] == "not reproduced"
    assert c.loc[APPROACHES, "verdict"] == "not reproduced"
    assert c.loc[NOT_WRONG, "verdict"] == "not reproduced"
    assert "beta = 1" in c.loc[NOT_WRONG, "detail"] and "beta = 2" in c.loc[NOT_WRONG, "detail"]
    # and still "Ours > Noise" pooled over beta: the shape claims are what catches it
    assert c.loc["Ours > Noise on belief in the true reward", "effect"] > 0


def test_shape_claims_reproduce_on_a_rising_curve_that_reaches_ideal():
    rising = shaped_table(
        ours_curve=(1 / 6, 0.3, 0.5, 0.8, 0.93),
        ideal_curve=(1 / 6, 0.5, 0.7, 0.9, 0.95),
        ours_map=(0, 5, 5, 5, 5),
        ours_entropy=(1.79, 1.5, 1.2, 0.8, 0.5),
        ideal_entropy=(1.79, 1.3, 1.0, 0.7, 0.3),
    )
    c = compute_claims(rising).set_index("claim")
    assert c.loc[RISES, "verdict"] == "reproduced"
    assert c.loc[RISES, "effect"] > 0.9
    assert c.loc[APPROACHES, "verdict"] == "reproduced"
    assert "98%" in c.loc[APPROACHES, "detail"]  # 0.93 / 0.95 at the top beta
    assert c.loc[NOT_WRONG, "verdict"] == "reproduced"


def test_per_beta_agreement_needs_a_margin():
    t = constructed_table()
    tiny = t.copy()
    ours = tiny["method"] == "ours"
    noise = tiny.loc[tiny["method"] == "noise", "belief_true"].to_numpy()
    tiny.loc[ours, "belief_true"] = noise + 0.002  # a few thousandths: not agreement
    c = compute_claims(tiny).set_index("claim")
    assert c.loc["Ours > Noise on belief in the true reward", "by_beta"].startswith("0/2")


def test_sweep_report_has_short_labels_and_a_settings_figure(tmp_path):
    sweep = "[[generators]]\n[[generators]]\nnoisy = { scales = [2.0, 4.0] }\n"
    r = _synthetic_run(tmp_path, '["ours", "noise", "ideal"]', 2, sweep)
    index = build_report(r.folder, tmp_path / "report")
    text = index.read_text()
    assert (index.parent / "figures" / "synthetic-v0-settings.png").is_file()
    assert "settings compared" in text
    assert "generators: noisy.scales=[2.0,4.0]" in text  # readable, not canonical JSON
    assert "{&quot;noisy&quot;" not in text
    assert "underpowered" in text  # 2 repetitions cannot reach p < 0.05


def _synthetic_run(
    tmp_path: Path,
    learners: str = '["ours", "noise", "birl", "ideal"]',
    repetitions: int = 5,
    extra: str = "",
):
    """A small run of the synthetic kind (``tests/_experiments_plugin.py``)."""
    spec = tmp_path / "s.toml"
    spec.write_text(
        f"""learners = {learners}
rationalities = [0.0, 0.5, 1.0]
n_demos = 2
[experiment]
repetitions = {repetitions}
output = "{tmp_path / "res"}"
kind = "synthetic"
plugins = ["{PLUGIN}"]
[[tasks]]
id = "synthetic-v0"
{extra}"""
    )
    return run_experiment(load_spec(spec), jobs=1, progress=False)


def test_report_is_the_same_built_by_one_or_two_processes(tmp_path):
    folder = _synthetic_run(tmp_path).folder
    one = build_report(folder, tmp_path / "one", jobs=1).parent
    two = build_report(folder, tmp_path / "two", jobs=2).parent
    files = sorted(p.relative_to(one) for p in one.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(two) for p in two.rglob("*") if p.is_file())
    assert any(str(f).startswith("tables/") for f in files)
    for f in files:  # figures too: no date in them, fixed SVG ids
        assert (one / f).read_bytes() == (two / f).read_bytes(), f


def _boom() -> None:
    raise ConfigError("part 2 is broken")


def test_run_parts_keeps_order_and_raises_a_part_error_here():
    from choiceset._parallel import run_parts

    parts = [lambda: 1, lambda: "two", lambda: [3.0]]
    assert run_parts(parts, jobs=2, costs=[0.0, 5.0, 1.0]) == [1, "two", [3.0]]
    assert run_parts(parts, jobs=1) == [1, "two", [3.0]]
    with pytest.raises(ConfigError, match="part 2 is broken"):
        run_parts([lambda: 1, _boom], jobs=2)


def test_run_parts_builds_here_when_a_process_dies(capsys):
    import os

    from choiceset._parallel import run_parts

    parent = os.getpid()

    def dies_in_a_child() -> str:
        if os.getpid() != parent:
            os._exit(3)  # e.g. killed for memory
        return "built here"

    assert run_parts([lambda: 1, dies_in_a_child], jobs=2) == [1, "built here"]
    assert "a worker process died" in capsys.readouterr().err
