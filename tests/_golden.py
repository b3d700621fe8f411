"""The golden run of the experiment engine: the shipped quick spec at a small size.

``snapshot(folder)`` runs a reduced copy of ``paper-quick`` (Lavaworld with both people, 2
repetitions, 3 betas, 4 demonstrations; one study entry with 2 participants and a tiny sampler
budget; the theory checks at 5 worlds), builds the report and returns what must not change
when the engine's code is reorganised: the cell keys, the spec's fingerprint and resolved
config, the results table (timing columns dropped), the claims, and the report's tables.

``python tests/_golden.py`` rewrites ``tests/golden/quick_small.json`` (only when a change of
the results is intended, and then with a reason in the commit message).
"""

from __future__ import annotations

import io
import json
import sys
from pathlib import Path
from typing import Any

GOLDEN = Path(__file__).with_name("golden") / "quick_small.json"

#: Columns that hold wall-clock seconds (they differ from run to run).
TIMING_COLUMNS = ("sampler_s", "generate_s")


def spec_text(out: Path) -> str:
    return f"""
learners = ["ours", "noise", "birl", "ideal", "ours-robust"]
rationalities = [0.0, 0.5, 1.0]
n_demos = 4

[experiment]
name = "golden"
seed = 0
repetitions = 2
output = "{out}"

[[tasks]]
id = "lavaworld-v0"

[[tasks]]
id = "lavaworld-intended-v0"

[[studies]]
id = "lavaworld-intended-v0"
participants = 2
demos = [2, 3]
rationality = 1.0
learners = ["ours", "noise", "birl"]
samplers = ["auto"]

[sampler_options.auto]
num_samples = 60
num_chains = 4
warmup = 40

[generators]

[learner_config]

[theory]
enabled = true
num_worlds = 5
seed = 0
"""


def _csv(df: Any) -> str:
    buf = io.StringIO()
    df.to_csv(buf, index=False, lineterminator="\n")
    return buf.getvalue()


def snapshot(folder: Path) -> dict[str, Any]:
    """Run the golden spec into ``folder`` and return its comparable outcome."""
    from choiceset.experiments import (
        build_report,
        cell_key,
        compute_claims,
        expand_cells,
        fingerprint,
        loads_spec,
        run_experiment,
        run_theory,
    )

    spec = loads_spec(spec_text(folder / "results"), source="golden.toml")
    keys = [cell_key(c) for c in expand_cells(spec)]
    config = spec.to_dict()
    result = run_experiment(spec, jobs=1, progress=False)
    run_theory(spec, result.folder)
    build_report(result.folder, folder / "report")
    table = result.table.drop(columns=[c for c in TIMING_COLUMNS if c in result.table.columns])
    tables = {}
    for name in ("summary.csv", "claims.csv", "study.csv", "theory.csv"):
        path = folder / "report" / "tables" / name
        if path.is_file():
            import pandas as pd

            df = pd.read_csv(path, dtype=str, keep_default_na=False)
            tables[name] = _csv(df.drop(columns=[c for c in TIMING_COLUMNS if c in df.columns]))
    return {
        "simulation_cell_keys": keys,
        "all_cell_keys": sorted(result.manifest["timings"]["per_cell"]),
        "fingerprint": fingerprint(spec.to_dict()),
        "config": {**config, "experiment": {**config["experiment"], "output": "<out>"}},
        "results_columns": list(table.columns),
        "results": _csv(table),
        "claims": _csv(compute_claims(result.table)),
        "report_tables": tables,
    }


if __name__ == "__main__":  # pragma: no cover - writes the fixture
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        data = snapshot(Path(tmp))
    GOLDEN.parent.mkdir(exist_ok=True)
    GOLDEN.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    print(f"wrote {GOLDEN}", file=sys.stderr)
