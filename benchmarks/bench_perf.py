"""Performance goals: a Lander cell (the replay before and now), a cell per task, `choiceset
learn`, and the import time of the package and its CLI.

Rows, each with its goal:

* **Lander cell, before vs now**: ``run_repetition`` of one quick-spec cell (10 demos, 11
  betas, Ours/Noise/BIRL/Ideal/Ours-robust) with the replay as it was (Gymnasium's
  ``env.step`` per step, every row flown) and as it is (the lean step and the memo of replays
  in :class:`choiceset.tasks.lander.LanderModel`), alternating, in this process; the rows of
  the two must be equal (checked, printed). Goal: at most 5 s on an idle core.
* **Cell per task**: ``run_repetition`` of one quick-spec cell of each task, with its stages.
* **learn**: wall time of ``python -m choiceset learn FILE`` (a fresh process, imports
  included) on 5 demonstrations of each task model (:data:`LEARN_TASKS`), every learner that
  takes recordings (:data:`LEARN_LEARNERS`), discrete and ``--continuous``, with the CPU
  seconds of the process. Goals: 2 s and 5 s on an idle machine.
* **imports**: ``python -X importtime -c "import choiceset"`` and of the CLI module, the
  cumulative microseconds of the top-level import.
* **ab** (with ``--base REV``): a cell of each of ``--ab-tasks`` (quick-spec size) run in a
  fresh process with the source tree of git revision ``REV`` and with this one, alternating
  (``--repeats`` pairs): wall and CPU seconds (``getrusage`` of the child, less sensitive to
  the load than wall), the stages, and whether the rows of the two are equal.
* **learn-ab** (with ``--base REV``): discrete ``choiceset learn`` of :data:`LEARN_AB` with the
  source of ``REV`` and with this one, alternating, ``--repeats`` pairs: wall and CPU seconds.
* **worlds-ab** (with ``--base REV``): the quick spec's world cells (``--worlds`` of them, both
  people, its learners and betas) with the source of ``REV`` and with this one, each side in
  a fresh process, alternating, ``--repeats`` pairs: the CPU seconds of the cells (imports
  excluded) and the largest difference of the rows' belief in the truth between the two.
* **replays** (with ``--base REV``): a third of the flights of one Lander cell replayed from
  reset with the source of ``REV`` and with this one, each in a fresh process, alternating:
  the CPU seconds of the replays alone.

Never asserts on time. Read the ratios (measured side by side) and the load printed beside
them; absolute numbers are for an idle machine only when the load is near 0.

    python benchmarks/bench_perf.py                 # every row
    python benchmarks/bench_perf.py --quick         # 3 demos per cell, one learner per task
    python benchmarks/bench_perf.py --parts lander imports
    python benchmarks/bench_perf.py --parts learn --tasks lavaworld-v0 --learners ours birl
    python benchmarks/bench_perf.py --parts ab --base main --ab-tasks lander-v0 cartpole-v0
    python benchmarks/bench_perf.py --parts learn-ab --base e069592 --out results/learn_ab.json
    python benchmarks/bench_perf.py --parts worlds-ab --base 08aca26 --repeats 3
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
LEARNERS = ["ours", "noise", "birl", "ideal", "ours-robust"]
BETAS = [round(0.1 * i, 1) for i in range(11)]
GOAL_LANDER_S = 5.0
GOAL_LEARN_S = {"discrete": 2.0, "continuous": 5.0}
CELL_TASKS = (
    "lavaworld-v0",
    "lavaworld-intended-v0",
    "cartpole-v0",
    "cartpole-intended-v0",
    "lander-v0",
    "lander-intended-v0",
    "swarm-v0",
)
#: One task per model (an ``-intended`` variant shares its task's model, so its learning).
LEARN_TASKS = (
    "lavaworld-v0",
    "cartpole-v0",
    "lander-v0",
    "swarm-v0",
    "arm-constraint-v0",
    "arm-precision-v0",
    "arm-coupling-v0",
)
#: Every learner ``learn`` takes from recordings (Ideal needs the simulated person's Xi_H);
#: Ours-robust has no continuous sampler (its robust likelihood), so it runs discrete only.
LEARN_LEARNERS = ("ours", "noise", "birl", "birl-optima", "ours-robust")
DISCRETE_ONLY = ("ours-robust",)


def _load() -> float:
    return os.getloadavg()[0]


@contextlib.contextmanager
def gymnasium_step_replay() -> Iterator[None]:
    """Lander's replay as it was: every row flown from reset with Gymnasium's ``env.step``
    (its checks, reward shaping and per-step random draws), no memo of replays."""
    from choiceset.tasks import lander as L

    saved = L.LanderModel.rollout, L.LanderModel.run_policy

    def step(env: Any, x: np.ndarray, a: int) -> tuple[np.ndarray, bool]:
        obs, _, terminated, truncated, _ = env.step(int(a))
        o = np.asarray(obs, dtype=np.float64)
        crashed = bool(env.game_over or abs(o[0]) >= 1.0)
        rested = not env.lander.awake
        done = bool(terminated or truncated or crashed or rested)
        fuel = x[10] + (1.0 if a == 2 else 0.1 if a in (1, 3) else 0.0)
        return np.concatenate([o, [float(crashed), float(rested and not crashed), fuel]]), done

    def reset(self: Any, seed: int) -> tuple[Any, np.ndarray]:
        env = self.env()
        obs, _ = env.reset(seed=seed)
        return env, np.concatenate([np.asarray(obs, dtype=np.float64), [0.0, 0.0, 0.0]])

    def rollout(self: Any, inputs: Any, context: Any) -> np.ndarray:
        u = np.asarray(inputs, dtype=np.float64)
        seed, acts = self._seed(context), self.actions(u)
        out = np.empty((u.shape[0], self.horizon + 1, self.state_dim))
        for b in range(u.shape[0]):
            env, x = reset(self, seed)
            out[b, 0], done = x, False
            for t in range(self.horizon):
                if not done:
                    x, done = step(env, x, acts[b, t])
                out[b, t + 1] = x
        return out

    def run_policy(self: Any, context: Any, policy: Any) -> tuple[np.ndarray, np.ndarray]:
        env, x = reset(self, self._seed(context))
        states = np.empty((self.horizon + 1, self.state_dim))
        acts = np.zeros(self.horizon, dtype=np.int64)
        states[0], done = x, False
        for t in range(self.horizon):
            if not done:
                acts[t] = int(policy(t, x))
                x, done = step(env, x, acts[t])
            states[t + 1] = x
        return L.LANDER_ACTIONS[acts], states

    L.LanderModel.rollout, L.LanderModel.run_policy = rollout, run_policy  # type: ignore[method-assign]
    try:
        yield
    finally:
        L.LanderModel.rollout, L.LanderModel.run_policy = saved  # type: ignore[method-assign]


def _cell(task: str, n_demos: int, repetition: int = 0) -> tuple[float, dict, list]:
    from choiceset.learners import run_repetition

    t0, c0 = time.perf_counter(), time.process_time()
    res = run_repetition(
        task, learners=LEARNERS, rationalities=BETAS, n_demos=n_demos, repetition=repetition
    )
    timings = {**res.timings, "cpu": time.process_time() - c0}
    return time.perf_counter() - t0, timings, json.loads(json.dumps(res.rows))


def _registered(task: str) -> bool:
    from choiceset.tasks import make

    try:
        make(task)
    except Exception:  # not registered or its extra missing
        return False
    return True


def bench_lander(n_demos: int, repeats: int) -> dict:
    """Alternating before/now cells of both Lander tasks; rows compared."""
    out: dict[str, Any] = {}
    for task in ("lander-v0", "lander-intended-v0"):
        if not _registered(task):
            continue
        before, now, cpu_before, cpu_now, same = [], [], [], [], True
        load = [_load()]
        for _ in range(repeats):
            with gymnasium_step_replay():
                s_old, t_old, rows_old = _cell(task, n_demos)
            s_new, timings, rows_new = _cell(task, n_demos)
            before.append(s_old)
            now.append(s_new)
            cpu_before.append(t_old["cpu"])
            cpu_now.append(timings["cpu"])
            same &= rows_old == rows_new
        load.append(_load())
        out[task] = {
            "before_s": before,
            "now_s": now,
            "ratio": float(np.median(np.array(before) / np.array(now))),
            "cpu_before_s": cpu_before,
            "cpu_now_s": cpu_now,
            "rows_identical": bool(same),
            "stages_s": timings,
            "load_1min": load,
            "n_demos": n_demos,
        }
        print(
            f"{task}: before {before} s ({cpu_before} CPU-s), now {now} s ({cpu_now} CPU-s), "
            f"rows identical {same}",
            flush=True,
        )
    return out


def bench_cells(n_demos: int) -> dict:
    out = {}
    for task in CELL_TASKS:
        if not _registered(task):
            continue
        load = _load()
        wall, timings, _ = _cell(task, n_demos)
        out[task] = {"wall_s": wall, "stages_s": timings, "load_1min": [load, _load()]}
        print(f"cell {task}: {wall:.1f} s {timings}", flush=True)
    return out


#: A cell in a fresh process: prints the stages and a digest of the rows (JSON) on stdout.
_CELL_CHILD = """
import hashlib, json, sys
from choiceset.learners import run_repetition
task, n = sys.argv[1], int(sys.argv[2])
res = run_repetition(task, learners={learners!r}, rationalities={betas!r}, n_demos=n)
rows = json.dumps(json.loads(json.dumps(res.rows)), sort_keys=True).encode()
print(json.dumps({{"timings": res.timings, "rows": hashlib.sha256(rows).hexdigest()}}))
"""


#: Lander's replays of recorded flights in a fresh process: their CPU seconds and steps.
_REPLAY_CHILD = """
import json, pickle, sys, time
import numpy as np
from choiceset.tasks import make
flights = pickle.loads(open(sys.argv[1], "rb").read())
m = make("lander-v0").model
c = time.process_time()
steps = sum(m._fly(seed, np.asarray(a, dtype=np.int64))[1] for seed, a in flights)
print(json.dumps({"cpu_s": time.process_time() - c, "steps": int(steps)}))
"""


def _here_src() -> str:
    import choiceset

    return str(Path(choiceset.__file__).resolve().parents[1])


def _base_src(base: str, folder: str) -> str:
    """The ``src`` folder of git revision ``base``, extracted under ``folder``."""
    root = Path(_here_src()).parent
    archive = subprocess.run(
        ["git", "-C", str(root), "archive", base, "src"], capture_output=True, check=True
    ).stdout
    subprocess.run(["tar", "-x", "-C", folder], input=archive, check=True)
    return str(Path(folder) / "src")


def _alternating_children(base: str, repeats: int, argv: list[str], tmp: str) -> dict:
    """``python argv`` with the source of git revision ``base`` and with this tree, each in a
    fresh process, alternating ``repeats`` times: per side, the JSON each child printed last."""
    srcs = {"base": _base_src(base, tmp), "now": _here_src()}
    runs: dict[str, list[dict]] = {"base": [], "now": []}
    for _ in range(repeats):
        for label, src in srcs.items():
            res = subprocess.run(
                [sys.executable, *argv],
                env={**os.environ, "PYTHONPATH": src},
                capture_output=True,
                text=True,
                check=True,
            )
            runs[label].append(json.loads(res.stdout.strip().splitlines()[-1]))
    return runs


def bench_replays(base: str, n_demos: int, repeats: int, every: int = 3) -> dict:
    """Lander's replays alone: the flights of one ``lander-v0`` cell (every ``every``-th, as
    this tree flies them) replayed from reset with the source of ``base`` and with this tree,
    each in a fresh process, alternating; CPU seconds of the replays only."""
    import pickle

    from choiceset.tasks import lander as L

    if not _registered("lander-v0"):
        return {}
    flights: list[tuple[int, np.ndarray]] = []
    fly = L.LanderModel._fly

    def record(self: Any, seed: int, acts: np.ndarray) -> Any:
        flights.append((seed, np.asarray(acts, dtype=np.int8)))
        return fly(self, seed, acts)

    L.LanderModel._fly = record  # type: ignore[method-assign]
    try:
        _cell("lander-v0", n_demos)
    finally:
        L.LanderModel._fly = fly  # type: ignore[method-assign]
    load = [_load()]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "flights.pkl"
        path.write_bytes(pickle.dumps(flights[::every]))
        runs = _alternating_children(base, repeats, ["-c", _REPLAY_CHILD, str(path)], tmp)
    load.append(_load())
    cpu = {k: [r["cpu_s"] for r in v] for k, v in runs.items()}
    out = {
        "base": base,
        "flights": len(flights[::every]),
        "of_flights": len(flights),
        "steps": runs["now"][0]["steps"],
        "cpu_s": cpu,
        "pair_ratios": [b / n for b, n in zip(cpu["base"], cpu["now"], strict=True)],
        "load_1min": load,
    }
    print(
        f"replays ({out['flights']} of {len(flights)} flights, {out['steps']} steps): {base} "
        f"{cpu['base']} CPU-s, now {cpu['now']} CPU-s, load " + "/".join(f"{v:.1f}" for v in load),
        flush=True,
    )
    return out


def _cell_in_child(task: str, n_demos: int, src: str) -> dict:
    code = _CELL_CHILD.format(learners=LEARNERS, betas=BETAS)
    env = {**os.environ, "PYTHONPATH": src}
    c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    res = subprocess.run(
        [sys.executable, "-c", code, task, str(n_demos)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    wall = time.perf_counter() - t0
    c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (c1.ru_utime - c0.ru_utime) + (c1.ru_stime - c0.ru_stime)
    got = json.loads(res.stdout.strip().splitlines()[-1])
    return {"wall_s": wall, "cpu_s": cpu, **got}


def bench_ab(tasks: list[str], base: str, n_demos: int, repeats: int) -> dict:
    """Cells of ``tasks`` with the source of git revision ``base`` and with this tree, each in
    a fresh process (imports included in wall and CPU), alternating; rows compared."""
    here_src = _here_src()
    out: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        base_src = _base_src(base, tmp)
        for task in tasks:
            if not _registered(task):
                continue
            runs: dict[str, list[dict]] = {"base": [], "now": []}
            load = [_load()]
            for _ in range(repeats):
                runs["base"].append(_cell_in_child(task, n_demos, base_src))
                runs["now"].append(_cell_in_child(task, n_demos, here_src))
            load.append(_load())
            med = {k: {m: float(np.median([r[m] for r in v])) for m in ("wall_s", "cpu_s")}
                   for k, v in runs.items()}  # fmt: skip
            same = len({r["rows"] for v in runs.values() for r in v}) == 1
            out[task] = {
                "base": base,
                "runs": runs,
                "median": med,
                "cpu_ratio": med["base"]["cpu_s"] / med["now"]["cpu_s"],
                "wall_ratio": med["base"]["wall_s"] / med["now"]["wall_s"],
                "rows_identical": same,
                "load_1min": load,
                "n_demos": n_demos,
            }
            print(
                f"ab {task}: {base} {med['base']['cpu_s']:.1f} CPU-s / {med['base']['wall_s']:.1f}"
                f" s, now {med['now']['cpu_s']:.1f} CPU-s / {med['now']['wall_s']:.1f} s, "
                f"CPU x{out[task]['cpu_ratio']:.2f}, rows identical {same}, load "
                + "/".join(f"{v:.1f}" for v in load),
                flush=True,
            )
    return out


_WORLDS_CHILD = """
import json, sys, time
from choiceset.worlds import BenchmarkConfig, world_rows
cfg = BenchmarkConfig.from_dict(json.loads(sys.argv[1]))
t0 = time.process_time()
rows = [r for w in range(int(sys.argv[2])) for r in world_rows(w, cfg)]
cpu = time.process_time() - t0
print(json.dumps({{"cpu_s": cpu, "belief": [float(r["belief_true"]) for r in rows]}}))
"""


def bench_worlds_ab(base: str, n_worlds: int, repeats: int) -> dict:
    """The quick spec's first ``n_worlds`` world cells with the source of git revision
    ``base`` and with this tree, each side in a fresh process, alternating: CPU seconds of the
    cells (imports excluded) and the largest difference of belief in the truth."""
    from choiceset.experiments import load_spec
    from choiceset.experiments.kinds.worlds._worlds import _TASK_OF, expand_world_cells

    spec = load_spec("paper-quick")
    cells = expand_world_cells(spec.section("worlds"), spec, list(_TASK_OF.values()))
    if not cells:
        return {}
    cfg = json.dumps(cells[0]["benchmark"])
    load = [_load()]
    with tempfile.TemporaryDirectory() as tmp:
        argv = ["-c", _WORLDS_CHILD.format(), cfg, str(n_worlds)]
        runs = _alternating_children(base, repeats, argv, tmp)
    load.append(_load())
    cpu = {k: [r["cpu_s"] for r in v] for k, v in runs.items()}
    a = np.asarray(runs["base"][0]["belief"])
    b = np.asarray(runs["now"][0]["belief"])
    out = {
        "base": base,
        "worlds": n_worlds,
        "rows": int(a.size),
        "cpu_s": cpu,
        "pair_ratios": [x / y for x, y in zip(cpu["base"], cpu["now"], strict=True)],
        "max_belief_diff": float(np.max(np.abs(a - b))) if a.size == b.size else None,
        "load_1min": load,
    }
    print(
        f"worlds-ab ({n_worlds} worlds, {a.size} rows): {base} {cpu['base']} CPU-s, now "
        f"{cpu['now']} CPU-s, largest belief difference {out['max_belief_diff']}, load "
        + "/".join(f"{v:.1f}" for v in load),
        flush=True,
    )
    return out


def _demo_file(task: str, n: int, folder: Path) -> Path:
    import choiceset
    from choiceset.tasks import Demonstration, make

    tk = make(task)
    rng = np.random.default_rng(0)
    demos = []
    for c in tk.sample_contexts(n, rng):
        u = tk.human.demonstrate(c, 1.0, rng)
        demos.append(Demonstration(c, u, tk.model.rollout(u[None], c)[0]))
    path = folder / f"{task}.npz"
    choiceset.save_demonstrations(path, demos, task_id=task, overwrite=True)
    return path


def _src_env() -> dict[str, str]:
    import choiceset

    src = str(Path(choiceset.__file__).resolve().parents[1])
    path = os.environ.get("PYTHONPATH")
    return {**os.environ, "PYTHONPATH": src + (os.pathsep + path if path else "")}


def bench_learn(tasks: tuple[str, ...], learners: list[str], n: int = 5) -> dict:
    out: dict[str, Any] = {}
    env = _src_env()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for task in tasks:
            if not _registered(task):
                continue
            path = _demo_file(task, n, folder)
            for mode in ("discrete", "continuous"):
                for lr in learners:
                    if mode == "continuous" and lr in DISCRETE_ONLY:
                        continue
                    cmd = [sys.executable, "-X", "importtime", "-m", "choiceset", "learn"]
                    cmd += [str(path), "-l", lr, "-o", str(folder / f"{task}-{lr}-{mode}")]
                    cmd.append("--overwrite")
                    if mode == "continuous":
                        cmd.append("--continuous")
                    load = _load()
                    c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
                    t0 = time.perf_counter()
                    res = subprocess.run(
                        cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
                    )
                    wall = time.perf_counter() - t0
                    c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
                    cpu = (c1.ru_utime - c0.ru_utime) + (c1.ru_stime - c0.ru_stime)
                    imports = _top_level_import_us(res.stderr) / 1e6
                    goal = GOAL_LEARN_S[mode]
                    out[f"{task}/{lr}/{mode}"] = {
                        "wall_s": wall,
                        "cpu_s": cpu,
                        "imports_s": imports,
                        "goal_s": goal,
                        "status": res.returncode,
                        "load_1min": [load, _load()],
                    }
                    print(
                        f"learn {task} {lr} {mode}: {wall:.2f} s, {cpu:.2f} CPU-s, of it imports "
                        f"{imports:.2f} s (goal <= {goal:g} s idle; rc {res.returncode})",
                        flush=True,
                    )
    return out


#: ``(task, learner)`` pairs of the learn-ab part (discrete): one per kind of cost.
LEARN_AB = (
    ("lavaworld-v0", "ours"),
    ("cartpole-v0", "ours"),
    ("lander-v0", "ours"),
    ("lander-v0", "birl"),
    ("arm-constraint-v0", "ours"),
    ("arm-constraint-v0", "birl"),
)


def _learn_once(path: Path, learner: str, out: Path, env: dict[str, str]) -> tuple[float, float]:
    """Wall and CPU seconds of one discrete ``choiceset learn`` in a fresh process."""
    cmd = [sys.executable, "-m", "choiceset", "learn", str(path), "-l", learner, "-o", str(out)]
    c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([*cmd, "--overwrite"], env=env, stdout=subprocess.DEVNULL, check=True)
    wall = time.perf_counter() - t0
    c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (c1.ru_utime - c0.ru_utime) + (c1.ru_stime - c0.ru_stime)


def bench_learn_ab(base: str, repeats: int, pairs: tuple[tuple[str, str], ...] = LEARN_AB) -> dict:
    """Discrete ``choiceset learn`` (5 demonstrations) with the source of git revision
    ``base`` and with this tree, alternating, ``repeats`` pairs per (task, learner)."""
    out: dict[str, Any] = {"base": base}
    now = _src_env()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        old = {**now, "PYTHONPATH": _base_src(base, tmp)}
        files: dict[str, Path] = {}
        for task, lr in pairs:
            if not _registered(task):
                continue
            path = files.setdefault(task, _demo_file(task, 5, folder))
            row: dict[str, Any] = {"base_s": [], "now_s": [], "base_cpu_s": [], "now_cpu_s": []}
            for _ in range(repeats):
                for side, env in (("base", old), ("now", now)):
                    wall, cpu = _learn_once(path, lr, folder / f"{task}-{lr}-{side}", env)
                    row[f"{side}_s"].append(wall)
                    row[f"{side}_cpu_s"].append(cpu)
            row["ratio"] = float(np.median(row["base_s"]) / np.median(row["now_s"]))
            out[f"{task}/{lr}"] = row
            print(
                f"learn-ab {task} {lr}: {base} "
                + " / ".join(f"{x:.2f}" for x in row["base_s"])
                + " s, now "
                + " / ".join(f"{x:.2f}" for x in row["now_s"])
                + f" s (x{row['ratio']:.2f}; load {_load():.1f})",
                flush=True,
            )
    return out


def _top_level_import_us(stderr: str) -> int:
    """Microseconds of the top-level imports in ``-X importtime`` output (each module's
    cumulative time where it is first imported, counted once)."""
    total = 0
    for line in stderr.splitlines():
        m = re.match(r"import time:\s+\d+ \|\s+(\d+) \| ?(\S)", line)
        if m:  # one space after the bar: imported at the top level, not by another import
            total += int(m.group(1))
    return total


#: Heavy packages whose import the rows name when a statement pulls them in.
WATCH = ("numpy", "scipy.special", "scipy.optimize", "matplotlib", "pandas", "pyarrow",
         "arviz", "typer", "rich", "gymnasium")  # fmt: skip


def _import_us(stmt: str) -> dict:
    """Cumulative microseconds of the top-level import and of the :data:`WATCH` packages it
    pulls in (each counted where it is first imported)."""
    env = _src_env()
    res = subprocess.run(
        [sys.executable, "-X", "importtime", "-c", stmt],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    rows = []
    for line in res.stderr.splitlines():
        m = re.match(r"import time:\s+(\d+) \|\s+(\d+) \|( *)(\S+)", line)
        if m:
            rows.append((int(m.group(2)), len(m.group(3)), m.group(4)))
    total = sum(r[0] for r in rows if r[1] == 1)
    heavy = sorted(((us, name) for us, _, name in rows if name in WATCH), reverse=True)
    return {"total_us": total, "biggest": [[name, us] for us, name in heavy]}


def bench_imports(repeats: int) -> dict:
    out = {}
    for label, stmt in (
        ("import choiceset", "import choiceset"),
        ("import choiceset.cli", "import choiceset.cli"),
    ):
        load = _load()
        runs = [_import_us(stmt) for _ in range(repeats)]
        best = min(runs, key=lambda r: r["total_us"])
        out[label] = {**best, "runs_us": [r["total_us"] for r in runs], "load_1min": load}
        print(f"{label}: {best['total_us'] / 1e3:.0f} ms; {best['biggest'][:5]}", flush=True)
    return out


def _wall_cpu(wall: list[float], cpu: list[float] | None) -> str:
    text = f"{np.median(wall):.1f} s"
    return text + (f" ({np.median(cpu):.1f} CPU-s)" if cpu else "")


def perf_table(out: dict) -> Any:
    """The goal rows of one run (also printed by ``run_all.py``)."""
    from rich.table import Table

    t = Table(title="performance goals (issue: a Lander cell, learn, imports); medians")
    for col in ("row", "before", "now", "ratio", "goal", "identical rows", "load 1-min"):
        t.add_column(col, justify="right")
    for task, r in out.get("lander", {}).items():
        t.add_row(
            f"Lander cell {task} ({r['n_demos']} demos, 11 betas, 5 learners)",
            _wall_cpu(r["before_s"], r.get("cpu_before_s")),
            _wall_cpu(r["now_s"], r.get("cpu_now_s")),
            f"x{r['ratio']:.2f}",
            f"<= {GOAL_LANDER_S:g} s idle",
            "yes" if r["rows_identical"] else "NO",
            "/".join(f"{v:.1f}" for v in r["load_1min"]),
        )
    for task, r in out.get("cells", {}).items():
        st = r["stages_s"]
        split = ", ".join(f"{k} {st[k]:.1f}" for k in ("simulate", "generate", "plan", "infer"))
        t.add_row(f"cell {task}: {split}", "", f"{r['wall_s']:.1f} s", "", "", "", "/".join(
            f"{v:.1f}" for v in r["load_1min"]))  # fmt: skip
    for task, r in out.get("ab", {}).items():
        b, n = r["median"]["base"], r["median"]["now"]
        t.add_row(
            f"cell {task} ({r['n_demos']} demos, fresh process), {r['base']} vs this tree",
            f"{b['wall_s']:.1f} s ({b['cpu_s']:.1f} CPU-s)",
            f"{n['wall_s']:.1f} s ({n['cpu_s']:.1f} CPU-s)",
            f"x{r['cpu_ratio']:.2f} CPU",
            "",
            "yes" if r["rows_identical"] else "NO",
            "/".join(f"{v:.1f}" for v in r["load_1min"]),
        )
    if out.get("replays"):
        r = out["replays"]
        t.add_row(
            f"Lander replays alone ({r['flights']} of a cell's {r['of_flights']} flights, "
            f"{r['steps']} steps, fresh process), {r['base']} vs this tree",
            f"{np.median(r['cpu_s']['base']):.1f} CPU-s",
            f"{np.median(r['cpu_s']['now']):.1f} CPU-s",
            f"x{np.median(r['pair_ratios']):.2f} CPU",
            "",
            "",
            "/".join(f"{v:.1f}" for v in r["load_1min"]),
        )
    if out.get("worlds_ab"):
        r = out["worlds_ab"]
        t.add_row(
            f"world cells of the quick spec ({r['worlds']} worlds, {r['rows']} rows, fresh "
            f"process), {r['base']} vs this tree",
            f"{np.median(r['cpu_s']['base']):.1f} CPU-s",
            f"{np.median(r['cpu_s']['now']):.1f} CPU-s",
            f"x{np.median(r['pair_ratios']):.2f} CPU",
            "",
            f"belief within {r['max_belief_diff']:.1g}",
            "/".join(f"{v:.1f}" for v in r["load_1min"]),
        )
    for key, r in out.get("learn", {}).items():
        mode = key.rsplit("/", 1)[1]
        t.add_row(
            f"choiceset learn {key} (5 demos, fresh process)",
            "",
            f"{r['wall_s']:.2f} s"
            + (f" ({r['cpu_s']:.2f} CPU-s" if "cpu_s" in r else "")
            + (f", imports {r['imports_s']:.2f} s" if "imports_s" in r else "")
            + (")" if "cpu_s" in r else "")
            + ("" if r["status"] == 0 else f" (rc {r['status']})"),
            "",
            f"<= {GOAL_LEARN_S[mode]:g} s idle",
            "",
            "/".join(f"{v:.1f}" for v in r["load_1min"]),
        )
    for label, r in out.get("imports", {}).items():
        t.add_row(
            f"python -X importtime: {label}; of it: "
            + (", ".join(f"{n} {us / 1e3:.0f} ms" for n, us in r["biggest"]) or "none"),
            "",
            f"{r['total_us'] / 1e3:.0f} ms",
            "",
            "",
            "",
            f"{r['load_1min']:.1f}",
        )
    return t


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="3 demos per cell, one learner")
    ap.add_argument("--repeats", type=int, default=None, help="before/now pairs per Lander task")
    ap.add_argument(
        "--parts", nargs="+", default=["lander", "cells", "learn", "imports"],
        choices=["lander", "cells", "learn", "imports", "ab", "replays", "learn-ab", "worlds-ab"],
    )  # fmt: skip
    ap.add_argument("--learners", nargs="+", default=None, help="learn: these learners only")
    ap.add_argument("--tasks", nargs="+", default=None, help="learn: these tasks only")
    ap.add_argument("--base", default="main", help="git revision the ab part compares with")
    ap.add_argument("--ab-tasks", nargs="+", default=["lander-v0", "cartpole-v0"])
    ap.add_argument("--worlds", type=int, default=20, help="worlds-ab: this many world cells")
    ap.add_argument("--out", default=str(HERE / "results" / "perf.json"))
    args = ap.parse_args(argv)
    n_demos = 3 if args.quick else 10
    repeats = args.repeats or (1 if args.quick else 2)
    out: dict[str, Any] = {"load_1min_start": _load(), "quick": args.quick}
    if "lander" in args.parts:
        out["lander"] = bench_lander(n_demos, repeats)
    if "cells" in args.parts:
        out["cells"] = bench_cells(n_demos)
    if "learn" in args.parts:
        names = args.learners or (["ours"] if args.quick else list(LEARN_LEARNERS))
        out["learn"] = bench_learn(tuple(args.tasks or LEARN_TASKS), names)
    if "imports" in args.parts:
        out["imports"] = bench_imports(3)
    if "ab" in args.parts:
        out["ab"] = bench_ab(args.ab_tasks, args.base, n_demos, repeats)
    if "replays" in args.parts:
        out["replays"] = bench_replays(args.base, n_demos, repeats)
    if "learn-ab" in args.parts:
        out["learn_ab"] = bench_learn_ab(args.base, repeats)
    if "worlds-ab" in args.parts:
        out["worlds_ab"] = bench_worlds_ab(args.base, args.worlds, repeats)
    out["load_1min_end"] = _load()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1))
    from rich.console import Console

    Console(width=200).print(perf_table(out))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
