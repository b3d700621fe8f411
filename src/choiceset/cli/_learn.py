"""``choiceset learn DEMOS.npz``: learn from recorded demonstrations of a registered task.

Rebuilds the robot's model from the file's ``task_id`` and ``task_params``, builds the chosen
learner's choice sets from the demonstrations, and prints and plots the posterior:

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
from pathlib import Path
from typing import Any

import numpy as np
import typer

from .._errors import ConfigError, ShapeError


def _task(task_id: str, params: dict[str, Any]) -> Any:
    from .._errors import ChoiceSetError
    from ..experiments._spec import resolve_task_id
    from ..tasks import make

    tid = resolve_task_id(task_id)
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


def _table(header: tuple[str, ...], rows: Sequence[tuple[str, ...]]) -> None:
    from ._registry import _print_table

    _print_table(header, rows)


def _save(fig: Any, out: Path) -> list[str]:
    paths = [out / "posterior.png", out / "posterior.svg"]
    fig.savefig(paths[0], dpi=130)
    fig.savefig(paths[1], metadata={"Date": None})
    return [p.name for p in paths]


def _discrete_plot(names: tuple[str, ...], hyps: np.ndarray, probs: np.ndarray, out: Path) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(max(4.0, 0.5 * len(probs) + 2), 3.2), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    ax.bar(np.arange(len(probs)), probs, color="#d95f02")
    labels = [f"{i}" for i in range(len(probs))]
    ax.set_xticks(np.arange(len(probs)), labels)
    ax.set_xlabel("hypothesis (weights on " + ", ".join(names) + ")")
    ax.set_ylabel("posterior probability")
    ax.set_ylim(0, 1)
    ax.grid(axis="y", alpha=0.3)
    return _save(fig, out)


def _pair_plot(names: tuple[str, ...], flat: np.ndarray, out: Path) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    k = flat.shape[1]
    size = 1.9 * k + 0.6
    fig = Figure(figsize=(size, size), layout="constrained")
    FigureCanvasAgg(fig)
    axes = np.atleast_2d(fig.subplots(k, k, squeeze=False))
    for i in range(k):
        for j in range(k):
            ax = axes[i, j]
            if j > i:
                ax.set_visible(False)
                continue
            if i == j:
                ax.hist(flat[:, i], bins=40, range=(-1, 1), color="#d95f02", alpha=0.8)
                ax.set_yticks([])
            else:
                ax.hist2d(flat[:, j], flat[:, i], bins=40, range=[[-1, 1], [-1, 1]], cmap="Oranges")
            if i == k - 1:
                ax.set_xlabel(names[j], fontsize=8)
            if j == 0 and i > 0:
                ax.set_ylabel(names[i], fontsize=8)
            ax.tick_params(labelsize=7)
    return _save(fig, out)


def _write_json(path: Path, data: dict[str, Any]) -> None:
    from ..experiments._store import atomic_write_bytes

    atomic_write_bytes(path, json.dumps(data, indent=2).encode("utf-8"))


def learn(
    demos: str = typer.Argument(..., metavar="DEMOS.npz", help="A demonstration file."),
    learner: str = typer.Option("ours", "--learner", "-l", help="Learner name (see learners)."),
    continuous: bool = typer.Option(
        False, "--continuous", help="Continuous theta on the unit sphere (MCMC)."
    ),
    sampler: str = typer.Option("auto", "--sampler", help="auto (default) or mh (the paper's)."),
    rationality: float = typer.Option(1.0, "--rationality", "-b", help="beta of Eq. 3."),
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of counterfactuals and sampler."),
    num_samples: int = typer.Option(
        1000, "--num-samples", min=1, help="Continuous: draws kept per chain."
    ),
    out: str | None = typer.Option(
        None,
        "--out",
        "-o",
        help="Output folder (default: ./<file>-<learner>-<discrete|continuous>, numbered -2, "
        "-3, ... when a result is already there).",
    ),
    overwrite: bool = typer.Option(
        False, "--overwrite", help="Replace the result already in --out."
    ),
) -> None:
    """Learn from recorded demonstrations; print the posterior and write plots and a summary."""
    from .._demofile import load_demonstrations
    from .._validation import check_rationality
    from ..learners import SAMPLERS, get_learner

    beta = check_rationality(rationality)
    if sampler not in SAMPLERS:
        raise ConfigError(f"--sampler: unknown sampler {sampler!r}; known: {', '.join(SAMPLERS)}")
    lr = get_learner(learner)
    if continuous:
        from ..learners._continuous import continuous_learner

        continuous_learner(learner)
    if lr.needs_human:
        raise ConfigError(
            f"learner {learner!r} needs the simulated person's true choice set, which recorded "
            "demonstrations do not have; choose another learner"
        )
    f = load_demonstrations(demos)
    task = _task(f.task_id, dict(f.task_params))
    model = task.model
    dlist = list(f.demos)
    _check_fit(demos, dlist, model)
    folder = output_folder(demos, learner, continuous, out, overwrite)
    names = tuple(str(n) for n in model.feature_names)
    summary: dict[str, Any] = {
        "file": str(demos),
        "task_id": task.id,
        "task_params": dict(f.task_params),
        "learner": learner,
        "rationality": beta,
        "seed": seed,
        "n_demos": len(dlist),
        "feature_names": list(names),
    }
    typer.echo(
        f"{task.id}: {len(dlist)} demonstration(s), learner {learner}, beta = {beta:g}, seed {seed}"
    )
    if not continuous:
        from ..learners import learn as learn_discrete

        res = learn_discrete(learner, dlist, model, beta, np.random.default_rng(seed))
        probs = np.asarray(res.posterior.probs, dtype=np.float64)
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
    else:
        from ..learners import learn_continuous

        res_c = learn_continuous(
            learner,
            dlist,
            model,
            beta,
            np.random.default_rng(seed),
            sampler=sampler,
            sampler_options={"num_samples": num_samples},
        )
        ps = res_c.samples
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
        for w in ps.warnings:
            typer.echo(f"warning: {w}")
        files = _pair_plot(names, ps.flat, folder)
        files.append(_export_netcdf(ps, names, folder))
        summary.update(
            mode="continuous",
            sampler=sampler,
            sampler_method=ps.method,
            num_chains=ps.num_chains,
            num_draws=ps.num_draws,
            seconds=ps.seconds,
            mean=ps.mean.tolist(),
            theta_hat=hat.tolist(),
            sd=ps.sd.tolist(),
            rhat=ps.rhat.tolist(),
            ess=ps.ess.tolist(),
            warnings=list(ps.warnings),
            converged=converged,
            max_rhat=float(np.max(ps.rhat)),
            min_ess=float(np.min(ps.ess)),
            grid=None if ps.grid is None else dict(ps.grid._asdict()),
            choice_set_size=float(res_c.info.mean_size),
            files=[*files, "summary.json"],
        )
    _write_json(folder / "summary.json", summary)
    typer.echo(f"wrote {', '.join(summary['files'])} to {folder}")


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
    dims ``chain, draw, feature``) in ``posterior.nc``, written atomically."""
    import os

    import arviz as az

    idata = az.from_dict(
        posterior={"theta": np.asarray(ps.samples)},
        coords={"feature": list(names)},
        dims={"theta": ["feature"]},
    )
    target = folder / "posterior.nc"
    tmp = folder / f".tmp-posterior-{os.getpid()}.nc"
    try:
        idata.to_netcdf(str(tmp), engine="h5netcdf")
        os.replace(tmp, target)
    except (ImportError, ValueError) as exc:
        tmp.unlink(missing_ok=True)
        raise ConfigError(f"cannot write {target} ({exc}); install h5netcdf") from None
    return target.name
