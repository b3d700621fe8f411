"""A fixed sample of ``benchmarks/hostile_cli.py``'s hostile inputs, run out of process: each
either succeeds or prints one line ``choiceset: error: ...`` and exits 2 (no traceback, no hang,
nothing written at the C level)."""

from __future__ import annotations

import importlib.util
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location(
    "hostile_cli", REPO / "benchmarks" / "hostile_cli.py"
)
assert _spec and _spec.loader
hostile = importlib.util.module_from_spec(_spec)
sys.modules["hostile_cli"] = hostile
_spec.loader.exec_module(hostile)

#: Cases kept per family: the first ones with an expected error, then one valid input.
PER_FAMILY = 2


def _sample(cases: list) -> list:
    chosen: list = []
    for fam in dict.fromkeys(c.family for c in cases):
        mine = [c for c in cases if c.family == fam]
        bad = [c for c in mine if c.expect == "error"] or mine
        chosen += bad[:PER_FAMILY]
    return chosen


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory) -> list:
    tmp = tmp_path_factory.mktemp("hostile")
    cases = _sample(hostile.build(tmp, seed=0))
    work = tmp / "cwd"
    work.mkdir()
    with ThreadPoolExecutor(2) as pool:
        return list(pool.map(lambda c: hostile.run_case(c, work, 30.0), cases))


def test_the_sample_covers_every_family(outcomes):
    assert len(outcomes) >= 25
    assert len({c.family for c in outcomes}) >= 15


def test_every_sampled_case_succeeds_or_prints_one_error_line(outcomes):
    bad = [
        f"{c.family} / {c.name}: {c.outcome} {c.detail}"
        for c in outcomes
        if c.outcome not in ("ok", "input-error", "skipped")
    ]
    assert not bad, "\n".join(bad)
