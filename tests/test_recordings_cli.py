"""The worked example end to end, ``choiceset import``, ``choiceset learn --task`` and
``choiceset check-task``: exit statuses and one-line errors."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from choiceset.cli import main
from choiceset.trajectories import load_trajectories

EXAMPLES = Path(__file__).resolve().parents[1] / "docs" / "examples" / "recordings"
TASK = str(EXAMPLES / "panda_cup.toml")
sys.path.insert(0, str(EXAMPLES))
from record_panda import write_csv  # noqa: E402


def run_cli(args: list[str], capsys) -> tuple[int, str]:
    try:
        main([str(a) for a in args])
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    cap = capsys.readouterr()
    return code, cap.out + cap.err


@pytest.fixture(scope="module")
def csv_folder(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("recordings")
    write_csv(folder, n=4, rate=100.0, seed=0)
    return folder


def test_worked_example_three_learners_in_one_command(csv_folder, tmp_path, capsys):
    """Joint-state CSV files of a Panda at 100 Hz and a task file -> Ours, Noise and BIRL."""
    out = tmp_path / "post"
    args = ["learn", "--task", TASK, csv_folder, "-l", "ours,noise,birl", "-b", "5", "-o", out]
    code, text = run_cli(args, capsys)
    assert code == 0, text
    assert "panda-cup: 4 demonstration(s), learner ours, noise, birl" in text
    assert "-- all learners" in text
    for name in ("ours", "noise", "birl"):
        s = json.loads((out / name / "summary.json").read_text())
        assert s["learner"] == name and s["n_demos"] == 4 and len(s["inputs"]) == 4
        assert s["feature_names"] == ["to_target", "tilt", "height"]
        assert abs(sum(s["probabilities"]) - 1) < 1e-9
        p = np.asarray(s["probabilities"])
        assert p[[1, 3, 5]].sum() > 0.7, (name, p)  # every learner: keep the cup upright
        if name != "noise":  # Noise's jitter barely tells a high from a low carry
            assert s["map_index"] == 1, (name, p)  # reach the target, keeping it upright
        assert (out / name / "posterior.png").is_file()
    code, text = run_cli(["learn", "--task", TASK, csv_folder, "-l", "ours", "-o", out], capsys)
    assert code == 0 and (out / "summary.json").is_file()  # one learner: --out itself


def test_import_then_learn_from_csv_and_a_ros2_bag(csv_folder, tmp_path, capsys):
    pytest.importorskip("rosbags", reason="the ROS 2 importer needs the ros extra")
    from record_panda import write_bags

    lib = tmp_path / "lib"
    code, text = run_cli(["import", "csv", *sorted(csv_folder.glob("*.csv")), "-o", lib,
                          "--channels", "gripper", "-b", "5"], capsys)  # fmt: skip
    assert code == 0, text
    assert "imported 4 trajectory(ies)" in text
    files = sorted(lib.glob("*.npz"))
    assert len(files) == 4 and load_trajectories(files[0])[0].rationality == 5.0
    bags = write_bags(tmp_path / "bags", n=4, rate=100.0, seed=0)  # the same motions
    code, text = run_cli(["import", "rosbag", *bags, "-o", tmp_path / "fromros"], capsys)
    assert code == 0, text
    a = load_trajectories(files[0])[0]
    b = load_trajectories(tmp_path / "fromros" / "demo_01.npz")[0]
    np.testing.assert_allclose(a.states, b.states, atol=1e-6)  # CSV keeps 6 decimals
    for src in (lib, tmp_path / "fromros"):
        out = tmp_path / f"post-{src.name}"
        code, text = run_cli(["learn", "--task", TASK, src, "-l", "noise", "-b", "5", "-o", out],
                             capsys)  # fmt: skip
        assert code == 0, text
        assert json.loads((out / "summary.json").read_text())["rationality"] == 5.0
    code, text = run_cli(["import", "csv", files[0].with_suffix(".csv"), "-o", lib], capsys)
    assert code == 2 and len(text.strip().splitlines()) == 1


def test_check_task(tmp_path, capsys):
    code, text = run_cli(["check-task", TASK], capsys)
    assert code == 0, text
    assert "linear_dynamics: agrees with rollout" in text and "contract holds" in text
    bad = tmp_path / "bad.py"
    bad.write_text(
        "import numpy as np\n"
        "from choiceset.trajectories import TrajectoryModel, state_value\n"
        "class Wild(TrajectoryModel):\n"
        "    def plan(self, weights, context):\n"
        "        return np.full((self.horizon, self.input_dim), 9.0)\n"
        "def task():\n"
        "    return Wild(5, (state_value(0),), [[1.0]], [-1], [1])\n"
    )
    code, text = run_cli(["check-task", f"{bad}:task"], capsys)
    assert code == 2 and "plan(hypothesis 0) leaves the input bounds" in text
    assert len(text.strip().splitlines()) == 1


def test_bad_inputs_print_one_line_and_exit_2(csv_folder, tmp_path, capsys):
    junk = tmp_path / "junk.csv"
    junk.write_text("time,a\n0,1\n0,2\n")
    empty = tmp_path / "empty"
    empty.mkdir()
    cases = [
        ["import", "bvh", junk, "-o", tmp_path / "x"],
        ["import", "csv", junk, "-o", tmp_path / "x"],
        ["import", "robomimic", tmp_path / "missing.hdf5", "-o", tmp_path / "x"],
        ["import", "lerobot", empty, "-o", tmp_path / "x"],
        ["learn", "--task", TASK, junk, "-o", tmp_path / "y"],
        ["learn", "--task", TASK, empty, "-o", tmp_path / "y"],
        ["learn", "--task", TASK, csv_folder, "-l", "ideal", "-o", tmp_path / "y"],
        ["learn", "--task", TASK, csv_folder, "-l", "ours,ours", "-o", tmp_path / "y"],
        ["learn", "--task", tmp_path / "nope.toml", csv_folder, "-o", tmp_path / "y"],
        ["learn", "--task", "nomodule_xyz:f", csv_folder, "-o", tmp_path / "y"],
        ["learn", csv_folder / "demo_01.csv", csv_folder / "demo_02.csv"],
        ["check-task", "nomodule_xyz:f"],
    ]
    for args in cases:
        code, text = run_cli(args, capsys)
        assert code == 2, (args, text)
        assert len(text.strip().splitlines()) == 1, text
        assert text.startswith("choiceset: error:"), text


def test_demonstration_files_name_a_known_task(csv_folder, tmp_path, capsys):
    import choiceset as cs
    from choiceset.trajectories import load_task, read_table

    task = load_task(TASK)
    trajs = read_table(sorted(csv_folder.glob("*.csv"))[0], **dict(task.table))
    demos = task.demonstrations(trajs)
    with pytest.raises(cs.UnknownNameError, match="unknown task 'my-task-v0'"):
        cs.save_demonstrations(tmp_path / "d", demos, task_id="my-task-v0")
    # a learning task's reference is a valid task id: learn needs no --task then
    p = cs.save_demonstrations(tmp_path / "d", demos, task_id=TASK)
    code, text = run_cli(["learn", p, "-l", "noise", "-o", tmp_path / "o"], capsys)
    assert code == 0, text
    assert "panda-cup: 1 demonstration(s)" in text


def test_continuous_posterior_from_recordings(csv_folder, tmp_path, capsys, monkeypatch):
    import arviz as az

    out = tmp_path / "c"
    args = ["learn", "--task", TASK, csv_folder, "-l", "ours", "--continuous", "-b", "5"]
    code, text = run_cli([*args, "-o", out], capsys)
    assert code == 0, text
    assert "converged" in text and "theta_hat" in text
    idata = az.from_netcdf(out / "posterior.nc")
    assert list(idata.posterior["feature"].values) == ["to_target", "tilt", "height"]
    s = json.loads((out / "summary.json").read_text())
    assert s["mode"] == "continuous" and s["theta_hat"][1] < 0  # keep the cup upright
    # by default --sampler auto stops at the target ESS; --target-ess 0 draws --num-samples
    assert s["target_ess"] == 4000 and s["stopped_by"] == "target" and s["num_draws"] < 1000
    assert s["min_ess"] >= 4000 and s["max_rhat"] <= 1.01
    code, text = run_cli([*args, "-o", tmp_path / "all", "--target-ess", "0"], capsys)
    assert code == 0, text
    full = json.loads((tmp_path / "all" / "summary.json").read_text())
    assert full["num_draws"] == 1000 and full["target_ess"] is None
    assert full["stopped_by"] == "num_samples"
    assert abs(full["theta_hat"][1] - s["theta_hat"][1]) < 0.05
    # the default target is a stopping rule: not reaching it is no warning (given, it is one)
    from choiceset.cli import _learn

    monkeypatch.setattr(_learn, "DEFAULT_TARGET_ESS", 1e9)
    few = ["--num-samples", "60", "--overwrite"]
    code, text = run_cli([*args, "-o", tmp_path / "d", *few], capsys)
    assert code == 0 and "target not reached" not in text, text
    assert json.loads((tmp_path / "d" / "summary.json").read_text())["stopped_by"] == "num_samples"
    code, text = run_cli([*args, "-o", tmp_path / "d", *few, "--target-ess", "1e9"], capsys)
    assert code == 0 and "target not reached" in text, text


def test_import_splits_a_session_at_a_button(tmp_path, capsys):
    import pandas as pd

    t = np.arange(40) * 0.01
    df = pd.DataFrame({"time": t, "a": np.sin(t), "b": np.cos(t)})
    df["button"] = ((t > 0.05) & (t < 0.15)) | (t > 0.25)
    df["button"] = df["button"].astype(float)
    df.to_csv(tmp_path / "session.csv", index=False)
    args = ["import", "csv", tmp_path / "session.csv", "-o", tmp_path / "o", "--channels"]
    code, text = run_cli([*args, "button", "--split-on", "button"], capsys)
    assert code == 0, text
    segs = load_trajectories(tmp_path / "o" / "session.npz")
    assert [len(s) for s in segs] == [9, 14] and segs[0].state_names == ("a", "b")
    code, text = run_cli([*args, "button", "--split-on", "grip", "--overwrite"], capsys)
    assert code == 2 and "no channel 'grip'" in text and len(text.strip().splitlines()) == 1
