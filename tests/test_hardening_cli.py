"""The command line: every bad input prints one line and exits with status 2; the registry,
version, stdin and report commands; custom tasks registered with a factory object."""

from __future__ import annotations

import io
import json
import os
import sys
from pathlib import Path

import pytest

from choiceset import ChoiceSetError
from choiceset.cli import main
from choiceset.experiments import load_spec, run_experiment

PLUGIN = str(Path(__file__).with_name("_experiments_plugin.py"))
REPO = Path(__file__).resolve().parents[1]
EXAMPLE_SPEC = REPO / "docs" / "examples" / "custom_task_spec.toml"


def synthetic(out: Path, top: str = "", exp: str = "", task: str = "", tail: str = "") -> str:
    return f"""{top}
learners = ["ours", "noise"]
rationalities = [0.0, 1.0]
n_demos = 2
[experiment]
name = "t"
repetitions = 2
output = "{out}"
kind = "synthetic"
plugins = ["{PLUGIN}"]
{exp}
[[tasks]]
id = "synthetic-v0"
{task}
{tail}"""


def lava(out: Path, top: str = "", exp: str = "", task: str = "", tail: str = "") -> str:
    return f"""{top}
learners = ["ours", "noise"]
rationalities = [0.0, 1.0]
n_demos = 2
[experiment]
name = "lava"
repetitions = 1
output = "{out}"
{exp}
[[tasks]]
id = "lavaworld-v0"
{task}
{tail}"""


def run_cli(args: list[str], capsys) -> tuple[int, str]:
    try:
        main(args)
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    cap = capsys.readouterr()
    return code, cap.out + cap.err


@pytest.fixture(scope="module")
def results(tmp_path_factory) -> Path:
    """A small finished results folder (copied and damaged by the report cases)."""
    base = tmp_path_factory.mktemp("res")
    spec = base / "s.toml"
    spec.write_text(synthetic(base / "out"))
    return run_experiment(load_spec(spec), jobs=1, progress=False).folder


def _bad_inputs(tmp: Path, results: Path) -> dict[str, list[tuple[str, list[str]]]]:
    """``{class: [(case, argv)]}``; files are created in ``tmp``."""
    import shutil

    def spec_file(name: str, content: str | bytes) -> str:
        p = tmp / name
        p.write_bytes(content if isinstance(content, bytes) else content.encode())
        return str(p)

    def run(name: str, text: str) -> list[str]:
        return ["run", spec_file(name, text), "--no-progress", "--no-report"]

    def folder(name: str, damage) -> str:
        dst = tmp / name
        shutil.copytree(results, dst)
        damage(dst)
        return str(dst)

    out = tmp / "never"
    good = synthetic(out)
    cases: dict[str, list[tuple[str, list[str]]]] = {}
    cases["spec file encoding"] = [
        ("binary", ["run", spec_file("bin.toml", os.urandom(512) + b"\xff\xfe\x00")]),
        ("utf-16", ["run", spec_file("u16.toml", good.encode("utf-16"))]),
        ("utf-16-le no bom", ["run", spec_file("u16le.toml", good.encode("utf-16-le"))]),
        ("utf-16-be", ["spec", "show", spec_file("u16be.toml", good.encode("utf-16"))]),
        ("latin-1", ["run", spec_file("latin1.toml", ("# café\n" + good).encode("latin-1"))]),
        ("nul byte", ["run", spec_file("nul.toml", good.replace("n_demos", "n_de\x00mos"))]),
        ("too big", ["run", spec_file("big.toml", "# " + "x" * 1_100_000 + "\n" + good)]),
        ("a directory", ["run", str(tmp)]),
        ("a directory (show)", ["spec", "show", str(tmp)]),
        ("missing file", ["run", str(tmp / "nope.toml")]),
        ("not toml", ["run", spec_file("bad.toml", "[experiment\n")]),
        ("toml array top", ["run", spec_file("arr.toml", "x = [[[[[[1]]]]]]\n")]),
        ("stdin binary", ["run", "-"]),  # stdin is set per case below
    ]
    cases["non-finite numbers"] = [
        ("task param nan", run("p1.toml", lava(out, task="params = { noise_std = nan }"))),
        ("task param inf", run("p2.toml", lava(out, task="params = { input_max = inf }"))),
        ("task param -inf", run("p3.toml", lava(out, task="params = { goal = [1.0, -inf] }"))),
        ("task param nan (synthetic)", run("p4.toml", synthetic(out, task="params = {a = nan}"))),
        ("task param date", run("p5.toml", synthetic(out, task="params = {a = 1979-05-27}"))),
        ("rationality nan", run("r1.toml", synthetic(out).replace("[0.0, 1.0]", "[0.0, nan]"))),
        ("rationality inf", run("r2.toml", synthetic(out).replace("[0.0, 1.0]", "[inf]"))),
        ("rationality huge", run("r3.toml", synthetic(out).replace("[0.0, 1.0]", "[1e300]"))),
        (
            "grid stop inf",
            run(
                "r4.toml",
                synthetic(out).replace("[0.0, 1.0]", "{ start = 0.0, stop = inf, step = 1.0 }"),
            ),
        ),
        ("generator nan", run("g1.toml", lava(out, tail="[generators]\nsparse = {tol = nan}"))),
        (
            "learner config inf",
            run("l1.toml", lava(out, tail="[learner_config]\nbirl_size = inf")),
        ),
    ]
    cases["paths"] = [
        ("nul in spec path", ["run", str(tmp / "a\x00b.toml")]),
        ("nul in --out", ["run", spec_file("o.toml", good), "--out", "a\x00b"]),
        ("nul in output key", run("o2.toml", synthetic(Path("x\\u0000y")))),
        ("nul in report folder", ["report", "r\x00s"]),
        ("non-utf-8 spec path", ["run", os.fsdecode(bytes(tmp / "x") + b"\xff\xfe.toml")]),
        ("non-utf-8 report path", ["report", os.fsdecode(bytes(tmp / "r") + b"\xff")]),
        ("nul in plugin path", run("o3.toml", synthetic(out).replace(".py", ".p\\u0000y.py"))),
        ("output is a file", ["run", spec_file("o4.toml", good), "--out", spec_file("f", "x")]),
    ]
    cases["corrupt results folder (report)"] = [
        (
            "garbage results.parquet",
            ["report", folder("r1", lambda d: (d / "results.parquet").write_bytes(b"PAR1xx"))],
        ),
        (
            "truncated results.parquet",
            [
                "report",
                folder(
                    "r2",
                    lambda d: (d / "results.parquet").write_bytes(
                        (d / "results.parquet").read_bytes()[:300]
                    ),
                ),
            ],
        ),
        (
            "foreign parquet",
            [
                "report",
                folder(
                    "r3",
                    lambda d: (
                        __import__("pandas").DataFrame({"a": [1]}).to_parquet(d / "results.parquet")
                    ),
                ),
            ],
        ),
        (
            "garbage manifest",
            ["report", folder("r4", lambda d: (d / "manifest.json").write_text("{not json"))],
        ),
        (
            "list manifest",
            ["report", folder("r5", lambda d: (d / "manifest.json").write_text("[]"))],
        ),
        (
            "binary manifest",
            ["report", folder("r6", lambda d: (d / "manifest.json").write_bytes(b"\xff\xfe\x00"))],
        ),
        (
            "garbage theory.json",
            ["report", folder("r7", lambda d: (d / "theory.json").write_text("]]"))],
        ),
        (
            "missing results.parquet",
            ["report", folder("r8", lambda d: (d / "results.parquet").unlink())],
        ),
        ("not a results folder", ["report", str(tmp)]),
        ("report folder missing", ["report", str(tmp / "nothing-here")]),
    ]
    syntax = tmp / "syntax_plugin.py"
    syntax.write_text("def broken(:\n    pass\n")
    raising = tmp / "raising_plugin.py"
    raising.write_text("raise RuntimeError('plugin setup failed\\nsecond line')\n")
    exiting = tmp / "exiting_plugin.py"
    exiting.write_text("import sys\nsys.exit(3)\n")
    bad_id = tmp / "bad_id_plugin.py"
    bad_id.write_text("from choiceset.tasks import register\nregister('Bad Id', 'x:y')\n")
    cases["plugins"] = [
        ("syntax error", run("pl1.toml", synthetic(out).replace(PLUGIN, str(syntax)))),
        ("raises", run("pl2.toml", synthetic(out).replace(PLUGIN, str(raising)))),
        ("sys.exit", run("pl3.toml", synthetic(out).replace(PLUGIN, str(exiting)))),
        ("registers a bad id", run("pl4.toml", synthetic(out).replace(PLUGIN, str(bad_id)))),
        ("missing module", run("pl5.toml", synthetic(out).replace(PLUGIN, "no_such_mod_xyz"))),
        ("missing file", run("pl6.toml", synthetic(out).replace(PLUGIN, str(tmp / "no.py")))),
        ("tasks --plugin syntax", ["tasks", "--plugin", str(syntax)]),
        ("learners --plugin raises", ["learners", "--plugin", str(raising)]),
    ]
    huge = str(10**20)
    cases["absurd integers"] = [
        ("--jobs 1e20", ["run", spec_file("j.toml", good), "--jobs", "1e20"]),
        ("--jobs 10**20", ["run", spec_file("j.toml", good), "--jobs", huge]),
        ("--jobs 0", ["run", spec_file("j.toml", good), "--jobs", "0"]),
        ("--jobs -3", ["run", spec_file("j.toml", good), "-j", "-3"]),
        ("reproduce --jobs 1e20", ["reproduce", "--jobs", "1e20"]),
        ("theory --worlds 1e9", ["theory", "--worlds", "1e9"]),
        ("theory --worlds 10**9", ["theory", "--worlds", str(10**9)]),
        ("theory --worlds 0", ["theory", "--worlds", "0"]),
        ("theory --seed -1", ["theory", "--seed", "-1"]),
        ("theory --seed 10**30", ["theory", "--seed", str(10**30)]),
        (
            "repetitions 10**12",
            run("i1.toml", good.replace("repetitions = 2", "repetitions = 1000000000000")),
        ),
        (
            "repetitions 2**70",
            run("i2.toml", good.replace("repetitions = 2", f"repetitions = {2**70}")),
        ),
        ("n_demos 10**9", run("i3.toml", good.replace("n_demos = 2", "n_demos = 1000000000"))),
        ("seed 2**70", run("i4.toml", good.replace('name = "t"', f'name = "t"\nseed = {2**70}'))),
        (
            "draws_per_hypothesis",
            run("i5.toml", lava(out, task="params = { draws_per_hypothesis = 1000000000 }")),
        ),
        ("horizon", run("i6.toml", lava(out, task="params = { horizon = 100000000 }"))),
        ("birl_size", run("i7.toml", lava(out, tail="[learner_config]\nbirl_size = 1000000000"))),
        ("noise_size", run("i8.toml", lava(out, tail="[learner_config]\nnoise_size = 10000000"))),
        (
            "noisy samples",
            run("i9.toml", lava(out, tail="[generators]\nnoisy = {samples = 10000000}")),
        ),
        (
            "sparse max_iter",
            run("i10.toml", lava(out, tail="[generators]\nsparse = {max_iter = 2000000000}")),
        ),
        ("num_worlds", run("i11.toml", good + "\n[theory]\nnum_worlds = 1000000000\n")),
        (
            "grid too fine",
            run("i12.toml", good.replace("[0.0, 1.0]", "{ start = 0.0, stop = 1.0, step = 1e-9 }")),
        ),
        (
            "grid step subnormal",
            run(
                "i12b.toml",
                good.replace("[0.0, 1.0]", "{ start = 0.0, stop = 1.0, step = 5e-324 }"),
            ),
        ),
        (
            "too many cells",
            run(
                "i13.toml",
                good.replace("repetitions = 2", "repetitions = 100000") + "[[generators]]\n" * 11,
            ),
        ),
    ]
    cases["usage"] = [
        ("unknown command", ["frobnicate"]),
        ("unknown option", ["run", "paper-quick", "--bogus"]),
        ("missing argument", ["run"]),
        ("group without command", ["spec"]),
        ("spec show missing", ["spec", "show"]),
        ("bad bool", ["run", "paper-quick", "--progress=maybe"]),
        ("unknown engine", ["run", spec_file("e.toml", good), "--engine", "dask"]),
        ("address without ray", ["run", spec_file("e.toml", good), "--address", "1.2.3.4:1"]),
        (
            "ray refused",
            ["run", spec_file("e.toml", good), "--engine", "ray", "--address", "127.0.0.1:1"],
        ),
        (
            "ray unroutable",
            [
                "run",
                spec_file("e.toml", good),
                "--engine",
                "ray",
                "--address",
                "ray://10.255.255.1:10001",
            ],
        ),
        (
            "ray bad port",
            ["run", spec_file("e.toml", good), "--engine", "ray", "--address", "host:99999"],
        ),
        (
            "ray bad scheme",
            ["run", spec_file("e.toml", good), "--engine", "ray", "--address", "http://x:1"],
        ),
        ("reproduce unknown task", ["reproduce", "no-such-task", "--out", str(tmp / "rep")]),
        ("unknown shipped spec", ["spec", "show", "paper-medium"]),
        ("--worlds text", ["theory", "--worlds", "many"]),
    ]
    return cases


def test_every_bad_input_prints_one_line_and_exits_2(tmp_path, capsys, monkeypatch, results):
    from choiceset.experiments import _engine

    monkeypatch.setattr(_engine, "RAY_CONNECT_TIMEOUT_S", 0.5)
    monkeypatch.chdir(tmp_path)
    cases = _bad_inputs(tmp_path, results)
    failures, counts = [], {}
    for cls, items in cases.items():
        counts[cls] = len(items)
        for name, argv in items:
            stdin = io.TextIOWrapper(io.BytesIO(os.urandom(64) + b"\xff\x00"))
            monkeypatch.setattr(sys, "stdin", stdin)
            code, text = run_cli(argv, capsys)
            lines = text.splitlines()
            if code != 2 or len(lines) != 1 or "Traceback" in text:
                failures.append(f"{cls} / {name}: status {code}, output {text[:400]!r}")
            elif not lines[0].startswith("choiceset: error: "):
                failures.append(f"{cls} / {name}: not an error line: {lines[0]!r}")
    assert not failures, "\n".join(failures)
    assert sum(counts.values()) >= 85
    assert not (tmp_path / "never").exists()  # no bad input created its output folder


def test_errors_name_the_problem(tmp_path, capsys, monkeypatch, results):
    monkeypatch.chdir(tmp_path)
    cases = {n: a for items in _bad_inputs(tmp_path, results).values() for n, a in items}
    expect = {
        "utf-16": "UTF-16",
        "binary": "not UTF-8 text",
        "a directory": "is a folder",
        "task param nan": "tasks[0].params.noise_std: must be a finite number",
        "rationality huge": "rationalities[0]: must be <= 1e+12",
        "nul in --out": "null byte",
        "nul in output key": "experiment.output: a path cannot contain NUL bytes",
        "garbage results.parquet": "results.parquet: not a readable Parquet file",
        "garbage manifest": "manifest.json: cannot read manifest",
        "syntax error": "SyntaxError at line 1",
        "raises": "RuntimeError: plugin setup failed second line",
        "repetitions 10**12": "experiment.repetitions: must be <= 100000",
        "draws_per_hypothesis": "tasks[0].params.draws_per_hypothesis: must be <= 10000",
        "birl_size": "learner_config.birl_size: must be <= 100000",
        "noisy samples": "generators.noisy.samples: must be <= 10000",
        "--jobs 1e20": "'--jobs'",
        "ray refused": "cannot reach the Ray cluster at 127.0.0.1:1",
        "group without command": "missing command (one of: show)",
    }
    for name, fragment in expect.items():
        code, text = run_cli(cases[name], capsys)
        assert code == 2 and fragment in text, (name, text)
        if name.startswith(("task param", "rationality", "repetitions", "draws", "birl")):
            assert ".toml" in text  # the file is named


def test_version_tasks_and_learners(capsys):
    from choiceset import __version__

    assert run_cli(["--version"], capsys) == (0, f"choiceset {__version__}\n")
    code, text = run_cli(["tasks", "--plugin", PLUGIN], capsys)
    assert code == 0 and "lavaworld-v0" in text and "synthetic-extra-v0" in text
    assert "choiceset[nonexistent]" in text and "no (extra missing)" in text
    code, text = run_cli(["learners"], capsys)
    assert code == 0 and all(m in text for m in ("ours", "noise", "birl", "birl-optima", "ideal"))
    assert "extra" in text.splitlines()[0]


def test_run_reads_the_spec_from_stdin_and_ends_with_summary_and_report(
    tmp_path, capsys, monkeypatch
):
    out = tmp_path / "stdin-run"
    data = synthetic(out).encode()
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(data)))
    code, text = run_cli(["run", "-", "--no-progress"], capsys)
    assert code == 0, text
    assert "Learners (means over repetitions" in text and "Ours" in text
    assert (out / "report" / "index.html").is_file() and f"report: {out}" in text
    assert json.loads((out / "manifest.json").read_text())["spec_source"] == "<stdin>"


def test_spec_show_prints_the_defaults_it_fills_in(capsys):
    from choiceset.generators import GeneratorConfig

    code, text = run_cli(["spec", "show", "paper-quick"], capsys)
    assert code == 0
    samples = GeneratorConfig().to_dict()["noisy"]["samples"]
    assert f"samples = {samples}" in text and "draws_per_hypothesis = 20" in text
    assert "birl_fallback_size = 256" in text
    tail = "# Defaults in effect" + text.split("# Defaults in effect", 1)[1]
    assert all(line.startswith("#") or not line for line in tail.splitlines())


# ---- custom tasks: a factory object, registered idempotently ---------------------------------


def test_register_a_factory_object_is_idempotent():
    from choiceset import tasks

    def factory(**kw):
        return tasks.make("lavaworld-v0", **kw)

    try:
        tasks.register("hardening-reach-v0", factory)
        tasks.register("hardening-reach-v0", factory)  # the same plugin imported twice
        assert tasks.make("hardening-reach-v0", horizon=5).params["horizon"] == 5
        with pytest.raises(ChoiceSetError, match="already registered"):
            tasks.register("hardening-reach-v0", "somewhere.else:other")
        with pytest.raises(ChoiceSetError, match="entry point"):
            tasks.register("hardening-other-v0", 42)  # type: ignore[arg-type]
    finally:
        tasks.unregister("hardening-reach-v0")


def test_custom_task_spec_example_learns_on_the_new_task(tmp_path, capsys):
    spec = load_spec(EXAMPLE_SPEC).replace(repetitions=1, output=str(tmp_path / "reach"))
    assert [t.id for t in spec.tasks] == ["reach-v0"]
    r = run_experiment(spec, jobs=1, progress=False)
    assert set(r.table["method"]) == {"ours", "noise", "birl", "ideal"}
    assert set(r.table["task"]) == {"reach-v0"} and r.manifest["status"] == "complete"
    load_spec(EXAMPLE_SPEC)  # importing the plugin again is not an error
