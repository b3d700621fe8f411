"""The engine's results do not change when its code is reorganised: the reduced quick spec of
``tests/_golden.py`` gives the saved cell keys, config, results, claims and report tables."""

from __future__ import annotations

import json

from tests._golden import GOLDEN, snapshot


def test_quick_spec_results_are_identical_to_the_golden_file(tmp_path):
    want = json.loads(GOLDEN.read_text(encoding="utf-8"))
    got = json.loads(json.dumps(snapshot(tmp_path), sort_keys=True))
    assert sorted(got) == sorted(want)
    for key in sorted(want):
        if key == "report_tables":
            assert sorted(got[key]) == sorted(want[key])
            for name in sorted(want[key]):
                assert got[key][name] == want[key][name], f"report table {name} differs"
        else:
            assert got[key] == want[key], f"{key} differs from the golden file"
