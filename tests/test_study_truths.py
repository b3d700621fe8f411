"""The simulated user study with the participant's truth permuted: ``truths`` on a
``[[studies]]`` entry, cells over (truth, participant), claims pooled over (truth, participant)
units, the summary averaged over truths and the per-truth table."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from choiceset._errors import ConfigError
from choiceset.experiments import loads_spec, run_experiment, split_rows, study_claims
from choiceset.experiments.kinds.study import study_summary, study_truth_table
from choiceset.experiments.kinds.study._study import expand_study_cells

TINY = """
[sampler_options.auto]
num_samples = 200
num_chains = 8
warmup = 100
"""


def spec_text(out: Path, extra: str = "", participants: int = 2) -> str:
    return f"""
[experiment]
name = "st"
output = "{out}"
seed = 3
[[studies]]
id = "lavaworld-intended-v0"
participants = {participants}
demos = [1, 2]
learners = ["ours", "noise"]
samplers = ["auto"]
{extra}
[theory]
enabled = false
{TINY}"""


# -- spec and cells --------------------------------------------------------------------------


def test_truths_expand_cells_over_truth_and_participant(tmp_path):
    spec = loads_spec(spec_text(tmp_path, "truths = [0, 5]"))
    cells = expand_study_cells(spec)
    assert [(c["task_params"]["truth"], c["participant"]) for c in cells] == [
        (0, 0),
        (0, 1),
        (5, 0),
        (5, 1),
    ]
    assert spec.to_dict()["studies"][0]["truths"] == [0, 5]
    assert loads_spec(spec.to_toml()).to_dict() == spec.to_dict()
    every = loads_spec(spec_text(tmp_path, 'truths = "all"', participants=1))
    assert [c["task_params"]["truth"] for c in expand_study_cells(every)] == list(range(6))
    assert every.to_dict()["studies"][0]["truths"] == "all"


def test_an_entry_without_truths_keeps_its_cells(tmp_path):
    spec = loads_spec(spec_text(tmp_path))
    cells = expand_study_cells(spec)
    assert [c["task_params"] for c in cells] == [{}, {}]
    assert "truths" not in spec.to_dict()["studies"][0]


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        ("truths = [0, 6]", "studies[0].truths[1]"),
        ("truths = [1, 1]", "studies[0].truths"),
        ("truths = []", "studies[0].truths"),
        ('truths = "some"', "studies[0].truths"),
        ("truths = [0]\nparams = { truth = 1 }", "studies[0].truths"),
    ],
)
def test_bad_truths_name_the_key(tmp_path, extra, needle):
    with pytest.raises(ConfigError, match=r"studies\[0\]\.truths"):
        loads_spec(spec_text(tmp_path, extra))
    try:
        loads_spec(spec_text(tmp_path, extra))
    except ConfigError as exc:
        assert needle in str(exc)


# -- pooling ---------------------------------------------------------------------------------


def synthetic(errors: dict[str, list[list[float]]]) -> pd.DataFrame:
    """Study rows: ``errors[method][truth][participant]`` (Regret equal to Error)."""
    rows = []
    for m, per_truth in errors.items():
        for h, values in enumerate(per_truth):
            for p, e in enumerate(values):
                rows.append(
                    {
                        "cell_kind": "study",
                        "task": "t-v0",
                        "task_params": json.dumps({"truth": h}),
                        "generators": "{}",
                        "sampler": "auto",
                        "participant": p,
                        "repetition": p,
                        "truth": h,
                        "method": m,
                        "error": e,
                        "regret": e,
                        "rhat_max": 1.001,
                        "ess_min": 500.0,
                        "sampler_method": "imh",
                        "sampler_s": 0.1,
                        "generate_s": 0.1,
                    }
                )
    return pd.DataFrame(rows)


def verdicts(claims: pd.DataFrame) -> set[str]:
    return set(claims.loc[claims["claim"].str.contains("Noise"), "verdict"])


def test_pooled_claims_pair_truth_participant_units():
    # better at every truth, 3 truths x 3 participants: 9 units, one pooled test per claim
    ours = [[0.1 + 0.01 * p + 0.001 * h for p in range(3)] for h in range(3)]
    noise = [[0.9 + 0.02 * p + 0.003 * h for p in range(3)] for h in range(3)]
    claims = study_claims(synthetic({"ours": ours, "noise": noise}))
    vs = claims[claims["claim"].str.contains("Noise")]
    assert len(vs) == 2 and set(vs["verdict"]) == {"reproduced"}
    assert (vs["n"] == 9).all() and vs["detail"].str.contains(
        "(truth, participant) units", regex=False
    ).all()
    assert vs["setting"].str.contains("truth permuted over 3 truths").all()
    assert not vs["setting"].str.contains('"truth"').any()


def test_better_at_one_truth_only_is_not_reproduced_pooled():
    # Ours wins by a lot at truth 0 and loses by a little at truths 1..5 (4 participants each)
    ours = [[0.05 + 0.01 * p for p in range(4)]] + [
        [0.6 + 0.01 * p + 0.001 * h for p in range(4)] for h in range(1, 6)
    ]
    noise = [[0.95 + 0.01 * p for p in range(4)]] + [
        [0.5 + 0.013 * p + 0.001 * h for p in range(4)] for h in range(1, 6)
    ]
    rows = synthetic({"ours": ours, "noise": noise})
    # the mean difference favours Ours (0.9 at one truth against -0.1 at five) ...
    d = (
        rows[rows.method == "ours"]["error"].to_numpy()
        - rows[rows.method == "noise"]["error"].to_numpy()
    )
    assert d.mean() < 0
    # ... but the pooled signed-rank test, paired by unit, does not say Ours is lower
    assert "reproduced" not in verdicts(study_claims(rows))
    # at truth 0 alone it would (4 pairs are underpowered; 8 at that truth are not)
    only = synthetic({"ours": [[0.05 + 0.01 * p for p in range(8)]], "noise": [[0.95] * 8]})
    assert verdicts(study_claims(only)) == {"reproduced"}


def test_a_constant_learner_fails_the_pooled_claims():
    # Error of a constant answer: 0 at its own truth, large elsewhere; Noise learns a little
    ours = [[0.0] * 3 if h == 5 else [1.2 + 0.01 * p for p in range(3)] for h in range(6)]
    noise = [[0.5 + 0.01 * p + 0.002 * h for p in range(3)] for h in range(6)]
    assert "reproduced" not in verdicts(study_claims(synthetic({"ours": ours, "noise": noise})))


def test_pooled_claims_underpowered_below_six_units_and_keep_the_convergence_guard():
    few = synthetic({"ours": [[0.1, 0.11]] * 2, "noise": [[0.9, 0.91]] * 2})
    assert verdicts(study_claims(few)) == {"underpowered"}  # 4 units
    rows = synthetic({"ours": [[0.1, 0.11, 0.12]] * 3, "noise": [[0.9, 0.91, 0.93]] * 3})
    rows.loc[(rows.method == "noise") & (rows.truth == 2), "rhat_max"] = 1.3
    vs = study_claims(rows)
    vs = vs[vs["claim"].str.contains("Noise")]
    assert verdicts(vs) == {"not tested"}
    assert vs["detail"].str.contains("did not converge for 3 of 18").all()


def test_summary_averages_over_truths_and_the_truth_table_keeps_them():
    rows = synthetic({"ours": [[0.1, 0.3], [0.5, 0.7]], "noise": [[0.9, 0.9], [0.8, 0.8]]})
    s = study_summary(rows).set_index("method")
    assert s.loc["ours", "n"] == 4 and s.loc["ours", "truths"] == 2
    assert s.loc["ours", "error_mean"] == pytest.approx(0.4)
    t = study_truth_table(rows)
    assert list(t["truth"]) == [0, 0, 1, 1]
    got = t.set_index(["truth", "method"])["error_mean"]
    assert got[(0, "ours")] == pytest.approx(0.2) and got[(1, "ours")] == pytest.approx(0.6)
    assert (t["n"] == 2).all()


# -- end to end ------------------------------------------------------------------------------


def test_choiceset_run_sweeps_the_truth_end_to_end(tmp_path, capsys):
    from choiceset.cli import main
    from choiceset.experiments import build_report

    path = tmp_path / "spec.toml"
    path.write_text(spec_text(tmp_path / "res", "truths = [0, 5]"))
    with pytest.raises(SystemExit) as done:
        main(["run", str(path), "--jobs", "1"])
    assert done.value.code == 0
    assert "User study" in capsys.readouterr().out
    spec = loads_spec(path.read_text())
    res = run_experiment(spec, jobs=1, progress=False)  # everything reused
    assert res.cells_total == 4 and res.cells_computed == 0
    study = split_rows(res.table)["study"]
    assert sorted(set(study["truth"])) == [0, 5] and len(study) == 2 * 2 * 2
    claims = study_claims(study)
    vs = claims[claims["claim"].str.contains("Noise")]
    assert (vs["n"] == 4).all() and vs["setting"].str.contains("permuted over 2 truths").all()
    assert set(vs["verdict"]) <= {"underpowered", "not tested"}  # 4 units: never green
    index = build_report(res.folder, tmp_path / "report")
    page = index.read_text()
    assert "Per truth" in page and "tables/study_truths.csv" in page
    truths = pd.read_csv(tmp_path / "report" / "tables" / "study_truths.csv")
    assert set(truths["truth"]) == {0, 5} and set(truths["method"]) == {"ours", "noise"}
    summary = pd.read_csv(tmp_path / "report" / "tables" / "study.csv")
    assert (summary["n"] == 4).all()


def test_swept_study_gives_the_same_numbers_with_one_or_two_workers(tmp_path):
    cols = ["truth", "participant", "method", "sampler", "error", "regret"]
    tables = []
    for jobs in (1, 2):
        spec = loads_spec(spec_text(tmp_path / f"j{jobs}", "truths = [1, 4]", participants=1))
        res = run_experiment(spec, jobs=jobs, progress=False)
        study = split_rows(res.table)["study"]
        tables.append(study[cols].sort_values(cols[:4]).reset_index(drop=True))
    pd.testing.assert_frame_equal(tables[0], tables[1])


def test_shipped_specs_sweep_the_truth_in_every_study():
    from choiceset.experiments import load_spec

    for name, per_truth in (("paper-quick", {"lavaworld": 2, "arm": 1}), ("paper-full", None)):
        spec = load_spec(name)
        assert spec.studies and all(s.truths == "all" for s in spec.studies)
        if per_truth is not None:
            for s in spec.studies:
                assert s.participants == per_truth[s.id.split("-")[0]]
        text = spec.to_toml()
        assert text.count('truths = "all"') >= len(spec.studies)


def _with_weights(rows: pd.DataFrame, directions: np.ndarray) -> pd.DataFrame:
    rows = rows.copy()
    for f in range(directions.shape[1]):
        rows[f"true_w{f}"] = directions[rows["truth"].to_numpy(), f]
        rows[f"mean_w{f}"] = rows[f"true_w{f}"]
    return rows


def test_the_guard_answers_each_truth_for_every_participant():
    from choiceset.experiments import compute_guard

    directions = np.eye(3)
    ours = [[0.1 + 0.01 * p + 0.001 * h for p in range(3)] for h in range(3)]
    noise = [[0.9 + 0.02 * p + 0.003 * h for p in range(3)] for h in range(3)]
    rows = _with_weights(synthetic({"ours": ours, "noise": noise}), directions)
    guard = compute_guard(rows)
    assert sorted(guard["answer"]) == [0, 1, 2] and set(guard["kind"]) == {"study"}
    # Error claims only (Ours vs Noise here; BIRL is not run): each fixed direction is exact
    # at its own truth and sqrt(2) away at the two others, so it fails
    assert set(guard["claims_tested"]) == {1} and (guard["claims_passed"] == 0).all()
    assert guard["setting"].str.contains("truth permuted over 3 truths").all()
    # one truth, not swept: the fixed answer equal to it has Error 0 and passes
    one = synthetic({"ours": [[0.1 + 0.01 * p for p in range(8)]], "noise": [[0.9] * 8]})
    one = _with_weights(one.drop(columns="truth").assign(truth=0, task_params="{}"), directions)
    one = one.drop(columns="truth")
    flagged = compute_guard(one)
    assert list(flagged["claims_passed"]) == [1]
    assert flagged["passed"].iloc[0] == "Ours has lower Error than Noise"


def test_beating_alternatives_closed_form():
    import math

    from choiceset import ChoiceSets
    from choiceset.experiments.kinds.study._study import beating_alternatives

    demos = np.array([[1.0, 0.0], [0.0, 1.0]])
    sets = ChoiceSets.per_demo(
        [np.array([[1.0, 0.0], [2.0, 0.0], [0.0, 0.0]]), np.array([[0.0, 1.0], [0.0, -1.0]])]
    )
    kinds = (np.array(["demo", "sparse", "noisy"]), np.array(["demo", "noisy"]))
    share, mass, by_kind = beating_alternatives(demos, sets, np.array([1.0, 0.0]), 1.0, kinds)
    # set 0: only [2, 0] beats the demo's reward 1; set 1: [0, -1] is below the demo's 0
    assert share == pytest.approx((1 / 3 + 0.0) / 2)
    assert mass == pytest.approx((math.e**2 / (math.e + math.e**2 + 1.0) + 0.0) / 2)
    assert by_kind == {"sparse": pytest.approx(mass)}
    assert beating_alternatives(demos, sets, np.array([1.0, 0.0]), 1.0)[2] == {}


def test_the_report_says_where_ours_is_not_ahead_and_what_the_sets_hold():
    from choiceset.experiments.kinds.study._study import _why_not

    ours = [[0.6 + 0.01 * p for p in range(3)] for _ in range(2)]
    noise = [[0.3 + 0.01 * p for p in range(3)] for _ in range(2)]
    rows = synthetic({"ours": ours, "noise": noise})
    rows["beats_demo"] = np.where(rows["method"] == "ours", 0.08, 0.0)
    rows["beating_mass"] = np.where(rows["method"] == "ours", 0.63, 0.0)
    text = _why_not(study_summary(rows))
    assert "Where Ours is not ahead" in text and "t-v0" in text
    assert "Error and Regret not below Noise's" in text
    assert "8.0% of Ours' sets, holding 63% of its partition function" in text
    assert "0.0% / 0% of Noise's" in text and "did not converge" not in text
    # Ours ahead of Noise everywhere: nothing to say
    assert (
        _why_not(
            study_summary(
                synthetic({"ours": noise, "noise": ours}).assign(beats_demo=0.0, beating_mass=0.0)
            )
        )
        == ""
    )


def test_an_error_claim_needs_ours_to_beat_the_best_fixed_direction():
    # three close truths: truth 1's direction is within 0.2 of every truth, so a learner that
    # always answers it has a mean Error of about 0.13
    a = np.deg2rad([0.0, 10.0, 20.0])
    directions = np.column_stack([np.cos(a), np.sin(a), np.zeros(3)])
    ours = [[0.40 + 0.01 * p + 0.001 * h for p in range(3)] for h in range(3)]
    noise = [[0.90 + 0.02 * p + 0.003 * h for p in range(3)] for h in range(3)]
    rows = _with_weights(synthetic({"ours": ours, "noise": noise}), directions)
    claims = study_claims(rows)
    error = claims[claims["claim"] == "Ours has lower Error than Noise"].iloc[0]
    assert error["verdict"] == "not reproduced"  # below Noise in all 9 units, but ...
    assert (
        "best fixed answer (truth 1's direction for every participant) on error"
        in (error["detail"])
    )
    regret = claims[claims["claim"] == "Ours has lower Regret than Noise"].iloc[0]
    assert regret["verdict"] == "reproduced"  # no fixed answer's Regret to compare with
    # the same learners with truths far apart: the fixed directions err by about 0.94
    rows = _with_weights(synthetic({"ours": ours, "noise": noise}), np.eye(3))
    assert verdicts(study_claims(rows)) == {"reproduced"}
