"""The truth permuted in the simulation: ``[[tasks]] truths``, its cells, the pooled claims,
and the guard: a learner that always answers one fixed hypothesis fails every claim about
Ours."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from choiceset import ConfigError
from choiceset.experiments import cell_key, compute_claims, expand_cells, loads_spec, run_experiment

PLUGIN = str(Path(__file__).with_name("_constant_plugin.py"))


def spec_text(out: Path, task: str = "", kind: str = "", reps: int = 1) -> str:
    return f"""
learners = ["ours", "noise", "birl", "ideal"]
rationalities = [0.0, 0.5, 1.0]
n_demos = 4

[experiment]
name = "truths"
repetitions = {reps}
output = "{out}"
{kind}

{task}
"""


def test_truths_expand_the_cells_and_leave_other_entries_unchanged(tmp_path):
    plain = loads_spec(spec_text(tmp_path, '[[tasks]]\nid = "lavaworld-v0"'))
    swept = loads_spec(
        spec_text(
            tmp_path,
            '[[tasks]]\nid = "lavaworld-v0"\n\n[[tasks]]\nid = "lavaworld-intended-v0"\n'
            'truths = "all"\n\n[[tasks]]\nid = "cartpole-v0"\ntruths = [0, 3]',
            reps=2,
        )
    )
    cells = expand_cells(swept)
    plain_keys = {cell_key(c) for c in expand_cells(plain.replace(repetitions=2))}
    lava = [c for c in cells if c["task"] == "lavaworld-v0"]
    assert {cell_key(c) for c in lava} == plain_keys  # no truths: the same cells and keys
    intended = [c for c in cells if c["task"] == "lavaworld-intended-v0"]
    assert [c["task_params"]["truth"] for c in intended] == [0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5]
    assert [c["repetition"] for c in intended] == [0, 1] * 6  # repetitions per truth
    cart = [c["task_params"]["truth"] for c in cells if c["task"] == "cartpole-v0"]
    assert cart == [0, 0, 3, 3]
    again = loads_spec(swept.to_toml())
    assert again.to_dict() == swept.to_dict()
    assert again.tasks[1].truths == "all" and again.tasks[2].truths == (0, 3)


@pytest.mark.parametrize(
    ("entry", "needle"),
    [
        ('truths = "some"', 'tasks[0].truths: must be "all" or a non-empty list'),
        ("truths = []", 'tasks[0].truths: must be "all" or a non-empty list'),
        ("truths = [0, 0]", "tasks[0].truths: contains duplicate indices"),
        ("truths = [1, 9]", "tasks[0].truths[1]: 9 is out of range for 6 hypotheses"),
        ('truths = [1, "x"]', "tasks[0].truths[1]: must be an integer"),
        ('truths = "all"\nparams = { truth = 2 }', "tasks[0].truths: conflicts with"),
    ],
)
def test_bad_truths_name_the_key(tmp_path, entry, needle):
    text = spec_text(tmp_path, f'[[tasks]]\nid = "lavaworld-v0"\n{entry}')
    with pytest.raises(ConfigError, match=needle.replace("[", r"\[").replace("]", r"\]")):
        loads_spec(text)


@pytest.fixture(scope="module")
def constant_table(tmp_path_factory):
    """Lavaworld (both people) with the truth permuted over its 6 hypotheses, 1 repetition per
    truth, with the constant learners beside the real ones."""
    out = tmp_path_factory.mktemp("constants")
    tasks = (
        '[[tasks]]\nid = "lavaworld-v0"\ntruths = "all"\n\n'
        '[[tasks]]\nid = "lavaworld-intended-v0"\ntruths = "all"'
    )
    kind = f'kind = "repetition+constants"\nplugins = ["{PLUGIN}"]'
    spec = loads_spec(spec_text(out / "res", tasks, kind))
    result = run_experiment(spec, jobs=2, progress=False)
    result.table.attrs["folder"] = str(result.folder)
    return result.table


CONSTANTS = [f"const-{k}" for k in range(6)] + ["const-max"]


@pytest.mark.parametrize("name", CONSTANTS)
def test_a_constant_answer_fails_every_claim_about_ours(constant_table, name):
    t = constant_table
    table = pd.concat([t[~t["method"].str.startswith(("ours", "const"))], t[t["method"] == name]])
    table["method"] = table["method"].replace({name: "ours"})
    claims = compute_claims(table)
    about_ours = claims[claims["claim"].str.startswith("Ours")]
    assert len(about_ours) == 2 * 11  # 6 claims of the paper's, 5 on proper scores, 2 people
    passed = about_ours[about_ours["verdict"] == "reproduced"]
    assert passed.empty, passed[["task", "claim", "effect", "detail"]].to_string()
    assert set(about_ours["verdict"]) <= {"not reproduced", "not tested"}


def test_the_above_prior_claim_names_one_answer_and_gives_ideal_beside_it(constant_table):
    """Where Ours is not above the prior, the detail says which hypothesis its MAP names
    whatever the truth (a fixed answer: all units) and how Ideal does on the same test."""
    t = constant_table
    table = pd.concat(
        [t[~t["method"].str.startswith(("ours", "const"))], t[t["method"] == "const-2"]]
    )
    table["method"] = table["method"].replace({"const-2": "ours"})
    claims = compute_claims(table)
    row = claims[claims["claim"].str.contains("above the prior's at every beta")].iloc[0]
    assert row["verdict"] == "not reproduced"
    assert "for reference Ideal: above the prior at" in row["detail"]
    assert "Ours' MAP is hypothesis 2 in 100% of the units, whatever their truth" in row["detail"]
    assert "Ideal's most frequent MAP" in row["detail"]


def test_pooled_claims_see_every_truth(constant_table):
    t = constant_table
    claims = compute_claims(t[~t["method"].str.startswith("const")])
    assert set(claims["setting"]) == {"truth permuted over 6 hypotheses"}
    assert (claims.loc[claims["verdict"] != "not tested", "n"] == 6).all()
    share = claims[claims["claim"].str.contains("of Ideal's mean belief")]
    assert dict(zip(share["task"], share["verdict"], strict=True))["lavaworld-intended-v0"] == (
        "not tested"
    )


def test_the_report_shows_the_per_truth_table(constant_table, tmp_path):
    from choiceset.experiments import build_report

    folder = Path(constant_table.attrs.get("folder", ""))
    assert (folder / "results.parquet").is_file()
    index = build_report(folder, tmp_path / "report")
    page = index.read_text()
    assert page.count("<b>Per truth</b>") == 2 and "truth permuted over 6 hypotheses" in page
    truths = pd.read_csv(tmp_path / "report" / "tables" / "truths.csv")
    ours = truths[(truths["task"] == "lavaworld-v0") & (truths["method"] == "ours")]
    assert sorted(ours["truth"]) == [0, 1, 2, 3, 4, 5] and (ours["n"] == 1).all()
    summary = pd.read_csv(tmp_path / "report" / "tables" / "summary.csv")
    assert set(summary["n"]) == {6}  # the figure's numbers average over the 6 truths
    guard = pd.read_csv(tmp_path / "report" / "tables" / "guard.csv")
    assert len(guard) == 12 and (guard["claims_passed"] == 0).all()
    assert '<p class="guard ok"><b>Fixed-answer guard:</b>' in page
    assert "12 fixed answers" in page and "no claim is passed by a fixed answer" in page


def test_the_guard_finds_no_claim_a_fixed_answer_passes(constant_table):
    from choiceset.experiments import GUARD_COLUMNS, compute_guard

    t = constant_table
    guard = compute_guard(t[~t["method"].str.startswith("const")])
    assert tuple(guard.columns) == GUARD_COLUMNS
    assert sorted(set(guard["task"])) == ["lavaworld-intended-v0", "lavaworld-v0"]
    for task, g in guard.groupby("task"):
        assert sorted(g["answer"]) == list(range(6))  # each hypothesis in turn
        # 6 of the paper's claims and 5 on proper scores (the share of Ideal: our person only)
        assert set(g["claims_tested"]) == ({10} if "intended" in task else {11})
    assert (guard["claims_passed"] == 0).all() and (guard["passed"] == "").all()


def test_the_guard_flags_a_setting_whose_truth_is_fixed(constant_table):
    """Rows relabelled as if every unit had truth 0 and no sweep: a learner that always
    answers 0 passes claims there, and the guard says which."""
    from choiceset.experiments import compute_guard

    t = constant_table
    t = t[(t["task"] == "lavaworld-v0") & ~t["method"].str.startswith("const")].copy()
    t["repetition"] = t["truth"]  # six units
    t["truth"] = 0
    t["true_index"] = 0
    t["task_params"] = "{}"
    guard = compute_guard(t)
    passes = guard.set_index("answer")["claims_passed"]
    assert passes[0] > 0 and "Ours > Noise on belief" in guard.set_index("answer")["passed"][0]
    assert (passes.drop(0) == 0).all()
    assert set(guard["setting"]) == {""}


def _ours_vs_noise(table: pd.DataFrame, ours: float, noise: float) -> pd.Series:
    t = table[(table["task"] == "lavaworld-v0") & ~table["method"].str.startswith("const")].copy()
    t.loc[t["method"] == "ours", "belief_true"] = ours
    t.loc[t["method"] == "noise", "belief_true"] = noise
    claims = compute_claims(t)
    return claims[claims["claim"] == "Ours > Noise on belief in the true reward"].iloc[0]


def test_a_claim_about_ours_needs_ours_to_beat_the_best_fixed_answer(constant_table):
    # Ours above Noise in every unit, but below what a fixed answer scores on average (1/6)
    row = _ours_vs_noise(constant_table, 0.15, 0.05)
    assert row["verdict"] == "not reproduced"
    assert "does not beat the best fixed answer (hypothesis" in row["detail"]
    assert "on belief_true: 0.167 against Ours' 0.150" in row["detail"]
    # the same gap to Noise, Ours well above the fixed answers: the claim holds
    row = _ours_vs_noise(constant_table, 0.5, 0.05)
    assert row["verdict"] == "reproduced" and "fixed answer" not in row["detail"]


def test_the_baseline_is_the_best_fixed_answer_and_its_direction():
    from choiceset.experiments._guard import fixed_answer_baseline

    # 8 units, 2 truths; the fixed answers score 0.3 (truth 0's) and 0.5 (truth 1's) on error
    rows = pd.DataFrame({"repetition": range(8), "error": [0.2] * 8})
    scores = {0: 0.3, 1: 0.5}

    def make(ours, k):
        return ours.assign(error=scores[k])

    assert fixed_answer_baseline(rows, [0, 1], make, "error", -1, "repetition", 0.05) is None
    worse = rows.assign(error=[0.4] * 8)
    why = fixed_answer_baseline(worse, [0, 1], make, "error", -1, "repetition", 0.05, label=str)
    assert why is not None and "best fixed answer (0) on error: 0.300 against Ours' 0.400" in why
    # a fixed answer never beats the best one: every answer fails
    for k in (0, 1):
        assert fixed_answer_baseline(make(rows, k), [0, 1], make, "error", -1, "repetition", 0.05)
