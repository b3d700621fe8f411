"""A benchmark of procedurally generated worlds nobody hand-designed (see docs/worlds.md).

``make_world(world=i, seed=s)`` (registered as ``world-v0`` and ``world-intended-v0``) draws a
task with random affine dynamics, random features, a random set of reward directions, a random
truth and a person with a random limitation; :func:`benchmark` runs the learners on many of
them and :func:`summarize` compares the learners world by world.
"""

from ._benchmark import (
    BenchmarkConfig,
    WorldBenchmark,
    benchmark,
    load_table,
    plot_benchmark,
    run_seed,
    save_benchmark,
    summarize,
    world_rows,
)
from ._world import (
    FEATURES,
    LIMITATIONS,
    Limitation,
    WorldHuman,
    WorldModel,
    make_world,
    make_world_intended,
    world_sequence,
)

__all__ = [
    "FEATURES",
    "LIMITATIONS",
    "BenchmarkConfig",
    "Limitation",
    "WorldBenchmark",
    "WorldHuman",
    "WorldModel",
    "benchmark",
    "load_table",
    "make_world",
    "make_world_intended",
    "plot_benchmark",
    "run_seed",
    "save_benchmark",
    "summarize",
    "world_rows",
    "world_sequence",
]
