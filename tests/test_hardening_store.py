"""The results store verifies every cell file, never loses finished work, and records the real
state of a run (interrupted, failed) in its manifest."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from choiceset import ChoiceSetError, ConfigError
from choiceset.experiments import (
    ResultsStore,
    _store,
    load_spec,
    register_cell_kind,
    run_experiment,
)
from choiceset.experiments._store import StoreError

PLUGIN = str(Path(__file__).with_name("_experiments_plugin.py"))
REPO = Path(__file__).resolve().parents[1]


def spec_text(out: Path, *, reps: int = 3, seed: int = 7, kind: str = "synthetic") -> str:
    return f"""
learners = ["ours", "noise"]
rationalities = [0.0, 1.0]
n_demos = 2

[experiment]
name = "t"
seed = {seed}
repetitions = {reps}
output = "{out}"
kind = "{kind}"
plugins = ["{PLUGIN}"]

[[tasks]]
id = "synthetic-v0"
"""


def make_spec(tmp_path: Path, out: str = "out", name: str = "spec.toml", **kw) -> Path:
    p = tmp_path / name
    p.write_text(spec_text(tmp_path / out, **kw))
    return p


def cell_files(folder: Path) -> list[Path]:
    return sorted(
        p for p in (folder / "cells").glob("*/*.parquet") if p.parent.name != "quarantine"
    )


def quarantined(folder: Path) -> list[Path]:
    return sorted((folder / "cells" / "quarantine").glob("*.parquet"))


def reference(tmp_path: Path, spec: Path):
    return pq.read_table(
        run_experiment(load_spec(spec), jobs=1, output=tmp_path / "ref", progress=False).folder
        / "results.parquet"
    )


# ---- A1: every cell file is verified against the cell it claims to be -----------------------


@pytest.mark.parametrize(
    "damage",
    [
        "truncate",
        "garbage",
        "empty",
        "other-cell",
        "other-experiment",
        "extra-rows",
        "edited-name",
        "edited-value",
    ],
)
def test_a_bad_cell_file_is_quarantined_and_recomputed(tmp_path, capsys, damage):
    spec = make_spec(tmp_path)
    first = run_experiment(load_spec(spec), jobs=1, progress=False)
    files = cell_files(first.folder)
    victim, donor = files[0], files[1]
    original = victim.read_bytes()
    if damage == "truncate":
        victim.write_bytes(original[: len(original) // 2])
    elif damage == "garbage":
        victim.write_bytes(os.urandom(2000))
    elif damage == "empty":
        victim.write_bytes(b"")
    elif damage == "other-cell":  # a valid file of this experiment's next repetition
        victim.write_bytes(donor.read_bytes())
    elif damage == "other-experiment":  # the same cell of an experiment with another seed
        other = run_experiment(
            load_spec(make_spec(tmp_path, "other", "other.toml", seed=8)), jobs=1, progress=False
        )
        victim.write_bytes(cell_files(other.folder)[0].read_bytes())
    elif damage == "extra-rows":  # the right cell's metadata, but rows appended (merged)
        import pyarrow as pa

        t = pq.read_table(victim)
        meta = t.schema.metadata
        bigger = pa.concat_tables([t, t]).replace_schema_metadata(meta)
        pq.write_table(bigger, victim)
    else:  # one value edited in place, metadata kept: only the rows' checksum can tell
        import pyarrow as pa

        t = pq.read_table(victim)
        col = "method" if damage == "edited-name" else "belief_true"
        values = t.column(col).to_pylist()
        values[0] = "no3se" if damage == "edited-name" else values[0] * 0.5 + 0.25
        edited = t.set_column(t.column_names.index(col), col, pa.array(values))
        pq.write_table(edited.replace_schema_metadata(t.schema.metadata), victim)
    bad_bytes = victim.read_bytes()
    capsys.readouterr()

    again = run_experiment(load_spec(spec), jobs=1, progress=False)
    err = capsys.readouterr().err
    assert (again.cells_computed, again.cells_reused) == (1, 2)
    lines = [line for line in err.splitlines() if "corrupt cell file" in line]
    assert len(lines) == 1 and victim.name in lines[0], err
    (q,) = quarantined(first.folder)
    assert q.read_bytes() == bad_bytes  # moved aside, never deleted
    assert again.manifest["status"] == "complete"
    assert again.manifest["cells_quarantined"][0]["moved_to"] == str(q)
    assert victim.read_bytes() != bad_bytes
    table = pq.read_table(first.folder / "results.parquet")
    assert table.equals(reference(tmp_path, spec))  # no duplicate, none lost
    assert sorted(set(table.column("repetition").to_pylist())) == [0, 1, 2]


def test_cell_key_is_in_the_metadata_and_read_cell_verifies(tmp_path):
    spec = make_spec(tmp_path, reps=2)
    r = run_experiment(load_spec(spec), jobs=1, progress=False)
    store = ResultsStore(r.folder)
    a, b = cell_files(r.folder)
    _, meta = store.read_cell(a.stem)
    assert meta["key"] == a.stem and meta["n_rows"] == 4
    a.write_bytes(b.read_bytes())
    with pytest.raises(StoreError, match=f"{a.name}: holds"):
        store.read_cell(a.stem)
    assert isinstance(StoreError("x"), ChoiceSetError)


# ---- A2: the lock comes first, always --------------------------------------------------------


def test_force_new_never_moves_a_folder_that_is_being_written(tmp_path):
    spec = load_spec(make_spec(tmp_path, reps=1))
    run_experiment(spec, jobs=1, progress=False)
    out = tmp_path / "out"
    before = sorted(p.name for p in cell_files(out))
    holder = ResultsStore(out)
    with holder.open_for(spec.to_dict()):  # a running run holds the folder
        with pytest.raises(ConfigError, match="another run is writing"):
            run_experiment(spec, jobs=1, progress=False, force_new=True)
        assert sorted(p.name for p in cell_files(out)) == before
        assert not list(tmp_path.glob("out.old-*"))  # nothing was moved
    r = run_experiment(spec, jobs=1, progress=False, force_new=True)  # free now: moves it
    assert r.moved_to and sorted(p.name for p in cell_files(Path(r.moved_to))) == before


def test_a_run_stops_writing_when_its_folder_is_moved_away(tmp_path):
    spec = load_spec(make_spec(tmp_path, reps=3))
    out = tmp_path / "out"
    store = ResultsStore(out)
    cells = []

    def moving_cell(cell):
        if cell["repetition"] == 1:  # someone renames the folder while the run writes
            os.replace(out, tmp_path / "elsewhere")
            (out / "cells").mkdir(parents=True)
        cells.append(cell["repetition"])
        return [{"task": cell["task"], "repetition": cell["repetition"], "x": 1.0}], {}

    register_cell_kind("hardening-moving", moving_cell)
    spec = spec.replace(kind="hardening-moving")
    with pytest.raises(StoreError, match="moved or replaced while this run was writing"):
        run_experiment(spec, jobs=1, progress=False)
    assert not cell_files(out)  # nothing written into the folder that now has the name
    assert len(cell_files(tmp_path / "elsewhere")) == 1
    del store


# ---- A3: the manifest records the real state; finished work is kept --------------------------


def _failing_write(fail_on: str, err: int):
    real = _store._write_all

    def write(fh, data):
        if fail_on in fh.name:
            raise OSError(err, os.strerror(err))
        real(fh, data)

    return write


@pytest.mark.parametrize("err", [errno.ENOSPC, errno.EROFS])
def test_full_disk_or_read_only_folder_is_recorded_and_names_the_file(tmp_path, monkeypatch, err):
    spec = load_spec(make_spec(tmp_path, reps=3))
    run_experiment(spec.replace(repetitions=1), jobs=1, progress=False)  # one cell saved
    monkeypatch.setattr(_store, "_write_all", _failing_write(".parquet", err))
    with pytest.raises(StoreError) as info:
        run_experiment(spec, jobs=1, progress=False)
    msg = str(info.value)
    assert ".tmp-" not in msg and "cells" in msg and os.strerror(err) in msg
    assert "1 of 3 cells saved" in " ".join(info.value.__notes__)
    out = tmp_path / "out"
    m = json.loads((out / "manifest.json").read_text())
    assert m["status"] == "failed" and os.strerror(err) in m["error"]
    assert len(cell_files(out)) == 1  # the finished cell is kept
    assert not [p for p in out.rglob(".tmp-*")]  # temporary files cleaned up


def test_a_failing_cell_is_recorded_as_failed(tmp_path):
    def failing(cell):
        if cell["repetition"] == 1:
            raise ConfigError("cell exploded on purpose")
        return [{"task": cell["task"], "repetition": cell["repetition"], "x": 1.0}], {}

    register_cell_kind("hardening-failing", failing)
    spec = load_spec(make_spec(tmp_path, reps=3)).replace(kind="hardening-failing")
    with pytest.raises(ConfigError, match="exploded"):
        run_experiment(spec, jobs=1, progress=False)
    m = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert m["status"] == "failed" and "exploded" in m["error"] and m["cells_computed"] == 1
    assert len(cell_files(tmp_path / "out")) == 1


def _start(spec: Path, tmp_path: Path, jobs: int) -> subprocess.Popen:
    env = {**os.environ, "CHOICESET_TEST_SLEEP": "0.3", "PYTHONPATH": str(REPO / "src")}
    cmd = [sys.executable, "-m", "choiceset", "run", str(spec), "--jobs", str(jobs)]
    cmd += ["--no-progress"]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.parametrize(("sig", "jobs"), [(signal.SIGTERM, 1), (signal.SIGINT, 2)])
def test_sigterm_and_ctrl_c_record_interrupted_and_keep_cells(tmp_path, sig, jobs):
    spec = make_spec(tmp_path, reps=40)
    out = tmp_path / "out"
    proc = _start(spec, tmp_path, jobs)
    deadline = time.monotonic() + 40
    while time.monotonic() < deadline and proc.poll() is None:
        if (out / "cells").is_dir() and len(cell_files(out)) >= 2:
            break
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()
    t0 = time.monotonic()
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=20)
    assert time.monotonic() - t0 < 3.0, "stopping must not wait for running cells"
    assert proc.returncode == (130 if sig == signal.SIGINT else 143)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "interrupted" in lines[0] and "Traceback" not in err, err
    m = json.loads((out / "manifest.json").read_text())
    saved = len(cell_files(out))
    assert m["status"] == "interrupted" and m["cells_computed"] == saved >= 2
    assert f"{saved} of 40 cells saved" in lines[0]
    assert not list(out.rglob(".tmp-*"))


POOL_PLUGIN = """
import time
from choiceset.experiments import register_cell_kind


def cell(c):
    if c["repetition"] == 3:
        time.sleep(1.5)
        raise ValueError("repetition 3 failed on purpose")
    return [{"task": c["task"], "repetition": c["repetition"], "x": 1.0}], {}


register_cell_kind("hardening-pool-failing", cell)
"""


def test_a_failing_cell_in_the_pool_keeps_the_cells_that_finished(tmp_path):
    plugin = tmp_path / "pool_plugin.py"
    plugin.write_text(POOL_PLUGIN)
    text = spec_text(tmp_path / "out", reps=6, kind="hardening-pool-failing")
    text = text.replace(f'plugins = ["{PLUGIN}"]', f'plugins = ["{PLUGIN}", "{plugin}"]')
    spec = tmp_path / "pool.toml"
    spec.write_text(text)
    with pytest.raises(ValueError, match="failed on purpose"):
        run_experiment(load_spec(spec), jobs=2, progress=False)
    m = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert m["status"] == "failed" and "repetition 3 failed" in m["error"]
    assert m["cells_computed"] == len(cell_files(tmp_path / "out")) == 5


def test_reproduce_moves_an_unreadable_theory_json_aside(tmp_path, capsys):
    from choiceset.experiments import reproduce

    text = spec_text(tmp_path / "unused", reps=1) + "\n[theory]\nnum_worlds = 2\n"
    spec = tmp_path / "th.toml"
    spec.write_text(text)
    first = reproduce(spec=spec, out=tmp_path / "rep", jobs=1, progress=False)
    theory = first.run.folder / "theory.json"
    theory.write_text("{broken")
    again = reproduce(spec=spec, out=tmp_path / "rep", jobs=1, progress=False)
    assert again.theory["status"] == "ok"
    (kept,) = theory.parent.glob("theory.json.corrupt-*")
    assert kept.read_text() == "{broken"
    assert "unreadable theory.json moved to" in capsys.readouterr().err


def test_stale_temporary_files_of_a_killed_run_are_removed(tmp_path):
    spec = load_spec(make_spec(tmp_path, reps=1))
    r = run_experiment(spec, jobs=1, progress=False)
    stale = [
        r.folder / ".tmp-manifest.json-1-2",
        cell_files(r.folder)[0].with_name(".tmp-x.parquet-1-2"),
    ]
    for p in stale:
        p.write_bytes(b"partial")
    run_experiment(spec, jobs=1, progress=False)
    assert not any(p.exists() for p in stale)
