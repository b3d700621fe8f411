"""Test plugin for the experiment engine: a synthetic task and synthetic cell kinds.

Imported by specs through ``[experiment] plugins = ["<path>/_experiments_plugin.py"]`` (so
that subprocesses, spawned workers and Ray workers all know the kinds). The synthetic cell is
a pure function of the cell: rows come from a Generator seeded by (seed, repetition, task).
``$CHOICESET_TEST_SLEEP`` (seconds per cell) makes it slow without changing its output.
"""

from __future__ import annotations

import os
import time
import zlib

import numpy as np

from choiceset.experiments import register_cell_kind
from choiceset.tasks import register, registered

BELIEF = {"ours": 0.6, "noise": 0.4, "birl": 0.3, "birl-optima": 0.35, "ideal": 0.7}
ENTROPY = {"ours": 1.2, "noise": 1.3, "birl": 0.5, "birl-optima": 0.6, "ideal": 0.9}


def synthetic_cell(cell: dict) -> tuple[list[dict], dict[str, float]]:
    t0 = time.perf_counter()
    seed = [cell["seed"], cell["repetition"], zlib.crc32(cell["task"].encode())]
    rng = np.random.default_rng(seed)
    betas = np.asarray(cell["rationalities"], dtype=np.float64)
    rows = []
    for m in cell["learners"]:
        noise = 0.05 * rng.standard_normal((2, betas.size))
        belief = BELIEF[m] * betas / (1.0 + betas) + noise[0]
        entropy = ENTROPY[m] + noise[1]
        for b, bel, ent in zip(betas, belief, entropy, strict=True):
            rows.append(
                {
                    "task": cell["task"],
                    "method": m,
                    "rationality": float(b),
                    "repetition": cell["repetition"],
                    "seed": cell["seed"],
                    "belief_true": float(bel),
                    "entropy": float(ent),
                    "n_demos": cell["n_demos"],
                }
            )
    time.sleep(float(os.environ.get("CHOICESET_TEST_SLEEP", "0")))
    dt = time.perf_counter() - t0
    return rows, {"generate": dt / 4, "plan": dt / 4, "infer": dt / 4, "simulate": dt / 4}


register_cell_kind("synthetic", synthetic_cell)
if "synthetic-v0" not in registered():
    register("synthetic-v0", "tests._experiments_plugin:none", description="test only")
    register(
        "synthetic-extra-v0",
        "tests._experiments_plugin:none",
        extra="nonexistent",
        requires=("choiceset_test_module_that_does_not_exist",),
        description="test only: its extra is never installed",
    )
