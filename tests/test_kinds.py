"""Kinds of work: a kind registered from outside the package runs end to end through
``choiceset run``; the engine's import graph has no circle and no import from the core into a
kind; the registry refuses clashing keys."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from choiceset import ConfigError
from choiceset.cli import main
from choiceset.experiments import (
    Kind,
    load_spec,
    register_kind,
    registered_kinds,
    unregister_kind,
)

REPO = Path(__file__).resolve().parents[1]
PLUGIN = str(Path(__file__).with_name("_toy_kind_plugin.py"))
PACKAGE = REPO / "src" / "choiceset" / "experiments"


def coin_spec(out: Path, plugins: str = f'plugins = ["{PLUGIN}"]') -> str:
    return f"""
coin_flips = 400

[experiment]
name = "coins"
seed = 3
repetitions = 6
output = "{out}"
{plugins}

[[coins]]
id = "fair"
p_heads = 0.5

[[coins]]
id = "loaded"
p_heads = 0.8
"""


def cli(args: list[str]) -> int:
    try:
        main(args)
    except SystemExit as exc:
        return int(exc.code or 0)
    return 0


@pytest.fixture
def coins_registered():
    yield
    unregister_kind("coins")
    for name, module in list(sys.modules.items()):  # so that the next spec imports it again
        if getattr(module, "__file__", None) == PLUGIN:
            del sys.modules[name]


def test_a_plugin_kind_runs_end_to_end_through_choiceset_run(tmp_path, capsys, coins_registered):
    spec = tmp_path / "coins.toml"
    spec.write_text(coin_spec(tmp_path / "out"))
    assert cli(["run", str(spec), "--jobs", "2", "--no-progress"]) == 0
    table = pd.read_parquet(tmp_path / "out" / "results.parquet")
    assert len(table) == 2 * 6 and set(table["task"]) == {"fair", "loaded"}
    rate = table.groupby("task")["heads"].sum() / table.groupby("task")["flips"].sum()
    assert abs(rate["fair"] - 0.5) < 0.05 and abs(rate["loaded"] - 0.8) < 0.05
    claims = pd.read_csv(tmp_path / "out" / "report" / "tables" / "claims.csv")
    verdicts = dict(zip(claims["task"], claims["verdict"], strict=True))
    assert verdicts == {"fair": "reproduced", "loaded": "not reproduced"}
    page = (tmp_path / "out" / "report" / "index.html").read_text()
    assert "<h2>Coins</h2>" in page and "Coin claims" in page
    # the resolved spec reads back with the kind's keys; unknown keys name their path
    assert load_spec(spec).to_dict()["coin_flips"] == 400
    spec.write_text(coin_spec(tmp_path / "out").replace("p_heads = 0.8", "p_head = 0.8"))
    with pytest.raises(ConfigError, match=r"coins\[1\]\.p_head: unknown key"):
        load_spec(spec)


def test_a_plugin_kind_from_the_environment_gives_the_same_cells(
    tmp_path, capsys, coins_registered
):
    text = coin_spec(tmp_path / "env", plugins="")
    spec = tmp_path / "coins.toml"
    spec.write_text(text)
    env = {**os.environ, "CHOICESET_PLUGINS": PLUGIN, "PYTHONPATH": str(REPO / "src")}
    done = subprocess.run(
        [sys.executable, "-m", "choiceset", "run", str(spec), "-j", "1", "--no-progress"],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    a = pd.read_parquet(tmp_path / "env" / "results.parquet")
    spec.write_text(coin_spec(tmp_path / "file"))
    assert cli(["run", str(spec), "-j", "1", "--no-progress", "--no-report"]) == 0
    b = pd.read_parquet(tmp_path / "file" / "results.parquet")
    assert a.equals(b)
    # without the plugin the kind's keys are unknown: one line naming the key, exit 2
    spec.write_text(text)
    without = subprocess.run(
        [sys.executable, "-m", "choiceset", "run", str(tmp_path / "coins.toml")],
        capture_output=True,
        text=True,
        env={**env, "CHOICESET_PLUGINS": ""},
        timeout=300,
    )
    assert without.returncode == 2
    assert "coin_flips: unknown key" in without.stderr.strip().splitlines()[-1]


def test_the_registry_refuses_a_key_another_kind_owns():
    class Greedy(Kind):
        name = "greedy"
        keys = ("tasks",)
        row_kind = "greedy"

    with pytest.raises(ConfigError, match="key 'tasks' belongs to kind 'simulation'"):
        register_kind(Greedy())

    class Core(Kind):
        name = "core-thief"
        keys = ("generators",)
        row_kind = "core-thief"

    with pytest.raises(ConfigError, match="engine's own"):
        register_kind(Core())

    class NoRows(Kind):
        name = "no-rows"
        keys = ("no_rows",)

    with pytest.raises(ConfigError, match="set row_kind"):
        register_kind(NoRows())
    assert [k.name for k in registered_kinds()][:4] == ["simulation", "study", "theory", "worlds"]


# ---- the import graph ------------------------------------------------------------------------


def _module_name(path: Path) -> str:
    rel = path.relative_to(REPO / "src").with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path: Path) -> set[str]:
    """Absolute names of every module ``path`` imports (top level and inside functions)."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join([*base, node.module] if node.module else base)
            else:
                mod = node.module or ""
            out.add(mod)
            out.update(f"{mod}.{a.name}" for a in node.names)
    return out


def _graph() -> dict[str, set[str]]:
    files = sorted(PACKAGE.rglob("*.py"))
    names = {_module_name(p): p for p in files}
    return {n: {m for m in _imports(p) if m in names and m != n} for n, p in names.items()}


def _kind_of(module: str) -> str | None:
    parts = module.split(".")
    if len(parts) >= 4 and parts[2] == "kinds":
        return parts[3]
    return None


def test_no_core_module_imports_a_kind_and_no_kind_imports_another():
    graph = _graph()
    facade = {"choiceset.experiments", "choiceset.experiments.kinds"}
    core = [m for m in graph if _kind_of(m) is None and m not in facade]
    assert "choiceset.experiments._engine" in core and "choiceset.experiments._spec" in core
    for m in core:
        bad = sorted(d for d in graph[m] if _kind_of(d) is not None or d in facade)
        assert not bad, f"core module {m} imports {bad}"
    for m in graph:
        k = _kind_of(m)
        if k is None:
            continue
        other = sorted(d for d in graph[m] if _kind_of(d) not in (None, k) or d in facade)
        assert not other, f"kind module {m} imports {other}"


def test_the_engine_has_no_import_circle():
    graph = _graph()
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                circle = [*stack[stack.index(d) :], d]
                raise AssertionError("import circle: " + " -> ".join(circle))
            if d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_spec_show_prints_every_kinds_defaults(capsys):
    assert cli(["spec", "show", "paper-quick"]) == 0
    tail = capsys.readouterr().out.split("# Defaults in effect", 1)[1]
    assert all(line.startswith("#") or not line for line in tail.splitlines()[1:])
    for table in ("[[tasks]]", "[[generators]]", "[learner_config]", "[sampler_options]"):
        assert f"# {table}" in tail, table


def test_core_functions_are_short_and_every_module_says_what_it_owns():
    for path in sorted(PACKAGE.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        assert ast.get_docstring(tree), f"{path.name} has no module docstring"
        if path.name not in ("_engine.py", "_spec.py", "_report.py", "_kinds.py", "_cells.py"):
            continue
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef):
                length = node.end_lineno - node.lineno + 1
                assert length <= 80, f"{path.name}: {node.name} has {length} lines"
