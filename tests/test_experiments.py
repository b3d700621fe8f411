"""Experiment engine: spec validation, determinism across engines, kill-and-resume, store."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from choiceset import ConfigError
from choiceset.cli import main
from choiceset.experiments import (
    SCHEMA_VERSION,
    ResultsStore,
    cell_key,
    expand_cells,
    load_spec,
    rationality_grid,
    run_experiment,
)
from choiceset.tasks import MissingExtraError

PLUGIN = str(Path(__file__).with_name("_experiments_plugin.py"))
REPO = Path(__file__).resolve().parents[1]


def spec_text(out: Path, *, reps: int = 4, extra_top: str = "", tasks: str = "") -> str:
    return f"""{extra_top}
learners = ["ours", "noise", "birl", "ideal"]
rationalities = {{ start = 0.0, stop = 1.0, step = 0.25 }}
n_demos = 3

[experiment]
name = "t"
seed = 7
repetitions = {reps}
output = "{out}"
kind = "synthetic"
plugins = ["{PLUGIN}"]

[[tasks]]
id = "synthetic-v0"
{tasks}
"""


def write_spec(tmp_path: Path, name: str = "spec.toml", **kw) -> Path:
    p = tmp_path / name
    p.write_text(spec_text(tmp_path / kw.pop("out", "out"), **kw))
    return p


# ---- spec validation ------------------------------------------------------------------------


def cli(args: list[str]) -> int:
    """Exit status of ``choiceset ARGS`` run in this process."""
    try:
        main(args)
    except SystemExit as exc:
        return int(exc.code or 0)
    return 0


@pytest.mark.parametrize(
    ("edit", "expected"),
    [
        (('id = "synthetic-v0"', 'id = "lavaworl-v0"'), "tasks[0].id: unknown task 'lavaworl-v0'"),
        (('"birl"', '"brl"'), "learners[2]: unknown learner 'brl'"),
        (("step = 0.25", "step = 0.0"), "rationalities.step: must be > 0"),
        (("stop = 1.0", "stop = -1.0"), "rationalities.stop: must be a finite number >= 0"),
        (("start = 0.0", "start = 2.0"), "rationalities.stop: must be >= start"),
        (("repetitions = 4", 'repetitions = "4"'), "experiment.repetitions: must be an integer"),
        (("n_demos = 3", "n_demos = 0"), "n_demos: must be >= 1"),
        (("seed = 7", "seed = 7\nworkers = 3"), "experiment.workers: unknown key"),
        (("n_demos = 3", "n_demos = 3\nlearner = 1"), "learner: unknown key"),
        (('kind = "synthetic"', 'kind = "nope"'), "experiment.kind: unknown cell kind 'nope'"),
        (('id = "synthetic-v0"', 'id = "synthetic-v0"\nn_demos = 2'), "tasks[0].n_demos"),
    ],
)
def test_spec_errors_name_the_key(tmp_path, capsys, edit, expected):
    p = write_spec(tmp_path)
    text = p.read_text()
    assert edit[0] in text
    p.write_text(text.replace(edit[0], edit[1], 1))
    with pytest.raises(ConfigError) as info:
        load_spec(p)
    assert str(info.value).startswith(f"{p}: ")
    assert expected in str(info.value)
    # the CLI: exit status 2 and exactly one line on stderr
    assert cli(["run", str(p), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and expected in err


def test_top_level_key_after_table_gets_a_hint(tmp_path):
    p = write_spec(tmp_path, tasks='learners = ["ours"]')
    with pytest.raises(ConfigError, match=r"tasks\[0\]\.learners: unknown key \(top-level keys"):
        load_spec(p)


def test_missing_spec_and_bad_toml(tmp_path):
    with pytest.raises(ConfigError, match="no such file and not a shipped spec"):
        load_spec(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[experiment\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_spec(bad)


def test_shipped_specs_and_toml_round_trip(tmp_path):
    for name in ("paper-quick", "paper-full", "generator-ablation"):
        s = load_spec(name)
        if name != "generator-ablation":
            assert s.learners == ("ours", "noise", "birl", "ideal", "ours-robust")
        assert s.tasks[0].id == "lavaworld-v0" and not s.tasks[0].optional
        assert s.tasks[1].id == "lavaworld-intended-v0" and not s.tasks[1].optional
        again = tmp_path / f"{name}.toml"
        again.write_text(s.to_toml())
        assert load_spec(again).to_dict() == s.to_dict()
    q = load_spec("paper-quick")
    assert q.rationalities == tuple(round(0.1 * i, 12) for i in range(11))
    assert q.repetitions == 10 and q.n_demos == 10
    assert load_spec("paper-full").repetitions >= 50


def test_spec_show_and_print_config(capsys, tmp_path):
    assert cli(["spec", "show", "paper-quick"]) == 0
    out = capsys.readouterr().out
    p = tmp_path / "copy.toml"
    p.write_text(out)
    assert load_spec(p).to_dict() == load_spec("paper-quick").to_dict()
    assert cli(["run", "paper-quick", "--print-config", "--out", str(tmp_path / "x")]) == 0
    assert f'output = "{tmp_path / "x"}"' in capsys.readouterr().out


@settings(max_examples=60, deadline=None)
@given(
    start=st.floats(0, 5, allow_nan=False),
    width=st.floats(0, 5, allow_nan=False),
    step=st.floats(0.01, 2, allow_nan=False),
)
def test_rationality_grid_properties(start, width, step):
    grid = rationality_grid({"start": start, "stop": start + width, "step": step})
    assert list(grid) == sorted(set(grid))
    assert grid[0] == round(start, 12)
    assert grid[-1] <= start + width + 1e-9
    assert start + width - grid[-1] < step + 1e-9  # the grid reaches stop up to one step


def test_cells_and_keys(tmp_path):
    s = load_spec(write_spec(tmp_path, reps=3))
    cells = expand_cells(s)
    assert len(cells) == 3 and [c["repetition"] for c in cells] == [0, 1, 2]
    assert all(c["schema"] == SCHEMA_VERSION for c in cells)
    json.dumps(cells)  # JSON-serialisable
    keys = [cell_key(c) for c in cells]
    assert len(set(keys)) == 3
    # keys are content keys: the same cell from a re-loaded spec has the same key
    assert [cell_key(c) for c in expand_cells(load_spec(write_spec(tmp_path, reps=3)))] == keys


def test_task_name_without_version_resolves(tmp_path):
    p = write_spec(tmp_path)
    p.write_text(p.read_text().replace('id = "synthetic-v0"', 'id = "synthetic"'))
    assert load_spec(p).tasks[0].id == "synthetic-v0"


def test_optional_task_with_missing_extra_is_skipped(tmp_path):
    p = write_spec(tmp_path, reps=2, tasks='[[tasks]]\nid = "synthetic-extra-v0"\noptional = true')
    r = run_experiment(load_spec(p), jobs=1, progress=False)
    assert r.cells_total == 2 and set(r.table["task"]) == {"synthetic-v0"}
    assert r.skipped_tasks[0][0] == "synthetic-extra-v0"
    assert "pip install 'choiceset[nonexistent]'" in r.skipped_tasks[0][1]
    assert r.manifest["tasks_skipped"][0]["task"] == "synthetic-extra-v0"
    p2 = write_spec(tmp_path, "strict.toml", out="out2", tasks='[[tasks]]\nid = "synthetic-extra"')
    with pytest.raises(MissingExtraError, match=r"choiceset\[nonexistent\]"):
        run_experiment(load_spec(p2), jobs=1, progress=False)


# ---- execution and the store ----------------------------------------------------------------


def test_one_and_two_workers_give_identical_tables(tmp_path):
    s = load_spec(write_spec(tmp_path, reps=6))
    a = run_experiment(s, jobs=1, output=tmp_path / "a", progress=False)
    b = run_experiment(s, jobs=2, output=tmp_path / "b", progress=False)
    assert a.cells_computed == b.cells_computed == 6
    ta, tb = (
        pq.read_table(a.folder / "results.parquet"),
        pq.read_table(b.folder / "results.parquet"),
    )
    assert ta.equals(tb) and ta.num_rows == 6 * 4 * 5
    assert (a.folder / "results.parquet").read_bytes() == (
        b.folder / "results.parquet"
    ).read_bytes()
    m = json.loads((b.folder / "manifest.json").read_text())
    assert m["status"] == "complete" and m["jobs"] == 2 and m["cells_total"] == 6
    assert set(m["timings"]["total"]) >= {"generate", "plan", "infer", "simulate", "cell_wall_s"}
    assert len(m["timings"]["per_cell"]) == 6
    # every cell's kind and CPU seconds are stored too (benchmarks/bench_reproduce.py)
    for entry in m["timings"]["per_cell"].values():
        assert entry["kind"] == "synthetic" and entry["timings"]["cpu_cell"] >= 0.0
    # a rerun computes nothing and leaves the same table
    c = run_experiment(s, jobs=1, output=tmp_path / "a", progress=False)
    assert c.cells_computed == 0 and c.cells_reused == 6
    assert pq.read_table(c.folder / "results.parquet").equals(ta)


def _n_cells(folder: Path) -> int:
    return len(list((folder / "cells").glob("*/*.parquet")))


def test_sigkill_and_resume(tmp_path):
    reps = 12
    spec = write_spec(tmp_path, reps=reps, out="killed")
    out = tmp_path / "killed"
    env = {**os.environ, "CHOICESET_TEST_SLEEP": "0.4", "PYTHONPATH": str(REPO / "src")}
    cmd = [sys.executable, "-m", "choiceset", "run", str(spec), "--jobs", "2", "--no-progress"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 40
    while time.monotonic() < deadline and proc.poll() is None:
        if out.joinpath("cells").is_dir() and _n_cells(out) >= 3:
            break
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    time.sleep(1.0)  # orphaned workers notice the dead parent and exit within 0.5 s
    before = {p.stem: p.stat().st_mtime_ns for p in (out / "cells").glob("*/*.parquet")}
    assert 3 <= len(before) < reps
    assert json.loads((out / "manifest.json").read_text())["status"] == "running"

    env["CHOICESET_TEST_SLEEP"] = "0"
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    m = json.loads((out / "manifest.json").read_text())
    assert m["status"] == "complete"
    assert m["cells_computed"] == reps - len(before) and m["cells_reused"] == len(before)
    rerun = {k for k, v in m["timings"]["per_cell"].items() if v["computed_by_this_run"]}
    assert rerun.isdisjoint(before) and len(rerun) == reps - len(before)
    after = {p.stem: p.stat().st_mtime_ns for p in (out / "cells").glob("*/*.parquet")}
    assert all(after[k] == t for k, t in before.items())  # saved cells were not rewritten
    assert not list((out / "cells").glob("*/.tmp-*"))

    ref = run_experiment(load_spec(spec), jobs=1, output=tmp_path / "ref", progress=False)
    final = pq.read_table(out / "results.parquet")
    assert final.equals(pq.read_table(ref.folder / "results.parquet"))
    keys = final.column("cell_key").to_pylist()
    assert len(set(keys)) == reps and final.num_rows == reps * 4 * 5  # no duplicate, none lost


def test_incompatible_folder_is_refused_and_force_new_keeps_old(tmp_path, capsys):
    p = write_spec(tmp_path, reps=2)
    run_experiment(load_spec(p), jobs=1, progress=False)
    out = tmp_path / "out"
    p.write_text(p.read_text().replace("n_demos = 3", "n_demos = 4"))
    with pytest.raises(ConfigError) as info:
        run_experiment(load_spec(p), jobs=1, progress=False)
    assert str(out) in str(info.value) and "n_demos (3 there, 4 now)" in str(info.value)
    assert _n_cells(out) == 2  # nothing saved was deleted
    assert cli(["run", str(p), "--no-progress"]) == 2
    assert "incompatible spec" in capsys.readouterr().err

    r = run_experiment(load_spec(p), jobs=1, progress=False, force_new=True)
    assert r.moved_to and _n_cells(Path(r.moved_to)) == 2 and r.cells_computed == 2
    assert set(r.table["n_demos"]) == {4}

    # another results schema version is refused too
    m = json.loads((out / "manifest.json").read_text())
    m["schema_version"] = SCHEMA_VERSION + 1
    (out / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(ConfigError, match="results schema version"):
        run_experiment(load_spec(p), jobs=1, progress=False)
    # and so are results of another choiceset version (cells of two versions never mix)
    m["schema_version"] = SCHEMA_VERSION
    m["versions"]["choiceset"] = "0.0.0-older"
    (out / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(ConfigError, match=r"computed by choiceset 0\.0\.0-older"):
        run_experiment(load_spec(p), jobs=1, progress=False)
    assert _n_cells(out) == 2  # still nothing deleted
    # a non-empty folder without a manifest is not a results folder
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "notes.txt").write_text("x")
    with pytest.raises(ConfigError, match="not a choiceset results folder"):
        run_experiment(load_spec(p), jobs=1, output=junk, progress=False)


def test_more_repetitions_extend_the_same_folder(tmp_path):
    p = write_spec(tmp_path, reps=2)
    run_experiment(load_spec(p), jobs=1, progress=False)
    r = run_experiment(load_spec(write_spec(tmp_path, reps=3)), jobs=1, progress=False)
    assert (r.cells_computed, r.cells_reused) == (1, 2)
    assert sorted(set(r.table["repetition"])) == [0, 1, 2]


def test_store_lock_refuses_a_second_writer(tmp_path):
    s = load_spec(write_spec(tmp_path, reps=1))
    store = ResultsStore(tmp_path / "locked")
    with store.open_for(s.to_dict()):
        with pytest.raises(ConfigError, match="another run is writing"):
            run_experiment(s, jobs=1, output=tmp_path / "locked", progress=False)


def test_bad_engine_and_jobs(tmp_path):
    s = load_spec(write_spec(tmp_path, reps=1))
    with pytest.raises(ConfigError, match="engine: unknown engine 'dask'"):
        run_experiment(s, engine="dask", progress=False)
    with pytest.raises(ConfigError, match="jobs: must be an integer >= 1"):
        run_experiment(s, jobs=0, progress=False)


@pytest.mark.ray
def test_ray_engine_gives_the_same_table(tmp_path):
    pytest.importorskip("ray")
    s = load_spec(write_spec(tmp_path, reps=4))
    a = run_experiment(s, jobs=1, output=tmp_path / "a", progress=False)
    b = run_experiment(s, jobs=2, engine="ray", output=tmp_path / "r", progress=False)
    assert b.manifest["engine"] == "ray" and "ray" in b.manifest["versions"]
    assert pq.read_table(a.folder / "results.parquet").equals(
        pq.read_table(b.folder / "results.parquet")
    )


def test_manifest_reports_resolved_hyperparameters():
    from choiceset.experiments._engine import resolved_hyperparameters
    from choiceset.generators import GeneratorConfig
    from choiceset.learners import LearnerConfig

    config = load_spec("paper-quick").to_dict()
    skipped = {"cartpole-v0", "cartpole-intended-v0", "lander-v0", "lander-intended-v0"}
    hp = resolved_hyperparameters(config, skipped=skipped | {"swarm-v0", "swarm-intended-v0"})
    task, intended = hp["tasks"]
    assert task["id"] == "lavaworld-v0" and task["params"]["visibility_radius"] == 0.3
    assert intended["id"] == "lavaworld-intended-v0"
    assert intended["params"]["demonstrator"] == "intended"
    assert hp["generators"] == [GeneratorConfig().to_dict()]  # the spec's empty table
    assert hp["learner_config"] == LearnerConfig().to_dict()
    config["experiment"]["kind"] = "synthetic"  # other cell kinds define their own configs
    sim_only = {k: v for k, v in config.items() if k not in ("studies", "sampler_options")}
    assert resolved_hyperparameters(sim_only, skipped=set()) == {}


def test_a_task_can_have_its_own_repetitions(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text(
        f"""learners = ["ours"]
rationalities = [0.0, 1.0]
n_demos = 1
[experiment]
repetitions = 3
output = "{tmp_path / "res"}"
kind = "synthetic"
plugins = ["{Path(__file__).with_name("_experiments_plugin.py")}"]
[[tasks]]
id = "synthetic-v0"
[[tasks]]
id = "synthetic-v0"
params = {{ level = 1 }}
repetitions = 1
"""
    )
    s = load_spec(spec)
    assert [t.repetitions for t in s.tasks] == [None, 1]
    cells = expand_cells(s)
    assert len(cells) == 3 + 1
    again = tmp_path / "again.toml"
    again.write_text(s.to_toml())
    assert load_spec(again).to_dict() == s.to_dict()
    bad = spec.read_text().replace("repetitions = 1", "repetitions = 0")
    spec.write_text(bad)
    with pytest.raises(ConfigError, match=r"tasks\[1\].repetitions"):
        load_spec(spec)


def test_workers_are_forked_only_without_other_threads():
    """Forking copies no other thread's held lock: with a second thread alive (or off Linux)
    the pool spawns its workers; a lone thread on Linux forks them."""
    import threading

    from choiceset.experiments._engine import start_method

    stop = threading.Event()
    t = threading.Thread(target=stop.wait)
    t.start()
    try:
        assert start_method() == "spawn"
    finally:
        stop.set()
        t.join()
    code = "from choiceset.experiments._engine import start_method; print(start_method())"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1] / "src")}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.strip() == ("fork" if sys.platform.startswith("linux") else "spawn")


def test_pool_starts_each_group_once_then_the_longest_first():
    """The pool's order: one probe cell per (kind, task) group in the given order, then the
    group measured longest; every cell is started exactly once."""
    from choiceset.experiments._engine import _LongestFirst

    todo = [(f"{t}{i}", {"kind": "repetition", "task": t}) for t in "abc" for i in range(3)]
    todo.append(("s0", {"kind": "study", "task": "a"}))
    order = _LongestFirst([[item] for item in todo])  # batches of one cell
    probes = [order.pop()[0][0] for _ in range(4)]
    assert probes == ["a0", "b0", "c0", "s0"]
    for name, wall in (("a0", 1.0), ("b0", 5.0), ("c0", 2.0), ("s0", 9.0)):
        order.done(dict(todo[[k for k, _ in todo].index(name)][1]), wall)
    rest = []
    while order:
        rest.append(order.pop()[0][0])
    assert rest == ["b1", "b2", "c1", "c2", "a1", "a2"]
    assert sorted(probes + rest) == sorted(k for k, _ in todo)


def test_the_truths_of_a_repetition_run_as_one_batch_with_each_cells_own_rows():
    """Cells that differ only in the truth run in one worker and share the work that does not
    depend on it (learners.shared_across_truths); every cell's rows and key stay exactly those
    it gives alone."""
    from choiceset.experiments import loads_spec, spec_cells
    from choiceset.experiments._cells import batch_key, execute_batch, execute_cell

    spec = loads_spec(
        'learners = ["ours", "birl", "ideal"]\nrationalities = [0.0, 1.0]\nn_demos = 2\n'
        '[experiment]\nname = "b"\nseed = 0\nrepetitions = 2\n'
        '[[tasks]]\nid = "cartpole-intended-v0"\ntruths = "all"\n'
    )
    cells, _ = spec_cells(spec)
    keys = {batch_key(c) for c in cells}
    assert len(cells) == 8 and len(keys) == 2  # 4 truths x 2 repetitions: 2 batches
    batch = [c for c in cells if c["repetition"] == 1]
    together = execute_batch(batch)
    for cell, out in zip(batch, together, strict=True):
        alone = execute_cell(cell)
        assert out["key"] == alone["key"] and out["rows"] == alone["rows"]
