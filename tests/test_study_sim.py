"""Simulated user studies with continuous rewards: the ``[[studies]]`` spec, the ``"study"``
cell kind (Error, Regret, diagnostics), a known answer by quadrature, the claims and report,
and ``choiceset learn`` on a recorded Lavaworld file."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.special import logsumexp

from choiceset import ConfigError, save_demonstrations
from choiceset.cli import main
from choiceset.experiments import (
    compute_claims,
    expand_cells,
    load_spec,
    loads_spec,
    run_experiment,
    split_rows,
    study_summary,
)
from choiceset.experiments.kinds.study._study import (
    _keyed,
    accepts_participant,
    expand_study_cells,
    participant_session,
    study_cell,
)
from choiceset.learners import get_learner, learn_continuous
from choiceset.learners._builders import demo_features
from choiceset.learners._continuous import build_choice_sets, check_sampler_options
from choiceset.tasks import make, register, unregister

TINY = """
[sampler_options.auto]
num_samples = 200
num_chains = 8
warmup = 100
[sampler_options.mh]
num_samples = 600
warmup = 200
"""


def study_spec(out: Path, study: str = "", top: str = "", tail: str = TINY) -> str:
    """A spec with one Lavaworld study; ``study`` lines replace the entry's keys of that name."""
    keys = {
        "id": '"lavaworld-intended-v0"',
        "participants": "2",
        "demos": "[1, 2]",
        "rationality": "1.0",
        "learners": '["ours", "noise"]',
        "samplers": '["auto", "mh"]',
    }
    for line in filter(None, study.splitlines()):
        k, _, v = line.partition("=")
        keys[k.strip()] = v.strip()
    entry = "\n".join(f"{k} = {v}" for k, v in keys.items())
    return f"""{top}
[experiment]
name = "st"
output = "{out}"
[[studies]]
{entry}
[theory]
enabled = false
{tail}"""


def one_cell(spec_text: str) -> dict:
    return expand_study_cells(loads_spec(spec_text))[0]


# -- spec ------------------------------------------------------------------------------------


def test_study_spec_loads_round_trips_and_expands(tmp_path):
    spec = loads_spec(study_spec(tmp_path / "o"))
    assert spec.tasks == () and len(spec.studies) == 1
    s = spec.studies[0]
    assert s.demos == (1, 2) and s.samplers == ("auto", "mh") and s.beta_learner == 1.0
    again = loads_spec(spec.to_toml())
    assert again.to_dict() == spec.to_dict()
    cells = expand_study_cells(spec)
    assert [c["participant"] for c in cells] == [0, 1]
    assert all(c["kind"] == "study" for c in cells)
    assert cells[0]["sampler_options"]["mh"] == {"num_samples": 600, "warmup": 200}
    assert expand_cells(spec) == []  # no [[tasks]]: simulation cells stay empty
    # a spec without studies keeps its resolved config (and so its results folders)
    plain = load_spec("paper-quick").replace(studies=(), sampler_options={})
    assert "studies" not in plain.to_dict() and "sampler_options" not in plain.to_dict()


@pytest.mark.parametrize(
    ("study", "tail", "needle"),
    [
        ("participants = 0", TINY, "studies[0].participants"),
        ("demos = [3, 2]", TINY, "studies[0].demos"),
        ('learners = ["ours-robust"]', TINY, "studies[0].learners[0]"),
        ('samplers = ["nuts"]', TINY, "studies[0].samplers[0]"),
        ("colour = 1", TINY, "studies[0].colour"),
        ("rationality = -1", TINY, "studies[0].rationality"),
        ("params = { horizon = -3 }", TINY, "studies[0].params"),
        ("params = { colour = 3 }", TINY, "studies[0].params"),
        ("", "[sampler_options.auto]\nstep_size = 0.1", "sampler_options.auto"),
        ("", "[sampler_options.mh]\nnum_samples = 0", "sampler_options.mh"),
        ("", "[sampler_options.hmc]\nnum_samples = 5", "sampler_options.hmc"),
    ],
)
def test_bad_study_specs_name_the_key(tmp_path, study, tail, needle):
    with pytest.raises(ConfigError, match=needle.replace("[", r"\[").replace("]", r"\]")):
        loads_spec(study_spec(tmp_path / "o", study=study, tail=tail))


def test_unknown_study_task_is_an_error_unless_optional(tmp_path):
    text = study_spec(tmp_path / "o", study='id = "no-such-task-v0"')
    with pytest.raises(ConfigError, match=r"studies\[0\]\.id"):
        loads_spec(text)
    spec = loads_spec(study_spec(tmp_path / "o", study='id = "no-such-task-v0"\noptional = true'))
    res = run_experiment(spec, jobs=1, progress=False)
    assert res.cells_total == 0
    assert res.skipped_tasks[0][0] == "no-such-task-v0"


def test_sampler_options_and_continuous_learners_are_checked():
    assert check_sampler_options("mh", {"step_size": 0.1}) == {"step_size": 0.1}
    with pytest.raises(ConfigError, match="unknown option"):
        check_sampler_options("auto", {"step_size": 0.1})
    with pytest.raises(ConfigError, match="target_ess"):
        check_sampler_options("auto", {"target_ess": -1})
    tk = make("lavaworld-intended-v0")
    ses = participant_session(one_cell(study_spec(Path("/nonexistent"))))
    with pytest.raises(ConfigError, match="robust"):
        learn_continuous("ours-robust", list(ses.demos), tk.model, 1.0, 0)


# -- the cell --------------------------------------------------------------------------------


def test_study_cell_rows_are_complete_and_deterministic():
    cell = one_cell(study_spec(Path("/nonexistent")))
    rows, timings = study_cell(cell)
    again, _ = study_cell(dict(cell))
    for r, a in zip(rows, again, strict=True):
        for key in ("sampler_s", "generate_s"):
            r.pop(key), a.pop(key)
    assert rows == again  # same cell, same numbers (timings aside)
    assert {(r["method"], r["sampler"]) for r in rows} == {
        (m, s) for m in ("ours", "noise") for s in ("auto", "mh")
    }
    for r in rows:
        assert r["cell_kind"] == "study" and r["participant"] == 0
        assert 0.0 <= r["error"] <= 2.0 and math.isfinite(r["regret"])
        assert r["participant_aware"] is False and 1 <= r["n_demos"] <= 2
        w = np.array([r["mean_w0"], r["mean_w1"]])
        assert abs(np.linalg.norm(w) - 1.0) < 1e-12
        t = np.array([r["true_w0"], r["true_w1"]])
        assert r["error"] == pytest.approx(float(np.linalg.norm(w - t)), abs=1e-12)
        assert r["num_chains"] == (1 if r["sampler"] == "mh" else 8)
    assert {"simulate", "generate", "plan", "infer", "total"} <= set(timings)
    # both samplers of one learner see the very same demonstrations and choice sets
    mh = [r for r in rows if r["sampler"] == "mh"]
    au = [r for r in rows if r["sampler"] == "auto"]
    assert [r["choice_set_size"] for r in mh] == [r["choice_set_size"] for r in au]


def test_participant_keyword_makes_distinct_people():
    from choiceset.tasks.lavaworld import make_lavaworld_intended

    def factory(participant: int = 0, **params):
        return make_lavaworld_intended(noise_std=0.005 * (1 + participant), **params)

    def from_params(**params):  # a factory taking **params, its params record "participant"
        import dataclasses

        p = params.pop("participant", None)
        task = factory(participant=p or 0, **params)
        return dataclasses.replace(task, params={**task.params, "participant": p})

    register("study-people-v0", factory)
    register("study-people-params-v0", from_params)
    try:
        assert accepts_participant("study-people-v0")
        assert accepts_participant("study-people-params-v0")
        assert not accepts_participant("lavaworld-intended-v0")
        for tid in ("study-people-v0", "study-people-params-v0"):
            text = study_spec(Path("/nonexistent"), study=f'id = "{tid}"')
            c0, c1 = expand_study_cells(loads_spec(text))
            s0, s1 = participant_session(c0), participant_session(c1)
            assert s0.aware and s0.task.params["noise_std"] == 0.005
            assert s1.task.params["noise_std"] == 0.010
    finally:
        unregister("study-people-v0")
        unregister("study-people-params-v0")


def test_study_posterior_mean_matches_quadrature_on_the_circle():
    """Lavaworld has two features: the sphere is a circle and the posterior of Eq. 4 under the
    uniform prior is a 1-D integral. The cell's unit posterior mean must match it within
    Monte Carlo error (6 MCSE, rescaled by the norm of the mean)."""
    study = 'demos = 4\nlearners = ["birl"]\nsamplers = ["auto"]'
    text = study_spec(Path("/nonexistent"), study=study, tail="[sampler_options.auto]")
    text += "\nnum_samples = 1000\n"
    cell = one_cell(text)
    (row,), _ = study_cell(cell)

    ses = participant_session(cell)
    demos = list(ses.demos)
    lr = get_learner("birl")
    lss = _keyed(ses.root, 3, *lr.stream)
    cs, _, _ = build_choice_sets(
        "birl", demos, ses.task.model, np.random.default_rng(_keyed(lss, 0)), None
    )
    feats = demo_features(demos, ses.task.model)
    phi = np.linspace(0.0, 2 * np.pi, 20_000, endpoint=False)
    theta = np.stack([np.cos(phi), np.sin(phi)], axis=1)  # (G, 2)
    beta = cell["learner_rationality"]
    logp = np.zeros(phi.size)
    for i in range(cs.num_sets):
        rows = cs.set_features(i)
        logp += beta * theta @ feats[i] - logsumexp(beta * theta @ rows.T, axis=1)
    w = np.exp(logp - logp.max())
    mean = (w[:, None] * theta).sum(axis=0) / w.sum()
    unit = mean / np.linalg.norm(mean)
    got = np.array([row["mean_w0"], row["mean_w1"]])
    assert row["rhat_max"] < 1.05
    tol = 6 * row["mcse_max"] / np.linalg.norm(mean)
    assert np.max(np.abs(got - unit)) <= tol, (got, unit, tol)


# -- engine, claims, report ------------------------------------------------------------------


def test_mixed_spec_runs_studies_beside_simulations(tmp_path):
    top = 'learners = ["ours", "noise"]\nrationalities = [0.0, 1.0]\nn_demos = 2\n'
    text = study_spec(tmp_path / "res", top=top)
    text = text.replace("[[studies]]", '[[tasks]]\nid = "lavaworld-v0"\n\n[[studies]]', 1)
    text = text.replace("[experiment]", "[experiment]\nrepetitions = 1", 1)
    spec = loads_spec(text)
    res = run_experiment(spec, jobs=1, progress=False)
    assert res.cells_total == 1 + 2
    parts = split_rows(res.table)
    sim, study = parts["simulation"], parts["study"]
    assert set(sim["method"]) == {"ours", "noise"} and "error" not in sim
    assert len(study) == 2 * 2 * 2 and "belief_true" not in study
    claims = compute_claims(res.table)
    st = claims[claims["setting"].str.contains("study")]
    assert len(st) == 2 * 4  # per sampler: Error and Regret vs Noise and vs BIRL
    assert set(st.loc[st["claim"].str.contains("BIRL"), "verdict"]) == {"not tested"}
    vs_noise = st[st["claim"].str.contains("Noise")]
    # 2 participants: underpowered, unless the sampler did not converge (the tiny MH budget of
    # this spec), which makes the comparison untestable and says so
    assert set(vs_noise["verdict"]) <= {"underpowered", "not tested"}
    untested = vs_noise[vs_noise["verdict"] == "not tested"]
    assert untested["detail"].str.contains("did not converge").all()
    assert not untested["setting"].str.contains("auto").any()
    summary = study_summary(study)
    assert set(summary["sampler"]) == {"auto", "mh"} and (summary["n"] == 2).all()
    from choiceset.experiments import build_report

    index = build_report(res.folder, tmp_path / "report")
    page = index.read_text()
    assert "User study in simulation" in page and "figures/study.png" in page
    assert (tmp_path / "report" / "figures" / "study.svg").is_file()
    assert (tmp_path / "report" / "tables" / "study.csv").is_file()
    again = run_experiment(spec, jobs=1, progress=False)
    assert again.cells_computed == 0 and again.cells_reused == 3
    assert res.manifest["hyperparameters"]["sampler_options"]["mh"]["num_samples"] == 600


# -- choiceset learn -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def lava_file(tmp_path_factory) -> Path:
    ses = participant_session(one_cell(study_spec(Path("/nonexistent"), study="demos = 3")))
    path = tmp_path_factory.mktemp("demos") / "lava.npz"
    save_demonstrations(path, list(ses.demos), task_id="lavaworld-intended-v0")
    return path


def run_cli(args: list[str], capsys) -> tuple[int, str]:
    try:
        main(args)
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    cap = capsys.readouterr()
    return code, cap.out + cap.err


def test_learn_discrete_prints_the_belief_and_writes_plots(lava_file, tmp_path, capsys):
    code, text = run_cli(["learn", str(lava_file), "--out", str(tmp_path / "d")], capsys)
    assert code == 0, text
    assert "probability" in text and "* = MAP" in text
    summary = json.loads((tmp_path / "d" / "summary.json").read_text())
    assert summary["mode"] == "discrete" and summary["n_demos"] == 3
    assert abs(sum(summary["probabilities"]) - 1.0) < 1e-9
    assert (tmp_path / "d" / "posterior.png").is_file()


def test_learn_continuous_exports_inference_data(lava_file, tmp_path, capsys):
    import arviz as az

    out = tmp_path / "c"
    args = ["learn", str(lava_file), "--continuous", "--sampler", "mh", "--num-samples", "500"]
    code, text = run_cli([*args, "--learner", "birl", "--out", str(out)], capsys)
    assert code == 0, text
    assert "R-hat" in text and "lava_distance" in text
    idata = az.from_netcdf(out / "posterior.nc")
    assert idata.posterior["theta"].shape == (1, 500, 2)
    assert list(idata.posterior["feature"].values) == ["smoothness", "lava_distance"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["mode"] == "continuous" and summary["sampler_method"] == "mh"
    assert abs(np.linalg.norm(summary["theta_hat"]) - 1.0) < 1e-12
    assert {"posterior.png", "posterior.svg", "posterior.nc"} <= set(summary["files"])


def test_learn_runs_never_overwrite_each_other(lava_file, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for _ in range(2):
        code, text = run_cli(["learn", str(lava_file)], capsys)
        assert code == 0, text
    args = ["learn", str(lava_file), "--continuous", "--sampler", "mh", "--num-samples", "300"]
    code, text = run_cli(args, capsys)
    assert code == 0, text
    assert "NOT converged" in text and "mh: 1 chain(s) x 300 draws" in text
    made = sorted(p.name for p in tmp_path.iterdir() if (p / "summary.json").is_file())
    assert made == ["lava-ours-continuous", "lava-ours-discrete", "lava-ours-discrete-2"]
    summary = json.loads((tmp_path / "lava-ours-continuous" / "summary.json").read_text())
    assert summary["converged"] is False and summary["min_ess"] < 100
    # an --out that holds a result is refused (one line, exit 2) unless --overwrite is given
    before = (tmp_path / "lava-ours-discrete" / "summary.json").read_bytes()
    code, text = run_cli(["learn", str(lava_file), "--out", "lava-ours-discrete"], capsys)
    assert code == 2 and "--overwrite" in text and len(text.strip().splitlines()) == 1
    assert (tmp_path / "lava-ours-discrete" / "summary.json").read_bytes() == before
    code, text = run_cli(
        ["learn", str(lava_file), "--out", "lava-ours-discrete", "--overwrite", "--seed", "3"],
        capsys,
    )
    assert code == 0, text
    assert json.loads((tmp_path / "lava-ours-discrete" / "summary.json").read_text())["seed"] == 3


def test_learn_bad_inputs_print_one_line_and_exit_2(lava_file, tmp_path, capsys):
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    cases = [
        [str(tmp_path / "missing.npz")],
        [str(junk)],
        [str(tmp_path / "other.npz")],
        [str(lava_file), "--learner", "nope"],
        [str(lava_file), "--learner", "ideal"],
        [str(lava_file), "--continuous", "--sampler", "nuts"],
        [str(lava_file), "--continuous", "--learner", "ours-robust"],
        [str(lava_file), "--rationality", "-1"],
    ]
    for args in cases:
        code, text = run_cli(["learn", *args, "--out", str(tmp_path / "x")], capsys)
        assert code == 2, (args, text)
        assert len(text.strip().splitlines()) == 1, text


def test_regret_plans_use_a_batched_planner_when_the_model_has_one():
    from choiceset.experiments.kinds.study._study import planned_features

    model = make("lavaworld-intended-v0").model
    calls = []

    class Batched:
        def __getattr__(self, name):
            return getattr(model, name)

        def plan_many(self, weights, context):
            calls.append(len(weights))
            return np.stack([model.plan(w, context) for w in weights])

    w = np.array([[1.0, 1.0], [1.0, 0.2], [0.3, 1.0]]) / np.sqrt(2)
    ctx = model.sample_contexts(1, np.random.default_rng(0))[0]
    plain = planned_features(model, w, ctx)
    batched = planned_features(Batched(), w, ctx)
    assert calls == [3] and plain.shape == (3, 2)
    np.testing.assert_array_equal(plain, batched)


def test_a_study_claim_on_unconverged_posteriors_is_not_tested():
    import pandas as pd

    from choiceset.experiments import study_claims

    rows = []
    for p in range(8):
        for m, err_ in (("ours", 0.1), ("noise", 0.9), ("birl", 0.8)):
            rows.append(
                {
                    "task": "t-v0",
                    "task_params": "{}",
                    "generators": "{}",
                    "sampler": "mh",
                    "participant": p,
                    "method": m,
                    "error": err_ + 0.01 * p,
                    "regret": err_,
                    "rhat_max": 1.2 if m == "noise" else 1.001,
                    "ess_min": 500.0,
                }
            )
    claims = study_claims(pd.DataFrame(rows))
    vs_noise = claims[claims["claim"].str.contains("Noise")]
    vs_birl = claims[claims["claim"].str.contains("BIRL")]
    assert set(vs_noise["verdict"]) == {"not tested"}  # would read green: the sampler's doing
    assert vs_noise["detail"].str.contains("max R-hat 1.200").all()
    assert set(vs_birl["verdict"]) == {"reproduced"}  # converged posteriors: tested as usual
