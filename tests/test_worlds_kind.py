"""The ``worlds`` kind of work: the ``[worlds]`` section, its cells through the engine, its
claims on synthetic rows and its report section (tiny sizes: two worlds at most)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from choiceset import ConfigError
from choiceset.cli import main
from choiceset.experiments import load_spec, run_experiment
from choiceset.experiments.kinds.worlds import (
    WORLDS_CLAIMS,
    WorldsConfig,
    expand_world_cells,
    worlds_claims,
)


def worlds_spec(tmp_path: Path, body: str, name: str = "w.toml", tasks: str = "") -> Path:
    p = tmp_path / name
    p.write_text(
        f'[experiment]\nname = "w"\nseed = 1\noutput = "{tmp_path / "out"}"\n\n{tasks}'
        f"[worlds]\n{body}\n"
    )
    return p


def cli(args: list[str]) -> int:
    try:
        main(args)
    except SystemExit as exc:
        return int(exc.code or 0)
    return 0


# ---- the section -----------------------------------------------------------------------------


def test_the_worlds_section_fills_its_defaults_and_round_trips(tmp_path):
    spec = load_spec(worlds_spec(tmp_path, "n = 3\nfirst = 5\nrationalities = [4.0, 1.0]"))
    w = spec.section("worlds").worlds
    assert w == WorldsConfig(n=3, first=5, rationalities=(1.0, 4.0))
    d = spec.to_dict()["worlds"]
    assert d == {
        "enabled": True,
        "n": 3,
        "first": 5,
        "seed": 0,
        "learners": ["ours", "noise", "birl", "ideal"],
        "rationalities": [1.0, 4.0],
        "n_demos": 5,
        "people": ["boltzmann", "intended"],
        "repetitions": 1,
        "optional": False,
    }
    cells = expand_world_cells(spec.section("worlds"), spec, ["world-v0"])
    assert [c["world"] for c in cells] == [5, 6, 7]
    assert {c["kind"] for c in cells} == {"worlds"}
    assert cells[0]["benchmark"]["people"] == ["boltzmann"]  # only the tasks that can run
    lava = '[[tasks]]\nid = "lavaworld-v0"\n'
    off = load_spec(worlds_spec(tmp_path, "enabled = false", tasks=lava))
    assert off.section("worlds").entries() == ()
    assert expand_world_cells(off.section("worlds"), off, ["world-v0"]) == []


def test_a_spec_without_worlds_has_no_worlds_keys(tmp_path):
    p = tmp_path / "plain.toml"
    p.write_text('[experiment]\nname = "p"\n\n[[tasks]]\nid = "lavaworld-v0"\n')
    spec = load_spec(p)
    assert "worlds" not in spec.to_dict()
    assert spec.section("worlds").worlds is None


def test_the_shipped_specs_run_the_world_benchmark(capsys):
    quick, full = load_spec("paper-quick"), load_spec("paper-full")
    q = quick.section("worlds").worlds
    assert q is not None and 12 <= q.n <= 20 and q.n_demos == 4
    assert q.rationalities == (1.0, 4.0, 16.0) and q.learners == ("ours", "noise", "birl", "ideal")
    assert full.section("worlds").worlds.n == 100
    assert cli(["spec", "show", "paper-quick"]) == 0
    shown = capsys.readouterr().out.split("[worlds]", 1)[1]
    assert "n = 20" in shown and "optional = false" in shown


@pytest.mark.parametrize(
    ("body", "path"),
    [
        ("nn = 3", "worlds.nn"),
        ("n = 0", "worlds.n"),
        ("first = -1", "worlds.first"),
        ('seed = "zero"', "worlds.seed"),
        ('learners = ["ours", "bogus"]', r"worlds.learners\[1\]"),
        ('learners = ["noise", "ideal"]', "worlds.learners"),
        ('people = ["robot"]', r"worlds.people\[0\]"),
        ("rationalities = [-1.0]", r"worlds.rationalities\[0\]"),
        ("n_demos = true", "worlds.n_demos"),
        ("repetitions = 0", "worlds.repetitions"),
        ('enabled = "yes"', "worlds.enabled"),
        ("optional = 1", "worlds.optional"),
    ],
)
def test_bad_worlds_keys_name_their_path(tmp_path, body, path):
    with pytest.raises(ConfigError, match=rf": {path}: "):
        load_spec(worlds_spec(tmp_path, body))


# ---- through the engine ------------------------------------------------------------------------


TINY = 'n = 2\nrationalities = [4.0]\nn_demos = 1\npeople = ["boltzmann"]'


def test_the_worlds_kind_runs_end_to_end_through_choiceset_run(tmp_path):
    spec = worlds_spec(tmp_path, TINY)
    assert cli(["run", str(spec), "--jobs", "1"]) == 0
    out = tmp_path / "out"
    t = pd.read_parquet(out / "results.parquet")
    assert set(t["cell_kind"]) == {"worlds"} and set(t["task"]) == {"worlds"}
    assert sorted(set(t["world"])) == [0, 1] and len(t) == 2 * 4  # worlds x learners
    assert (t["repetition"] == t["world"]).all() and set(t["world_repetition"]) == {0}
    assert np.isfinite(t["log_belief"].to_numpy(float)).all()
    claims = pd.read_csv(out / "report" / "tables" / "claims.csv")
    mine = claims[claims["task"] == "worlds"]
    assert list(mine["claim"]) == [c[0] for c in WORLDS_CLAIMS]
    assert set(mine["verdict"]) == {"underpowered"}  # two worlds
    assert set(mine["setting"]) == {"boltzmann person, beta=4"}
    html = (out / "report" / "index.html").read_text()
    assert "World benchmark (generated worlds)" in html and "figures/worlds.png" in html
    assert (out / "report" / "figures" / "worlds.png").stat().st_size > 0
    summary = pd.read_csv(out / "report" / "tables" / "worlds.csv")
    assert set(summary["method"]) == {"ours", "noise", "birl", "ideal"}
    assert set(summary["n_worlds"]) == {2}


def test_one_and_two_workers_give_identical_world_rows(tmp_path):
    body = 'n = 2\nrationalities = [2.0]\nn_demos = 1\npeople = ["intended"]\n'
    body += 'learners = ["ours", "ideal"]'
    spec = load_spec(worlds_spec(tmp_path, body))
    a = run_experiment(spec, jobs=1, output=tmp_path / "a", progress=False)
    b = run_experiment(spec, jobs=2, output=tmp_path / "b", progress=False)
    assert a.cells_computed == b.cells_computed == 2
    ta = pq.read_table(a.folder / "results.parquet")
    assert ta.equals(pq.read_table(b.folder / "results.parquet")) and ta.num_rows == 4
    assert (a.folder / "results.parquet").read_bytes() == (
        b.folder / "results.parquet"
    ).read_bytes()


# ---- claims on synthetic rows ------------------------------------------------------------------


def synthetic(n_worlds: int, ours: str, seed: int = 0) -> pd.DataFrame:
    """Rows of ``n_worlds`` worlds with 6 hypotheses at betas 1 and 16: Noise, BIRL and Ideal
    infer; Ours is ``"good"`` (near Ideal at beta 16, poor at beta 1), ``"constant"`` (almost
    all its mass on hypothesis 0 whatever the truth) or ``"uniform"`` (the prior)."""
    rng = np.random.default_rng(seed)
    h = 6
    rows = []
    for w in range(n_worlds):
        truth = int(rng.integers(h))
        for beta in (1.0, 16.0):
            ideal_entropy = 0.3 if beta > 1 else 1.2
            score = {
                "ideal": -0.05 - 0.01 * rng.random(),
                "noise": -1.0 - rng.random(),
                "birl": -1.5 - rng.random(),
            }
            ent = {"ideal": ideal_entropy, "noise": 1.0, "birl": 1.1}
            hit = {"ideal": 1.0, "noise": 0.0, "birl": 0.0}
            if ours == "good" and beta > 1:
                score["ours"], ent["ours"], hit["ours"] = -0.1 - 0.01 * rng.random(), 0.5, 1.0
            elif ours == "good":
                score["ours"], ent["ours"], hit["ours"] = -3.0, 0.2, 0.0
            elif ours == "constant":
                right = truth == 0
                score["ours"] = math.log(1 - 5e-9) if right else math.log(1e-9)
                ent["ours"], hit["ours"] = 1e-6, 1.0 if right else 0.0
            else:
                score["ours"], ent["ours"], hit["ours"] = -math.log(h), math.log(h), 1.0 / h
            for m in ("ours", "noise", "birl", "ideal"):
                rows.append(
                    {
                        "cell_kind": "worlds",
                        "task": "worlds",
                        "world": w,
                        "repetition": w,
                        "world_repetition": 0,
                        "person": "boltzmann",
                        "limitation": "noise",
                        "n_hypotheses": h,
                        "truth": truth,
                        "method": m,
                        "rationality": beta,
                        "log_belief": score[m],
                        "belief_true": math.exp(score[m]),
                        "map_hit": hit[m],
                        "entropy": ent[m],
                        "risk": ent[m] - ideal_entropy,
                        "generators": "{}",
                    }
                )
    return pd.DataFrame(rows)


def verdicts(rows: pd.DataFrame) -> list[str]:
    c = worlds_claims(rows)
    assert list(c["claim"]) == [x[0] for x in WORLDS_CLAIMS]
    assert set(c["setting"]) == {"boltzmann person, beta=16"}
    return list(c["verdict"])


def test_a_good_learner_reproduces_every_world_claim_at_the_top_beta():
    assert verdicts(synthetic(30, "good")) == ["reproduced"] * 4  # beta 1 is bad, 16 counts


def test_a_constant_learner_fails_the_world_claims():
    assert verdicts(synthetic(30, "constant")) == ["not reproduced"] * 4
    # the prior itself is never confidently wrong, and beats nothing
    uniform = verdicts(synthetic(30, "uniform"))
    assert uniform == ["not reproduced", "not reproduced", "reproduced", "not reproduced"]


def test_few_worlds_are_underpowered_and_missing_learners_not_tested():
    rows = synthetic(28, "good")
    c = worlds_claims(rows)
    # 28 worlds: the beats claims are powered (>= 11), the <= 10 % claim needs 29
    assert list(c["verdict"]) == ["reproduced", "reproduced", "underpowered", "reproduced"]
    assert "binomial" in c["detail"][0] and "Wilcoxon" in c["detail"][3]
    assert verdicts(synthetic(5, "good")) == ["underpowered"] * 4
    c = worlds_claims(rows[rows["method"] != "birl"])
    assert list(c["verdict"])[1] == "not tested" and "birl" in c["detail"][1]


def test_the_guard_replaces_ours_by_each_fixed_answer_in_every_world():
    from choiceset.experiments import compute_guard

    guard = compute_guard(synthetic(30, "good"))
    assert sorted(guard["answer"]) == list(range(6)) and set(guard["kind"]) == {"worlds"}
    assert set(guard["setting"]) == {"boltzmann person, beta=16"}
    assert set(guard["claims_tested"]) == {4} and (guard["claims_passed"] == 0).all()


def test_the_report_names_the_worlds_ours_loses_and_what_its_posterior_is_there(tmp_path):
    from choiceset.experiments.kinds.worlds._worlds import _losses_html, worlds_losses

    rows = synthetic(4, "good")
    top = rows["rationality"] == 16.0
    # world 0: BIRL near-certain of the truth, Ours unsure and as flat as the prior
    for m, score, ent in (("birl", -1e-4, 0.001), ("ours", -2.5, 0.95 * math.log(6))):
        sel = top & (rows["world"] == 0) & (rows["method"] == m)
        rows.loc[sel, "log_belief"] = score
        rows.loc[sel, "entropy"] = ent
    rows.loc[top & (rows["world"] == 0) & (rows["method"] == "ideal"), "log_belief"] = -1e-3
    lost = worlds_losses(rows)
    assert list(zip(lost["other"], lost["world"], strict=True)) == [("birl", 0), ("noise", 0)]
    first = lost.iloc[0]
    assert first["ours_log_score"] == -2.5 and first["other_log_score"] == -1e-4
    assert abs(first["ours_entropy_share"] - 0.95) < 1e-12 and first["n_hypotheses"] == 6
    (tmp_path / "tables").mkdir()
    text = _losses_html(rows, tmp_path)
    assert "Ours loses to BIRL in 1 of 4 worlds" in text
    assert "In 1 of them BIRL is near-certain" in text and "Ideal is near-certain in 1" in text
    assert "worlds 0 (noise)" in text  # the uninformed world and its limitation
    assert len(pd.read_csv(tmp_path / "tables" / "worlds_losses.csv")) == 2
    # nothing lost, nothing said
    assert _losses_html(synthetic(4, "good"), tmp_path) == ""
    assert len(worlds_losses(rows[rows["method"] != "ours"])) == 0


def test_the_mean_log_score_claim_is_judged_on_the_mean_and_names_its_lowest_worlds():
    """One confident error can carry the mean below the prior while most worlds are above it:
    the claim (a proper score's mean) fails, and its detail names that world."""
    rows = synthetic(30, "good")
    bad = (rows["method"] == "ours") & (rows["rationality"] == 16.0) & (rows["world"] == 7)
    rows.loc[bad, "log_belief"] = -200.0
    row = worlds_claims(rows).iloc[3]
    assert row["claim"] == "Ours' mean log score is above the prior's"
    assert row["verdict"] == "not reproduced" and row["effect"] < 0
    assert "paired t-test of the mean" in row["detail"]
    assert "Ours better in 29 of 30 worlds" in row["detail"]
    assert "lowest worlds (limitation, nats above the prior): 7 (noise, -198)" in row["detail"]


def test_the_share_claims_give_ideals_share_beside_ours():
    rows = synthetic(30, "good")
    c = worlds_claims(rows)
    # Ideal scores above Noise and BIRL in every synthetic world
    assert "for reference Ideal beats Noise in 1 of the worlds (30 wins" in c["detail"][0]
    assert "for reference Ideal beats BIRL in 1 of the worlds (30 wins" in c["detail"][1]
    assert "for reference Ideal" not in worlds_claims(rows[rows["method"] != "ideal"])["detail"][0]
