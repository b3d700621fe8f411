"""Hostile files and streams, run out of process so that what C code writes is seen too: every
case ends in one line on stderr and exit status 2 (or succeeds without raw third-party output),
within a bounded time and memory."""

from __future__ import annotations

import io
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from choiceset import save_demonstrations
from choiceset._safeio import check_npz, regular_file
from choiceset.tasks import Demonstration, make

REPO = Path(__file__).resolve().parents[1]


def cli(args: list[str], cwd: Path, env: dict[str, str] | None = None, timeout: float = 60):
    full = {**os.environ, "PYTHONPATH": str(REPO / "src"), **(env or {})}
    full.pop("CHOICESET_DEBUG", None)
    proc = subprocess.run(
        [sys.executable, "-m", "choiceset", *args],
        cwd=cwd,
        env=full,
        capture_output=True,
        text=True,
        timeout=timeout,
        stdin=subprocess.DEVNULL,
    )
    return proc.returncode, proc.stdout, proc.stderr


def _header(shape: tuple[int, ...], descr: str = "<f8") -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": descr, "fortran_order": False, "shape": shape}
    )
    return buf.getvalue()  # the magic string, the format version and the header


@pytest.fixture(scope="module")
def hostile(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("hostile")
    os.mkfifo(d / "fifo.npz")
    with zipfile.ZipFile(d / "claims-8tb.npz", "w") as z:  # a 1 KB header claiming 8 TB
        z.writestr("inputs.npy", _header((10**12,)))
    with zipfile.ZipFile(d / "bomb.npz", "w", compression=zipfile.ZIP_DEFLATED) as z:
        with z.open("inputs.npy", "w", force_zip64=True) as fh:  # 1.5 GB of zeros, ~1.5 MB
            fh.write(_header((3 * 2**26,)))
            chunk = bytes(2**24)
            for _ in range(3 * 2**29 // 2**24):
                fh.write(chunk)
    with zipfile.ZipFile(d / "pickled.npz", "w") as z:
        z.writestr("inputs.npy", _header((3,), "|O") + b"\x80\x04N.")
    (d / "plain.npy").write_bytes(_header((2,)) + bytes(16))
    return d


@pytest.mark.parametrize(
    ("name", "needle"),
    [
        ("fifo.npz", "FIFO"),
        ("claims-8tb.npz", "above the limit"),
        ("bomb.npz", "above the limit"),
        ("pickled.npz", "pickle"),
        ("plain.npy", "not a demonstration .npz file"),
        (".", "folder"),
        ("missing.npz", "no such file"),
    ],
)
def test_hostile_demo_files_get_one_line_and_exit_2(hostile, name, needle):
    code, out, err = cli(["learn", name], hostile, timeout=60)
    assert code == 2, (out, err)
    assert out == "" and len(err.strip().splitlines()) == 1, err
    assert err.startswith("choiceset: error: ") and needle in err, err


def test_the_load_budget_is_configurable(tmp_path):
    task = make("lavaworld-v0")
    rng = np.random.default_rng(0)
    ctx = task.sample_contexts(1, rng)[0]
    u = task.human.demonstrate(ctx, 1.0, rng)
    path = save_demonstrations(
        tmp_path / "d.npz",
        [Demonstration(ctx, u, task.model.rollout(u[None], ctx)[0])],
        task_id="lavaworld-v0",
    )
    check_npz(path, ValueError)  # well within the default 1 GiB
    with pytest.raises(ValueError, match="above the limit"):
        check_npz(path, ValueError, budget=64)
    code, _, err = cli(["learn", "d.npz"], tmp_path, env={"CHOICESET_MAX_LOAD_BYTES": "64"})
    assert code == 2 and "above the limit" in err and len(err.strip().splitlines()) == 1
    code, _, err = cli(["learn", "d.npz"], tmp_path, env={"CHOICESET_MAX_LOAD_BYTES": "lots"})
    assert code == 2 and "CHOICESET_MAX_LOAD_BYTES" in err and len(err.strip().splitlines()) == 1


def test_regular_file_never_opens_what_it_refuses(tmp_path):
    os.mkfifo(tmp_path / "p")
    for path, needle in ((tmp_path / "p", "FIFO"), (Path("/dev/zero"), "device")):
        with pytest.raises(ValueError, match=needle):
            regular_file(path, "spec", ValueError)


def test_pybullet_banner_never_reaches_the_terminal(tmp_path):
    pytest.importorskip("pybullet")
    script = "from choiceset import tasks; tasks.make('swarm-v0'); print('made')"
    proc = subprocess.run(
        [sys.executable, "-c", script],
        env={**os.environ, "PYTHONPATH": str(REPO / "src")},
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == "made\n" and "build time" not in proc.stderr, proc.stderr


def test_python_warnings_are_one_line_after_a_successful_command(tmp_path):
    plugin = tmp_path / "warn.py"
    plugin.write_text(
        "import warnings\n"
        "from choiceset.learners import register_learner, get_learner\n"
        "warnings.warn('a third-party note\\nspread over two lines', UserWarning)\n"
        "warnings.warn('a third-party note\\nspread over two lines', UserWarning)\n"
    )
    code, _, err = cli(["learners", "--plugin", str(plugin)], tmp_path)
    assert code == 0, err
    lines = err.strip().splitlines()
    assert lines == ["choiceset: warning: UserWarning: a third-party note spread over two lines"]


def test_spec_on_stdin_is_read_bounded_and_closed_stdin_is_an_error(tmp_path):
    full = {**os.environ, "PYTHONPATH": str(REPO / "src")}
    with open("/dev/zero", "rb") as zero:
        proc = subprocess.run(
            [sys.executable, "-m", "choiceset", "run", "-"],
            cwd=tmp_path,
            env=full,
            stdin=zero,
            capture_output=True,
            text=True,
            timeout=60,
        )
    assert proc.returncode == 2 and "a spec is at most" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    closed = subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys; sys.stdin.close(); from choiceset.cli import main; main(['run', '-'])",
        ],
        cwd=tmp_path,
        env=full,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert closed.returncode == 2 and "standard input is closed" in closed.stderr
    assert len(closed.stderr.strip().splitlines()) == 1


def test_deeply_nested_meta_is_one_line_and_exit_2(tmp_path):
    meta = '{"format": "choiceset.demonstrations", "format_version": 1, "task_id": "lavaworld-v0",'
    meta += ' "info": ' + "[" * 100_000 + "]" * 100_000 + "}"
    np.savez(
        tmp_path / "deep.npz",
        contexts=np.zeros((1, 2)),
        inputs=np.zeros((1, 3, 2)),
        states=np.zeros((1, 4, 4)),
        meta=np.array(meta),
    )
    code, _, err = cli(["learn", "deep.npz"], tmp_path)
    assert code == 2 and "nested too deeply" in err and len(err.strip().splitlines()) == 1, err


def test_learn_applies_the_spec_limits_to_the_file_task_params(tmp_path):
    task = make("lavaworld-v0")
    rng = np.random.default_rng(0)
    ctx = task.sample_contexts(1, rng)[0]
    u = task.human.demonstrate(ctx, 1.0, rng)
    save_demonstrations(
        tmp_path / "d.npz",
        [Demonstration(ctx, u, task.model.rollout(u[None], ctx)[0])],
        task_id="lavaworld-v0",
        task_params={"horizon": 10**8},
    )
    code, _, err = cli(["learn", "d.npz"], tmp_path)
    assert code == 2 and "task_params.horizon: must be <= 10000" in err, err
    assert len(err.strip().splitlines()) == 1
