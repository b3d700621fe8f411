"""``choiceset learn DEMOS.npz``: learn from recorded demonstrations of a registered task.

Rebuilds the robot's model from the file's ``task_id`` and ``task_params`` (or, with
``--task``, from a task file or ``module:factory``, which also reads trajectory files and
CSV/Parquet tables of recordings), builds each chosen learner's choice sets from the
demonstrations (``--learner ours,noise,birl``: several, side by side), and prints and plots
the posterior:

* discrete (default): the belief over the task's reward hypotheses (Eq. 4), a table of
  hypotheses with probabilities and ``posterior.png|svg`` (a bar plot);
* continuous (``--continuous``): theta on the unit sphere by MCMC (``--sampler auto|mh``), a
  table of posterior mean, sd, R-hat and bulk ESS per feature, ``posterior.png|svg``
  (marginals on the diagonal, pair plots below it) and ``posterior.nc``, the draws as an
  ArviZ ``InferenceData`` (netCDF-4 through h5netcdf; ``arviz.from_netcdf`` reads it back).

Both write ``summary.json``. A bad file, task or learner name prints one line and exits 2.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import typer

from .._errors import ConfigError, ShapeError

#: ``--target-ess`` of ``--sampler auto`` when not given: its many chains pass it within the
#: first check (50 draws per chain) on the shipped tasks, a 20th of the default draws; the
#: Monte Carlo error of a posterior mean is then about sd / sqrt(4000) = 1.6 % of its sd.
DEFAULT_TARGET_ESS = 4000.0


def _task(task_id: str, params: dict[str, Any]) -> Any:
    from .._errors import ChoiceSetError
    from ..tasks import make, registered

    # the experiment engine (about 0.2-0.3 CPU-s to import) only for what a registered id
    # with no params does not need: resolving a short name, checking params
    if task_id in registered():
        tid = task_id
    else:
        from ..experiments._spec import resolve_task_id

        tid = resolve_task_id(task_id)
    if params:
        from ..experiments._checks import check_int_bounds

        # the documented upper bounds of a spec's task params (docs/experiments.md) apply to
        # the params stored in a demonstration file too: a file cannot ask for a 1e8-step
        # horizon
        check_int_bounds("the demonstration file", "task_params", params, "tasks.params")
    try:
        return make(tid, **params)
    except TypeError as exc:  # an unknown keyword argument of the factory
        raise ConfigError(f"task {tid!r}: bad task_params in the file ({exc})") from None
    except ChoiceSetError:
        raise
    except (ValueError, OverflowError) as exc:
        raise ConfigError(f"task {tid!r}: bad task_params in the file ({exc})") from None


def _check_fit(path: str, demos: list[Any], model: Any) -> None:
    want_u = (int(model.horizon), int(model.input_dim))
    for i, d in enumerate(demos):
        if d.inputs.shape != want_u:
            raise ShapeError(
                f"{path}: demonstration {i} has inputs of shape {d.inputs.shape}; the task "
                f"expects {want_u} (horizon, input_dim)"
            )
        if d.states.shape[1] != int(model.state_dim):
            raise ShapeError(
                f"{path}: demonstration {i} has states of width {d.states.shape[1]}; the task's"
                f" state_dim is {model.state_dim}"
            )
        if d.context.shape != (int(model.context_dim),):
            raise ShapeError(
                f"{path}: demonstration {i} has a context of shape {d.context.shape}; the task "
                f"expects ({model.context_dim},)"
            )


def _flush(lines: list[str]) -> None:
    for line in lines:
        typer.echo(line)
    lines.clear()


def _table(header: tuple[str, ...], rows: Sequence[tuple[str, ...]]) -> None:
    from ._registry import _print_table

    _print_table(header, rows)


def _save(fig: Any, out: Path) -> list[str]:
    """The figure as PNG and SVG, its layout computed once (for the PNG, then kept)."""
    paths = [out / "posterior.png", out / "posterior.svg"]
    fig.savefig(paths[0], dpi=130)
    fig.set_layout_engine("none")  # the constrained layout of the first save, kept
    from .._figures import save_svg

    save_svg(fig, paths[1])
    return [p.name for p in paths]


def _discrete_plot(names: tuple[str, ...], hyps: np.ndarray, probs: np.ndarray, out: Path) -> Any:
    """``posterior.png|svg``: a bar per hypothesis (``choiceset._barplot``, no matplotlib)."""
    from .._barplot import write_bar_chart

    xlabel = "hypothesis (weights on " + ", ".join(names) + ")"
    paths = write_bar_chart(probs, xlabel, "posterior probability", out / "posterior")
    return [p.name for p in paths]


def _pair_plot(names: tuple[str, ...], flat: np.ndarray, out: Path) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    k = flat.shape[1]
    size = 1.9 * k + 0.6
    fig = Figure(figsize=(size, size), layout="constrained")
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(k, k)
    for i in range(k):
        for j in range(i + 1):  # the lower triangle only (no axes made to be hidden)
            ax = fig.add_subplot(grid[i, j])
            if i == j:
                counts, edges = np.histogram(flat[:, i], bins=40, range=(-1, 1))
                ax.stairs(counts, edges, fill=True, color="#d95f02", alpha=0.8)
                ax.set_yticks([])
            else:  # one image per panel: a QuadMesh (hist2d) costs seconds to save as SVG
                counts2, _, _ = np.histogram2d(
                    flat[:, j], flat[:, i], bins=40, range=[[-1, 1], [-1, 1]]
                )
                ax.imshow(counts2.T, origin="lower", extent=(-1, 1, -1, 1), aspect="auto",
                          cmap="Oranges", interpolation="nearest")  # fmt: skip
            # every panel spans [-1, 1]: fixed ticks, labelled on the outer panels only
            ax.set_xticks(_PAIR_TICKS)
            if i != j:
                ax.set_yticks(_PAIR_TICKS)
            if i == k - 1:
                ax.set_xlabel(names[j], fontsize=8)
            if j == 0 and i > 0:
                ax.set_ylabel(names[i], fontsize=8)
            ax.tick_params(labelsize=7, labelbottom=i == k - 1, labelleft=j == 0 and i > 0)
    return _save(fig, out)


_PAIR_TICKS = (-0.5, 0.0, 0.5)


def _write_json(path: Path, data: dict[str, Any]) -> None:
    """``path`` written atomically (a temporary file in the same folder, fsync, rename)."""
    import os

    tmp = path.with_name(f".tmp-{path.name}-{os.getpid()}")
    try:
        with open(tmp, "wb") as fh:
            fh.write(json.dumps(data, indent=2).encode("utf-8"))
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise ConfigError(f"{path}: cannot write ({exc.strerror or exc})") from None


_DEMOS = typer.Argument(
    ...,
    metavar="DEMOS...",
    help="A demonstration file; with --task also trajectory files, CSV/Parquet tables of "
    "recordings or folders of them.",
)


def learn(
    demos: list[str] = _DEMOS,
    learner: str = typer.Option(
        "ours", "--learner", "-l", help="Learner name (see learners); several comma-separated."
    ),
    task_spec: str | None = typer.Option(
        None,
        "--task",
        "-t",
        help="Your task: a task file (.toml) or module:factory (also path/file.py:factory).",
    ),
    continuous: bool = typer.Option(
        False, "--continuous", help="Continuous theta on the unit sphere (MCMC)."
    ),
    sampler: str = typer.Option("auto", "--sampler", help="auto (default) or mh (the paper's)."),
    rationality: float | None = typer.Option(
        None,
        "--rationality",
        "-b",
        help="beta of Eq. 3 (default: the beta the recordings carry, else 1).",
    ),
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of counterfactuals and sampler."),
    num_samples: int = typer.Option(
        1000, "--num-samples", min=1, max=1_000_000, help="Continuous: most draws per chain."
    ),
    target_ess: float | None = typer.Option(
        None,
        "--target-ess",
        min=0.0,
        help=f"Continuous: stop once min bulk ESS >= this and max R-hat <= 1.01 (default "
        f"{DEFAULT_TARGET_ESS:g} with --sampler auto; 0: all --num-samples draws).",
    ),
    out: str | None = typer.Option(
        None,
        "--out",
        "-o",
        help="Output folder (default: ./<file>-<learner>-<discrete|continuous>, numbered -2, "
        "-3, ... when a result is already there; several learners: one sub-folder each).",
    ),
    overwrite: bool = typer.Option(
        False, "--overwrite", help="Replace the result already in --out."
    ),
    jobs: int | None = typer.Option(
        None,
        "--jobs",
        "-j",
        min=1,
        max=1024,
        help="Processes that build the demonstrations' counterfactuals side by side (default: "
        "every core; the same numbers for any value).",
    ),
) -> None:
    """Learn from recorded demonstrations; print the posterior and write plots and a summary."""
    from .._parallel import demo_jobs
    from .._validation import check_rationality
    from ..learners import SAMPLERS, get_learner

    if sampler not in SAMPLERS:
        raise ConfigError(f"--sampler: unknown sampler {sampler!r}; known: {', '.join(SAMPLERS)}")
    names_l = [n.strip() for n in learner.split(",") if n.strip()]
    if not names_l:
        raise ConfigError("--learner: give at least one learner name")
    if len(set(names_l)) != len(names_l):
        raise ConfigError(f"--learner: {learner!r} names a learner twice")
    for name in names_l:
        lr = get_learner(name)
        if continuous:
            from ..learners._continuous import continuous_learner

            continuous_learner(name)
        if lr.needs_human:
            raise ConfigError(
                f"learner {name!r} needs the simulated person's true choice set, which recorded "
                "demonstrations do not have; choose another learner"
            )
    if rationality is not None:
        check_rationality(rationality)
    loaded = _load(demos, task_spec)
    if rationality is None:  # the beta the recordings carry, else 1
        rationality = 1.0 if loaded.rationality is None else loaded.rationality
    beta = check_rationality(rationality)
    model = loaded.model
    dlist = loaded.demos
    _check_fit(loaded.label, dlist, model)
    names = tuple(str(n) for n in model.feature_names)
    folders = {}  # all checked before anything is printed or learned
    for name in names_l:
        sub = str(Path(out) / name) if out and len(names_l) > 1 else out
        folders[name] = output_folder(loaded.stem, name, continuous, sub, overwrite)
    # printed once the first learner has its posterior: an input that fails the learning
    # leaves only the error line
    pending = [
        f"{loaded.task_id}: {len(dlist)} demonstration(s), learner {', '.join(names_l)}, "
        f"beta = {beta:g}, seed {seed}"
    ]
    results: dict[str, np.ndarray] = {}
    for name in names_l:
        folder = folders[name]
        if len(names_l) > 1:
            pending.append(f"-- {name}")
        summary: dict[str, Any] = {
            "file": loaded.label,
            "inputs": loaded.paths,
            "task_id": loaded.task_id,
            "task_params": loaded.task_params,
            "learner": name,
            "rationality": beta,
            "seed": seed,
            "n_demos": len(dlist),
            "feature_names": list(names),
        }
        with demo_jobs(jobs):  # each demonstration's alternatives in its own process
            results[name] = _learn_one(
                name,
                dlist,
                model,
                beta,
                seed,
                continuous,
                sampler,
                {"num_samples": num_samples, **_target(sampler, target_ess)},
                target_ess is None,
                folder,
                summary,
                pending,
            )
    if len(names_l) > 1:
        _compare(names_l, names, model, results, continuous)


def _target(sampler: str, target_ess: float | None) -> dict[str, float]:
    """The ``target_ess`` sampler option of ``--target-ess`` (none for 0, and by default for
    the paper's single-chain ``mh``, which then draws ``--num-samples`` as it always did)."""
    if target_ess is None:
        target_ess = DEFAULT_TARGET_ESS if sampler == "auto" else 0.0
    return {"target_ess": float(target_ess)} if target_ess > 0 else {}


#: The sampler's warning that a target ESS was not reached within ``--num-samples``: not shown
#: for the default target (a stopping rule; the convergence verdict still checks R-hat and ESS).
_TARGET_NOT_REACHED = r"sample_posterior \([^)]*\): target not reached"


def _quiet(warning: str) -> bool:
    return warning.startswith("target not reached")


@dataclass(frozen=True)
class _Loaded:
    """What ``learn`` learns from: the model, the demonstrations and where they came from."""

    model: Any
    demos: list[Any]
    task_id: str
    task_params: dict[str, Any]
    paths: list[str]
    rationality: float | None

    @property
    def label(self) -> str:
        return self.paths[0] if len(self.paths) == 1 else f"{len(self.paths)} files"

    @property
    def stem(self) -> str:
        """What the default output folder is named after: the file, or the task."""
        return self.paths[0] if len(self.paths) == 1 else self.task_id


def _load(paths: list[str], task_spec: str | None) -> _Loaded:
    from .._demofile import load_demonstrations

    if task_spec is None:
        if len(paths) != 1:
            raise ConfigError(
                f"{len(paths)} files given: several files (trajectories, tables, folders) need "
                "--task, a task file or module:factory"
            )
        f = load_demonstrations(paths[0])
        if ":" in f.task_id or f.task_id.endswith(".toml"):  # a learning task's reference
            from ..trajectories import load_task

            lt = load_task(f.task_id)
            return _Loaded(lt.model, list(f.demos), lt.id, dict(f.task_params), paths, None)
        task = _task(f.task_id, dict(f.task_params))
        return _Loaded(task.model, list(f.demos), task.id, dict(f.task_params), paths, None)
    from ..trajectories import load_task

    task = load_task(task_spec)
    files = _expand(paths)
    demos, betas = _read_for_task(files, task)
    if len(set(betas)) > 1:
        raise ConfigError("the recordings carry different rationalities (beta); pass --rationality")
    beta = betas[0] if betas else None
    return _Loaded(task.model, demos, task.id, dict(task.params), [str(f) for f in files], beta)


_TABLES = (".csv", ".parquet", ".pq")


def _expand(paths: list[str]) -> list[Path]:
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted(
                f for f in p.iterdir() if f.is_file() and f.suffix.lower() in (".npz", *_TABLES)
            )
            if not found:
                raise ConfigError(f"{p}: the folder holds no .npz, .csv or .parquet files")
            out.extend(found)
        else:
            out.append(p)
    return out


def _read_for_task(files: list[Path], task: Any) -> tuple[list[Any], list[float | None]]:
    from .._demofile import load_demonstrations
    from ..trajectories import is_trajectory_file, load_trajectories, read_table

    demos: list[Any] = []
    betas: list[float | None] = []
    for f in files:
        if f.suffix.lower() in _TABLES:
            trajs = read_table(f, **dict(task.table))
        elif is_trajectory_file(f):
            trajs = load_trajectories(f)
        else:
            d = list(load_demonstrations(f).demos)
            demos.extend(d)
            betas.extend([None] * len(d))
            continue
        demos.extend(task.demonstrations(trajs))
        betas.extend(t.rationality for t in trajs)
    known = [b for b in betas if b is not None]
    if known and len(known) != len(betas):
        raise ConfigError("some recordings carry a rationality (beta) and some do not")
    return demos, betas


def _learn_one(
    learner: str,
    dlist: list[Any],
    model: Any,
    beta: float,
    seed: int,
    continuous: bool,
    sampler: str,
    budget: dict[str, Any],
    default_target: bool,
    folder: Path,
    summary: dict[str, Any],
    pending: list[str],
) -> np.ndarray:
    """One learner: print its posterior, write its figures and ``summary.json``; returns the
    probabilities (discrete) or the unit posterior mean (continuous). The ``pending`` lines
    are printed (and cleared) once the posterior is computed."""
    names = tuple(summary["feature_names"])
    if not continuous:
        from ..learners import learn as learn_discrete

        res = learn_discrete(learner, dlist, model, beta, np.random.default_rng(seed))
        probs = np.asarray(res.posterior.probs, dtype=np.float64)
        _flush(pending)
        hyps = np.asarray(model.hypotheses, dtype=np.float64)
        rows = [
            (
                str(i) + (" *" if i == res.posterior.map_index else ""),
                "[" + ", ".join(f"{w:g}" for w in hyps[i]) + "]",
                f"{probs[i]:.4f}",
            )
            for i in range(len(probs))
        ]
        _table(("hypothesis", "weights (" + ", ".join(names) + ")", "probability"), rows)
        typer.echo(f"entropy {res.posterior.entropy:.4f} nats; * = MAP")
        files = _discrete_plot(names, hyps, probs, folder)
        summary.update(
            mode="discrete",
            hypotheses=hyps.tolist(),
            probabilities=probs.tolist(),
            map_index=int(res.posterior.map_index),
            entropy=float(res.posterior.entropy),
            choice_set_size=float(res.info.mean_size),
            files=[*files, "summary.json"],
        )
        result = probs
    else:
        import warnings

        from ..learners import learn_continuous

        with warnings.catch_warnings():
            if default_target:  # a stopping rule only: R-hat and ESS are checked as always
                warnings.filterwarnings("ignore", message=_TARGET_NOT_REACHED, append=False)
            res_c = learn_continuous(
                learner,
                dlist,
                model,
                beta,
                np.random.default_rng(seed),
                sampler=sampler,
                sampler_options=budget,
            )
        ps = res_c.samples
        shown = [w for w in ps.warnings if not (default_target and _quiet(w))]
        _flush(pending)
        crows = [
            (n, f"{ps.mean[i]:.4f}", f"{ps.sd[i]:.4f}", f"{ps.rhat[i]:.4f}", f"{ps.ess[i]:.0f}")
            for i, n in enumerate(names)
        ]
        _table(("feature", "mean", "sd", "R-hat", "ESS"), crows)
        hat = res_c.mean_direction
        typer.echo(sampler_line(sampler, ps))
        converged, verdict = convergence_line(ps)
        typer.echo(verdict)
        typer.echo("theta_hat (unit posterior mean) = [" + ", ".join(f"{v:.4f}" for v in hat) + "]")
        for w in shown:
            typer.echo(f"warning: {w}")
        files = _pair_plot(names, ps.flat, folder)
        files.append(_export_netcdf(ps, names, folder))
        summary.update(
            mode="continuous",
            sampler=sampler,
            sampler_method=ps.method,
            num_chains=ps.num_chains,
            num_draws=ps.num_draws,
            target_ess=budget.get("target_ess"),
            stopped_by=ps.stopped_by,
            seconds=ps.seconds,
            mean=ps.mean.tolist(),
            theta_hat=hat.tolist(),
            sd=ps.sd.tolist(),
            rhat=ps.rhat.tolist(),
            ess=ps.ess.tolist(),
            warnings=shown,
            converged=converged,
            max_rhat=float(np.max(ps.rhat)),
            min_ess=float(np.min(ps.ess)),
            grid=None if ps.grid is None else dict(ps.grid._asdict()),
            choice_set_size=float(res_c.info.mean_size),
            files=[*files, "summary.json"],
        )
        result = np.asarray(hat, dtype=np.float64)
    _write_json(folder / "summary.json", summary)
    typer.echo(f"wrote {', '.join(summary['files'])} to {folder}")
    return result


def _compare(
    learners: list[str],
    names: tuple[str, ...],
    model: Any,
    results: dict[str, np.ndarray],
    continuous: bool,
) -> None:
    """The learners side by side: probability per hypothesis, or theta_hat per feature."""
    typer.echo("-- all learners")
    if continuous:
        rows = [(n, *(f"{results[lr][i]:.4f}" for lr in learners)) for i, n in enumerate(names)]
        _table(("feature (theta_hat)", *learners), rows)
        return
    hyps = np.asarray(model.hypotheses, dtype=np.float64)
    rows = [
        (
            str(i),
            "[" + ", ".join(f"{w:g}" for w in hyps[i]) + "]",
            *(f"{results[lr][i]:.4f}" for lr in learners),
        )
        for i in range(hyps.shape[0])
    ]
    _table(("hypothesis", "weights (" + ", ".join(names) + ")", *learners), rows)


#: Convergence thresholds reported by ``learn`` (the library's own checks, ``docs/continuous.md``).
RHAT_MAX, ESS_MIN = 1.01, 100.0


def output_folder(
    demos: str, learner: str, continuous: bool, out: str | None, overwrite: bool
) -> Path:
    """The folder of this run: never one that already holds a result, unless ``overwrite``.

    Without ``--out`` the folder is ``./<file stem>-<learner>-<discrete|continuous>``, or the
    first free ``...-2``, ``...-3``; an ``--out`` that already holds a ``summary.json`` is
    refused without ``--overwrite``.
    """
    if out:
        folder = Path(out)
        if (folder / "summary.json").exists() and not overwrite:
            raise ConfigError(
                f"--out {out}: a result is already there (summary.json); choose another folder "
                "or pass --overwrite"
            )
    else:
        mode = "continuous" if continuous else "discrete"
        base = Path.cwd() / f"{Path(demos).stem}-{learner}-{mode}"
        folder, n = base, 1
        while (folder / "summary.json").exists() and not overwrite:
            n += 1
            folder = base.with_name(f"{base.name}-{n}")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"cannot create the output folder {str(folder)!r} ({exc})") from None
    return folder


def sampler_line(asked: str, ps: Any) -> str:
    """What ran, in words: the resolved method, its chains and draws, its cost."""
    total = ps.num_chains * ps.num_draws
    head = f"sampler {asked}" + (f" -> {ps.method}" if ps.method != asked else "")
    if ps.grid is not None:
        g = ps.grid
        how = (
            f"branch-and-bound proposal ({g.cells} cells, depth {g.depth}, estimated acceptance "
            f"{g.efficiency:.2f}) with independence MH: {ps.num_chains} parallel chains x "
            f"{ps.num_draws} draws = {total} draws, acceptance {ps.acceptance:.2f}"
        )
    else:
        how = (
            f"{ps.num_chains} chain(s) x {ps.num_draws} draws = {total} draws, acceptance "
            f"{ps.acceptance:.2f}"
        )
    return f"{head}: {how}; {ps.seconds:.2f} s"


def convergence_line(ps: Any) -> tuple[bool, str]:
    """``(converged, line)``: max R-hat <= 1.01 and min bulk ESS >= 100, or what failed."""
    rhat, ess = float(np.max(ps.rhat)), float(np.min(ps.ess))
    ok = rhat <= RHAT_MAX and ess >= ESS_MIN
    if ok:
        return True, f"converged: max R-hat {rhat:.3f} <= {RHAT_MAX}, min ESS {ess:.0f} >= 100"
    return False, (
        f"NOT converged: max R-hat {rhat:.3f} (needs <= {RHAT_MAX}), min ESS {ess:.0f} (needs >= "
        "100); the posterior summary is unreliable: raise --num-samples or use --sampler auto"
    )


def _export_netcdf(ps: Any, names: tuple[str, ...], folder: Path) -> str:
    """The draws as an ArviZ ``InferenceData`` (group ``posterior``, variable ``theta`` with
    dims ``chain, draw, feature``) in ``posterior.nc``, written atomically.

    Written with h5netcdf itself, in the layout ``arviz.InferenceData.to_netcdf`` writes (the
    group's ``created_at`` and ``arviz_version`` attributes, the coordinates ``chain``, ``draw``,
    ``feature``): importing ArviZ costs about 4 CPU-s, more than the rest of ``learn``."""
    import datetime
    import os
    from importlib.metadata import PackageNotFoundError, version

    try:
        import h5netcdf  # type: ignore[import-untyped]
        import h5py  # type: ignore[import-untyped]
    except ImportError as exc:
        raise ConfigError(f"cannot write posterior.nc ({exc}); install h5netcdf") from None
    try:
        arviz_version = version("arviz")
    except PackageNotFoundError:
        arviz_version = "unknown"
    theta = np.asarray(ps.samples, dtype=np.float64)
    n_chain, n_draw, k = theta.shape
    target = folder / "posterior.nc"
    tmp = folder / f".tmp-posterior-{os.getpid()}.nc"
    try:
        with h5netcdf.File(tmp, "w") as f:
            g = f.create_group("posterior")
            g.attrs["created_at"] = datetime.datetime.now(datetime.UTC).isoformat()
            g.attrs["arviz_version"] = arviz_version
            g.dimensions = {"chain": n_chain, "draw": n_draw, "feature": k}
            g.create_variable("chain", ("chain",), data=np.arange(n_chain, dtype=np.int64))
            g.create_variable("draw", ("draw",), data=np.arange(n_draw, dtype=np.int64))
            feature = g.create_variable("feature", ("feature",), dtype=h5py.string_dtype())
            feature[...] = np.array(names, dtype=object)
            v = g.create_variable(
                "theta", ("chain", "draw", "feature"), dtype=np.float64, fillvalue=np.nan
            )
            v[...] = theta
        os.replace(tmp, target)
    except (OSError, ValueError, TypeError) as exc:
        tmp.unlink(missing_ok=True)
        raise ConfigError(f"cannot write {target} ({exc})") from None
    return target.name
