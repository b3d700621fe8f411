"""The three counterfactual generators and their combination (private).

Each generator is a pure function of ``(demo, model, ...)``: it sees the demonstration and the
robot's TaskModel (dynamics, features, bounds, linear_dynamics, discrete_inputs) and nothing
about the simulated human. Every counterfactual is rolled out through ``model.rollout`` (via
:func:`choiceset.tasks.rollouts`), after clipping to the input box and snapping to
``discrete_inputs`` when the interface is discrete, so it is feasible by construction.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import Any

import numpy as np

from .._errors import ConfigError, UnknownNameError
from .._validation import as_rng
from ..tasks._protocol import Demonstration, Rollouts, TaskModel
from . import _common as C
from ._basis import deformation_basis
from ._config import (
    ConsistentConfig,
    GeneratorConfig,
    MirrorConfig,
    NoisyConfig,
    ResponseConfig,
    SparseConfig,
)
from ._consistent import _Consistent, total_change
from ._response import response_rows
from ._sparse import solve_sparse, solve_sparse_budget, solve_sparse_budgets

KINDS = ("noisy", "sparse", "consistent")


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.asarray(x) ** 2))) if np.size(x) else 0.0


def _reference_scale(demo: Demonstration, model: TaskModel) -> float:
    """RMS of the demo's inputs; if the demo is all zeros, the RMS half-width of finite bounds
    (or 1.0 when unbounded)."""
    r = _rms(demo.inputs)
    if r > 0:
        return r
    low, high = C.bounds(model)
    half = 0.5 * (high - low)
    half = half[np.isfinite(half) & (half > 0)]
    return _rms(half) if half.size else 1.0


def input_noise_level(inputs: Any) -> float:
    """Robust estimate of the white input-noise level of one ``(T, m)`` input sequence.

    sigma_hat = sqrt(mean_i MAD_i^2) / sqrt(6), with MAD_i the normal-consistent median
    absolute deviation (x 1.4826) of the second differences u_{t+1} - 2 u_t + u_{t-1} on
    axis i: white noise of standard deviation sigma has second differences of variance
    6 sigma^2, while the smooth, intended part of the inputs (and the few steps where the
    person changes course) barely moves the median. 0 for sequences shorter than 3 steps.
    """
    u = np.asarray(inputs, dtype=np.float64)
    if u.ndim != 2:
        raise ConfigError(f"inputs must be (T, m), got shape {u.shape}")
    if u.shape[0] < 3:
        return 0.0
    d2 = np.diff(u, n=2, axis=0)
    mad = 1.4826 * np.median(np.abs(d2 - np.median(d2, axis=0)), axis=0)
    return float(np.sqrt(np.mean(mad**2)) / np.sqrt(6.0))


def noisy_reference(demo: Demonstration, model: TaskModel, cfg: NoisyConfig) -> float:
    """The unit of ``cfg.scales`` for this demonstration (see :class:`NoisyConfig`)."""
    rms = _reference_scale(demo, model)
    if cfg.reference == "rms":
        return rms
    return max(input_noise_level(demo.inputs), cfg.noise_floor * rms)


# -- noisy deformations ---------------------------------------------------------------------


#: Slips of one discrete noisy counterfactual per unit of ``NoisyConfig.scales`` (scale 4 = 1).
SLIPS_PER_SCALE = 0.25


def discrete_slips(inputs: Any, n_slips: int, rng: np.random.Generator, allowed: Any) -> np.ndarray:
    """``(T, m)`` discrete inputs with ``n_slips`` timing slips at the demo's own switches.

    A slip picks one switching time t of the inputs (u_t != u_{t-1}) at random and moves it by
    a step count drawn uniformly from {-2, -1, 1, 2}: later (the previous input is held longer)
    or earlier (the new input is sent sooner), as a person's reaction jitters. Inputs without
    a switch get, per slip, one random step replaced by another row of ``allowed``. Slips are
    applied one after another; every value stays one the demonstration used (or a row of
    ``allowed``), so the result is on the grid.
    """
    u = np.array(inputs, dtype=np.float64, copy=True)
    A = np.asarray(allowed, dtype=np.float64)
    T = u.shape[0]
    for _ in range(int(n_slips)):
        switches = np.flatnonzero(np.any(u[1:] != u[:-1], axis=1)) + 1
        if switches.size == 0:
            t = int(rng.integers(T))
            others = [a for a in A if not np.array_equal(a, u[t])]
            if others:
                u[t] = others[int(rng.integers(len(others)))]
            continue
        t = int(switches[rng.integers(switches.size)])
        k = int(rng.choice([-2, -1, 1, 2]))
        if k > 0:
            u[t : min(T, t + k)] = u[t - 1]
        else:
            u[max(0, t + k) : t] = u[t]
    return u


def _noisy_discrete(
    demo: Demonstration, model: TaskModel, rng: np.random.Generator, cfg: NoisyConfig, source: int
) -> tuple[np.ndarray, dict[str, list[Any]]]:
    """Discrete interface: noisy = timing slips at the demo's switches (:func:`discrete_slips`),
    ``max(1, round(SLIPS_PER_SCALE * scale))`` slips per counterfactual (1, 2, 4 by default)."""
    fr = np.repeat(np.asarray(cfg.scales), cfg.samples)
    allowed = np.asarray(model.discrete_inputs, dtype=np.float64)
    u_demo = C.make_feasible(model, demo.inputs[None])[0]
    n_slips = np.maximum(1, np.round(SLIPS_PER_SCALE * fr)).astype(int)
    U = np.stack([discrete_slips(u_demo, n, rng, allowed) for n in n_slips])
    U = C.make_feasible(model, U)
    X = model.rollout(U, demo.context)
    dist = np.sum((np.asarray(X) - demo.states[None]) ** 2, axis=(1, 2))
    achieved = np.sum(np.any(U != u_demo[None], axis=2), axis=1).astype(np.float64)
    b = fr.size
    cols: dict[str, list[Any]] = {
        "generator": ["noisy"] * b,
        "param_name": ["slips"] * b,
        "param": [float(n) for n in n_slips],
        "lam": [np.nan] * b,
        "objective": list(dist),
        "source_demo": [source] * b,
        "achieved": list(achieved),  # steps whose input changed
        "certificate": [np.nan] * b,
    }
    return U, cols


def _noisy(
    demo: Demonstration, model: TaskModel, rng: np.random.Generator, cfg: NoisyConfig, source: int
) -> tuple[np.ndarray, dict[str, list[Any]]]:
    if model.discrete_inputs is not None:
        return _noisy_discrete(demo, model, rng, cfg, source)
    T, m = int(model.horizon), int(model.input_dim)
    fr = np.repeat(np.asarray(cfg.scales), cfg.samples)  # (B,)
    Z = rng.standard_normal((fr.size, T, m))  # sigma: one draw per counterfactual
    if cfg.order == 0:
        delta = Z
    else:
        delta = np.einsum("ts,bsm->btm", deformation_basis(T, cfg.order), Z)
    norm = np.sqrt(np.mean(delta**2, axis=(1, 2)))
    ref = noisy_reference(demo, model, cfg)
    delta *= (fr * ref / np.where(norm > 0, norm, 1.0))[:, None, None]
    U = C.make_feasible(model, demo.inputs[None] + delta)
    X = model.rollout(U, demo.context)
    dist = np.sum((np.asarray(X) - demo.states[None]) ** 2, axis=(1, 2))
    achieved = np.sqrt(np.mean((U - demo.inputs[None]) ** 2, axis=(1, 2))) / ref
    b = fr.size
    cols: dict[str, list[Any]] = {
        "generator": ["noisy"] * b,
        "param_name": [f"scale_{cfg.reference}"] * b,
        "param": list(fr),
        "lam": [np.nan] * b,
        "objective": list(dist),
        "source_demo": [source] * b,
        "achieved": list(achieved),
        "certificate": [np.nan] * b,
    }
    return U, cols


def _finish(
    demo: Demonstration,
    model: TaskModel,
    generator: str,
    param_name: str,
    params: Any,
    sols: list[np.ndarray],
    lams: list[float],
    certs: list[float],
    measure: Any,
    power: int,
    reference: float,
    source: int,
) -> tuple[np.ndarray, dict[str, list[Any]]]:
    """Make solutions feasible, roll them out and build the provenance columns.

    ``measure(U) -> (B,)`` is the simplicity measure (||U||_1 or the total squared change);
    the Eq. 5/6 penalty is ``lam * measure**power`` and ``achieved`` the fraction of the
    demo's ``reference`` measure removed.
    """
    T, m = int(model.horizon), int(model.input_dim)
    U_raw = np.asarray(sols).reshape(-1, T, m)
    U = C.make_feasible(model, U_raw)
    certs_arr = np.where(np.all(U == U_raw, axis=(1, 2)), certs, np.nan)
    X = model.rollout(U, demo.context)
    lam_arr = np.asarray(lams, dtype=np.float64)
    meas = measure(U)
    obj = np.sum((np.asarray(X) - demo.states[None]) ** 2, axis=(1, 2)) + lam_arr * meas**power
    b = len(params)
    achieved = 1.0 - meas / reference if reference > 0 else np.full(b, np.nan)
    cols: dict[str, list[Any]] = {
        "generator": [generator] * b,
        "param_name": [param_name] * b,
        "param": [float(p) for p in params],
        "lam": list(lam_arr),
        "objective": list(obj),
        "source_demo": [source] * b,
        "achieved": list(achieved),
        "certificate": list(certs_arr),
    }
    return U, cols


# -- sparse inputs (Eq. 5) ------------------------------------------------------------------


#: Rollouts the discrete sparse search spends on scoring (groups of consecutive segments).
DISCRETE_SPARSE_PROBES = 12


def hold_segments(inputs: Any) -> list[tuple[int, int]]:
    """``[(start, stop), ...]`` the maximal runs of one held input of ``(T, m)`` inputs."""
    u = np.asarray(inputs)
    cut = np.flatnonzero(np.any(u[1:] != u[:-1], axis=1)) + 1
    edges = np.concatenate([[0], cut, [u.shape[0]]])
    return [(int(a), int(b)) for a, b in itertools.pairwise(edges)]


def _sparse_discrete(
    demo: Demonstration, model: TaskModel, cfg: SparseConfig, source: int
) -> tuple[np.ndarray, dict[str, list[Any]]]:
    """Eq. 5 on a discrete interface with nonlinear dynamics: whole hold segments switched off.

    Inside the dominated box an input can only be lowered to a smaller allowed input; the
    candidates are the demo's hold segments whose input has a smaller allowed one (e.g. an
    engine firing -> that engine off, the nearest allowed input to ``min(0, u) .. max(0, u)``
    closest to 0). The segments are split into at most :data:`DISCRETE_SPARSE_PROBES` groups of
    consecutive ones and one batched rollout scores each group switched off alone: the increase
    of ||xi - g(U)||^2 per unit of effort (||U||_1) it removes. For each effort fraction f the
    segments of the best-ranked groups are switched off, in time order within a group, until
    (1 - f) of the effort is left (the last one partly, from its end: the person lets go
    earlier). A ranked greedy, not the exact
    combinatorial optimum: ``objective`` reports what it reached, and a test compares it with
    random segment choices. ``lambdas`` are not supported on this path (``ConfigError``); it is
    dominated by construction (``dominated`` is not consulted). An interface where no input is
    smaller than the demo's (push left / push right) gets no sparse counterfactuals.
    """
    if cfg.lambdas is not None:
        raise ConfigError("sparse.lambdas needs a continuous interface; use effort_fractions")
    A = np.asarray(model.discrete_inputs, dtype=np.float64)
    u = C.make_feasible(model, demo.inputs[None])[0]
    T = u.shape[0]
    effort = float(np.sum(np.abs(u)))
    target = demo.states

    def lowered(v: np.ndarray) -> np.ndarray | None:
        lo, hi = np.minimum(0.0, v), np.maximum(0.0, v)
        ok = np.all((A >= lo - 1e-12) & (A <= hi + 1e-12), axis=1)
        ok &= np.sum(np.abs(A), axis=1) < np.sum(np.abs(v)) - 1e-12
        if not ok.any():
            return None
        cand = A[ok]
        return cand[int(np.argmin(np.sum(np.abs(cand), axis=1)))]

    segs: list[tuple[int, int, np.ndarray]] = []
    for a, b in hold_segments(u):
        w = lowered(u[a])
        if w is not None:
            segs.append((a, b, w))
    params = cfg.effort_fractions
    if not segs or effort <= 0:  # nothing can be lowered (e.g. push left / push right only)
        return _empty(model)
    else:
        # score at most DISCRETE_SPARSE_PROBES groups of consecutive segments (one rollout each)
        groups = np.array_split(np.arange(len(segs)), min(len(segs), DISCRETE_SPARSE_PROBES))
        trial = np.repeat(u[None], len(groups), axis=0)
        gain = np.zeros(len(groups))
        for gi, members in enumerate(groups):
            for i in members:
                a, b, w = segs[i]
                trial[gi, a:b] = w
                gain[gi] += (b - a) * (np.sum(np.abs(u[a])) - np.sum(np.abs(w)))
        X = model.rollout(trial, demo.context)
        cost = np.sum((np.asarray(X) - target[None]) ** 2, axis=(1, 2))
        rank = np.argsort(cost / np.maximum(gain, 1e-300), kind="stable")
        order = [int(i) for g in rank for i in groups[g]]
        sols = []
        for f in params:
            v = u.copy()
            need = float(f) * effort
            for i in order:
                if need <= 1e-12:
                    break
                a, b, w = segs[i]
                per = float(np.sum(np.abs(u[a])) - np.sum(np.abs(w)))
                k = min(b - a, int(np.ceil(need / per - 1e-12)))
                v[b - k : b] = w  # let go earlier: the end of the segment is switched off
                need -= k * per
            sols.append(v)
    U = np.stack(sols).reshape(-1, T, u.shape[1])
    nan = [float("nan")] * len(params)
    return _finish(
        demo,
        model,
        "sparse",
        "effort_fraction",
        params,
        list(U),
        nan,
        nan,
        lambda W: np.sum(np.abs(W), axis=(1, 2)),
        2,
        effort,
        source,
    )


def _has_sparser_input(demo: Demonstration, model: TaskModel) -> bool:
    """Whether some step could send less input inside the dominated box.

    Continuous interfaces always can. A discrete one can only if, at some step, an allowed
    input other than the demo's own lies in the box min(0, u_t) <= u' <= max(0, u_t) (per
    axis). With two actions of opposite sign and no "off" (Cartpole's push left / push right)
    none does, and Eq. 5 degenerates: the sparse generator then returns no counterfactuals.
    """
    if model.discrete_inputs is None:
        return True
    A = np.asarray(model.discrete_inputs, dtype=np.float64)
    u = C.make_feasible(model, demo.inputs[None])[0]  # (T, m) on the grid
    lo, hi = np.minimum(0.0, u), np.maximum(0.0, u)
    inside = np.all((A[None] >= lo[:, None] - 1e-12) & (A[None] <= hi[:, None] + 1e-12), axis=2)
    other = np.any(A[None] != u[:, None], axis=2)
    return bool(np.any(inside & other))


def _empty(model: TaskModel) -> tuple[np.ndarray, dict[str, list[Any]]]:
    return np.zeros((0, int(model.horizon), int(model.input_dim))), C.empty_columns()


def _sparse(
    demo: Demonstration, model: TaskModel, cfg: SparseConfig, source: int
) -> tuple[np.ndarray, dict[str, list[Any]]]:
    if model.discrete_inputs is not None and C.linear(model, demo.context) is None:
        return _sparse_discrete(demo, model, cfg, source)
    ctx = demo.context
    low, high = C.flat_bounds(model)
    target = demo.states.reshape(-1)
    u_demo = np.clip(demo.inputs.reshape(-1), low, high)
    if cfg.dominated and not _has_sparser_input(demo, model):
        return _empty(model)  # a discrete interface with nothing "less" than the demo's inputs
    if cfg.dominated:  # never more than the person did, where and how they did it
        low, high = np.minimum(0.0, u_demo), np.maximum(0.0, u_demo)
    effort = float(np.sum(np.abs(demo.inputs)))
    lin = C.linear(model, ctx)
    tol, max_iter = cfg.tol, cfg.max_iter
    by_lambda = cfg.lambdas is not None
    params = cfg.lambdas if cfg.lambdas is not None else cfg.effort_fractions
    sols, lams, certs = [], [], []
    if not by_lambda and lin is not None:  # one exact path for all effort fractions
        budgets = [(1.0 - float(p)) * effort for p in params]
        for u, lam, cert in solve_sparse_budgets(
            lin[0], lin[1], target, budgets, low, high, tol=tol, max_iter=max_iter
        ):
            sols.append(u)
            lams.append(lam)
            certs.append(cert)
        params_left: tuple[float, ...] = ()
    else:
        params_left = tuple(params)
    # nonlinear g: every parameter's Gauss-Newton problem runs in lockstep (shared rollouts)
    gn_u0: list[np.ndarray] = []
    gn_sub: list[Any] = []
    gn_merit: list[Any] = []
    gn_lasts: list[dict[str, Any] | None] = []
    gn_slots: list[int] = []
    for p in params_left:
        if by_lambda:
            lam = float(p)
            if lin is not None:
                u, _, cert = solve_sparse(
                    lin[0], lin[1], target, lam, low, high, tol=tol, max_iter=max_iter
                )
            else:

                def sub_lam(J, c0, tg, u, lam=lam):
                    return solve_sparse(
                        J, c0, tg, lam, low, high, tol=tol, max_iter=max_iter, x0=u
                    )[0]

                def merit_lam(X, U, lam=lam):
                    return np.sum((X - target) ** 2, 1) + lam * np.sum(np.abs(U), 1) ** 2

                gn_slots.append(len(sols))
                gn_u0.append(u_demo)
                gn_sub.append(sub_lam)
                gn_merit.append(merit_lam)
                gn_lasts.append(None)
                u, cert = u_demo, np.nan  # replaced below
        else:
            budget = (1.0 - float(p)) * effort
            if lin is not None:
                u, lam, cert = solve_sparse_budget(
                    lin[0], lin[1], target, budget, low, high, tol=tol, max_iter=max_iter
                )
            else:
                last: dict[str, Any] = {"lam": 0.0}

                def sub_budget(J, c0, tg, u, budget=budget, last=last):
                    # warm start: the previous subproblem's solution (its support/sign pattern
                    # is usually still optimal); the result is certified either way
                    x0 = last.get("sol", u)
                    v, last["lam"], _ = solve_sparse_budget(
                        J, c0, tg, budget, low, high, tol=tol, max_iter=max_iter, x0=x0
                    )
                    last["sol"] = v
                    return v

                def merit_budget(X, U):
                    return np.sum((X - target) ** 2, 1)

                gn_slots.append(len(sols))
                gn_u0.append((1.0 - float(p)) * u_demo)  # feasible: inside budget and box
                gn_sub.append(sub_budget)
                gn_merit.append(merit_budget)
                gn_lasts.append(last)
                u, lam, cert = u_demo, 0.0, np.nan  # replaced below
        sols.append(u)
        lams.append(lam)
        certs.append(cert)
    if gn_slots:
        U_gn, _ = C.gauss_newton_many(
            model, ctx, target, np.stack(gn_u0), gn_sub, gn_merit, cfg.gn_iters, cfg.fd_step
        )
        for j, slot in enumerate(gn_slots):
            sols[slot] = U_gn[j]
            lst = gn_lasts[j]
            if lst is not None:
                lams[slot] = lst["lam"]
    measure = lambda U: np.sum(np.abs(U), axis=(1, 2))  # noqa: E731 - ||U||_1
    return _finish(
        demo,
        model,
        "sparse",
        "lambda" if by_lambda else "effort_fraction",
        params,
        sols,
        lams,
        certs,
        measure,
        2,
        effort,
        source,
    )


# -- consistent inputs (Eq. 6) --------------------------------------------------------------


def causal_filter_matrix(T: int, lam: float) -> np.ndarray:
    """``(T, T)`` matrix L of the causal Eq. 6 step ``u'_t = argmin ||u - u_t||^2 +
    lam ||u - u'_{t-1}||^2`` with ``u'_0 = u_0``: ``U' = L @ U``.

    With a = 1 / (1 + lam): u'_t = (1 - a) u'_{t-1} + a u_t, so L[t, s] = a (1 - a)^(t - s)
    for 1 <= s <= t and L[t, 0] = (1 - a)^t. Every row is a convex combination of the
    inputs up to step t (the box is kept; nothing after step t is used).
    """
    a = 1.0 / (1.0 + float(lam))
    t = np.arange(T)
    lag = t[:, None] - t[None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        powers = (1.0 - a) ** t  # (1 - a)^k, k = 0 .. T - 1: T powers, not T^2
        L = np.where(lag >= 0, a * powers[np.maximum(lag, 0)], 0.0)
    L[:, 0] = powers
    return L


def _consistent_causal(
    demo: Demonstration, model: TaskModel, cfg: ConsistentConfig
) -> tuple[list[np.ndarray], list[float], list[float]]:
    """Causal consistent inputs: each step of Eq. 6 solved with what the person knew then.

    Returns the solutions, their lambdas and certificates (the residual of the root finding on
    the kept change fraction; 0 for explicit lambdas, whose solution is closed-form)."""
    from scipy.optimize import brentq

    T = int(model.horizon)
    low, high = C.bounds(model)
    u = np.clip(np.asarray(demo.inputs, dtype=np.float64), low, high)
    change = float(total_change(u))
    params = cfg.lambdas if cfg.lambdas is not None else cfg.change_fractions
    sols, lams, certs = [], [], []
    for p in params:
        if cfg.lambdas is not None:
            lam, cert = float(p), 0.0
        elif change <= 0:
            lam, cert = 0.0, 0.0  # constant inputs: nothing to remove
        else:
            keep = 1.0 - float(p)

            def excess(log_lam: float, keep: float = keep) -> float:
                kept = total_change(causal_filter_matrix(T, np.exp(log_lam)) @ u) / change
                return float(kept - keep)

            lo, hi = -30.0, 0.0
            while excess(hi) > 0 and hi < 60.0:  # bracket: more lambda keeps less change
                lo, hi = hi, hi + 4.0
            log_lam = brentq(excess, lo, hi, xtol=1e-13, rtol=4 * np.finfo(float).eps)
            lam = float(np.exp(log_lam))
            cert = abs(excess(log_lam))
        sols.append(causal_filter_matrix(T, lam) @ u)
        lams.append(lam)
        certs.append(cert)
    return sols, lams, certs


#: log(lambda) grid of the discrete causal consistent search (lambda -> inf: u'_t = u_0).
DISCRETE_LOG_LAMBDAS = np.linspace(-4.0, 12.0, 161)


def _consistent_causal_discrete(
    demo: Demonstration, model: TaskModel, cfg: ConsistentConfig, source: int
) -> tuple[np.ndarray, dict[str, list[Any]]]:
    """Causal consistent inputs for a discrete interface, the fraction met after snapping.

    The same causal filter u'_t = (1 - a) u'_{t-1} + a u_t as the continuous path, but lambda
    is chosen on the *snapped* inputs (what the interface can send): the smallest lambda of
    ``DISCRETE_LOG_LAMBDAS`` whose snapped output keeps at most (1 - f) of the demo's total
    change. Choosing it on the continuous output, as the continuous path does, returns the
    demonstration itself at small fractions (the filtered inputs snap back to it). The
    snapped filter switches later than the person or drops short blips, never earlier.
    """
    T = int(model.horizon)
    low, high = C.bounds(model)
    u = C.make_feasible(model, np.clip(demo.inputs, low, high)[None])[0]
    change = float(total_change(u))
    lams = np.exp(DISCRETE_LOG_LAMBDAS)
    a = 1.0 / (1.0 + lams)  # (L,)
    filt = np.empty((lams.size, T, u.shape[1]))
    filt[:, 0] = u[0]
    for t in range(1, T):  # the causal filter for every lambda of the grid at once
        filt[:, t] = (1.0 - a[:, None]) * filt[:, t - 1] + a[:, None] * u[t]
    kept = total_change(C.make_feasible(model, filt))  # (L,)
    by_lambda = cfg.lambdas is not None
    params = cfg.lambdas if cfg.lambdas is not None else cfg.change_fractions
    sols, lam_out, certs = [], [], []
    for p in params:
        if by_lambda:
            lam = float(p)
        elif change <= 0:
            lam = 0.0
        else:
            ok = np.flatnonzero(kept <= (1.0 - float(p)) * change + 1e-12)
            lam = float(lams[ok[0]]) if ok.size else float(lams[-1])
        sols.append(causal_filter_matrix(T, lam) @ u)
        lam_out.append(lam)
        certs.append(np.nan)
    return _finish(
        demo,
        model,
        "consistent",
        "lambda" if by_lambda else "change_fraction",
        params,
        sols,
        lam_out,
        certs,
        total_change,
        1,
        change,
        source,
    )


def _consistent(
    demo: Demonstration, model: TaskModel, cfg: ConsistentConfig, source: int
) -> tuple[np.ndarray, dict[str, list[Any]]]:
    T, m = int(model.horizon), int(model.input_dim)
    if cfg.mode == "causal" and model.discrete_inputs is not None:
        return _consistent_causal_discrete(demo, model, cfg, source)
    ctx = demo.context
    low, high = C.flat_bounds(model)
    target = demo.states.reshape(-1)
    u_demo = np.clip(demo.inputs.reshape(-1), low, high)
    change = float(total_change(demo.inputs))
    by_lambda = cfg.lambdas is not None
    params = cfg.lambdas if cfg.lambdas is not None else cfg.change_fractions
    sols: list[np.ndarray] = []
    lams: list[float] = []
    certs: list[float] = []
    if cfg.mode == "causal":
        sols, lams, certs = _consistent_causal(demo, model, cfg)
        params = ()  # solved: skip the global Eq. 6 solvers
    lin = C.linear(model, ctx) if params else None
    prob = _Consistent(lin[0], lin[1], target, low, high, m) if lin is not None else None
    for p in params:
        cert = np.nan
        if not by_lambda and change <= 0:
            u, lam = u_demo.copy(), 0.0  # constant demo inputs: nothing to remove
        elif by_lambda:
            lam = float(p)
            if prob is not None:
                u, cert = prob.certified(prob.solve(lam, cfg.tol), lam, cfg.tol)
            else:

                def sub_lam(J, c0, tg, u, lam=lam):
                    return _Consistent(J, c0, tg, low, high, m).solve(lam, cfg.tol)

                def merit_lam(X, U, lam=lam):
                    return np.sum((X - target) ** 2, 1) + lam * total_change(U.reshape(-1, T, m))

                u, _ = C.gauss_newton(
                    model, ctx, target, u_demo, sub_lam, merit_lam, cfg.gn_iters, cfg.fd_step
                )
        else:
            budget = (1.0 - float(p)) * change
            if prob is not None:
                u, lam = prob.for_change(budget, cfg.tol)
                u, cert = prob.certified(u, lam, cfg.tol)
            else:
                last = {"lam": 0.0}

                def sub_budget(J, c0, tg, u, budget=budget, last=last):
                    v, last["lam"] = _Consistent(J, c0, tg, low, high, m).for_change(
                        budget, cfg.tol
                    )
                    return v

                def merit_budget(X, U):
                    return np.sum((X - target) ** 2, 1)

                # feasible start: shrink the demo's input variation towards its mean input
                mean = np.tile(demo.inputs.mean(axis=0), T)
                u0 = np.clip(mean + np.sqrt(1.0 - float(p)) * (u_demo - mean), low, high)
                u, _ = C.gauss_newton(
                    model, ctx, target, u0, sub_budget, merit_budget, cfg.gn_iters, cfg.fd_step
                )
                lam = last["lam"]
        sols.append(u)
        lams.append(lam)
        certs.append(cert)
    return _finish(
        demo,
        model,
        "consistent",
        "lambda" if by_lambda else "change_fraction",
        cfg.lambdas if cfg.lambdas is not None else cfg.change_fractions,
        sols,
        lams,
        certs,
        total_change,
        1,
        change,
        source,
    )


# -- mirrors: the other side of a sparse / consistent counterfactual ------------------------


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``[(start, stop), ...]`` the maximal runs of True in a ``(T,)`` mask."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def mirror_discrete(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The time mirror of the discrete counterfactual ``v`` of the demo inputs ``u`` (T, m).

    Every maximal run ``[s, e)`` of steps where ``v`` differs from ``u`` is a timing change:
    if ``v`` keeps the input held before a switch of ``u`` at ``s`` (a later switch), the
    mirror makes that switch ``e - s`` steps earlier (``u[s]`` from ``s - (e - s)``); else, if
    ``u`` switches at ``e`` (``v`` let go early), the mirror holds ``u[e - 1]`` for ``e - s``
    steps past ``e``. Other runs are left as in ``u``. Every value is one ``u`` used.
    """
    T = u.shape[0]
    out = u.copy()
    diff = np.any(v != u, axis=1)
    for s, e in _runs(diff):
        d = e - s
        if s > 0 and np.any(u[s] != u[s - 1]) and np.all(v[s:e] == u[s - 1]):
            out[max(0, s - d) : s] = u[s]
        elif e < T and np.any(u[e] != u[e - 1]):
            out[e : min(T, e + d)] = u[e - 1]
    return out


def smooth_change(R: Any) -> np.ndarray:
    """The smooth part of changes ``R`` ``(B, T, m)`` of a demonstration's inputs.

    Per change r (one ``(T, m)`` block), ``S r = argmin_s ||r - s||^2 + lam ||D2 s||^2`` (D2
    the second differences along time, every axis), with ``lam`` set by the discrepancy
    principle: the removed part ``r - S r`` has the mean square ``sigma^2`` of the white noise
    that :func:`input_noise_level` estimates from ``r`` itself (``lam = 0`` when r has none;
    the fit is a straight line in time when all of r is at that level). No step count is
    involved, so the smoother adapts to the control rate and to subsampling.
    """
    from scipy.optimize import brentq

    from ._basis import difference_matrix

    R = np.asarray(R, dtype=np.float64)
    if R.ndim != 3:
        raise ConfigError(f"changes must be (B, T, m), got shape {R.shape}")
    B, T, m = R.shape
    if T < 3 or B == 0:
        return R.copy()
    D = difference_matrix(T, 2, pad=False)
    s, V = np.linalg.eigh(D.T @ D)
    s = np.maximum(s, 0.0)
    Cf = np.einsum("tk,btm->bkm", V, R)  # mode coefficients (B, T, m)
    power = np.sum(Cf**2, axis=2)  # (B, T) per mode, summed over axes
    out = np.empty_like(R)
    n = T * m
    for b in range(B):  # a handful of counterfactuals; each a scalar root finding
        sigma2 = input_noise_level(R[b]) ** 2

        def removed(log_lam: float, b: int = b, sigma2: float = sigma2) -> float:
            g = np.exp(log_lam) * s
            return float(np.sum((g / (1.0 + g)) ** 2 * power[b]) / n - sigma2)

        if sigma2 <= 0:
            lam = 0.0
        elif removed(40.0) <= 0:
            lam = float(np.exp(40.0))
        elif removed(-40.0) >= 0:
            lam = 0.0
        else:
            lam = float(np.exp(brentq(removed, -40.0, 40.0, xtol=1e-10)))
        out[b] = V @ (Cf[b] / (1.0 + lam * s)[:, None])
    return out


def _keep_noise(
    demo: Demonstration, model: TaskModel, U: np.ndarray, cols: dict[str, list[Any]], kind: str
) -> tuple[np.ndarray, dict[str, list[Any]]]:
    """Counterfactuals ``U`` (B, T, m) with the demo's execution noise kept: ``u - S(u - U)``
    (:func:`smooth_change`), in the input box. ``objective`` becomes ||xi - xi'||^2,
    ``achieved`` the fraction of the demo's effort (sparse) or input change (consistent) the
    row removes, ``certificate`` NaN (the Eq. 5/6 solution is no longer the row)."""
    if U.shape[0] == 0 or model.discrete_inputs is not None:
        return U, cols
    u = C.make_feasible(model, demo.inputs[None])[0]
    K = C.make_feasible(model, u[None] - smooth_change(u[None] - U))
    X = model.rollout(K, demo.context)
    if kind == "sparse":
        ref, meas = float(np.sum(np.abs(u))), np.sum(np.abs(K), axis=(1, 2))
    else:
        ref, meas = float(total_change(u)), total_change(K)
    out = {k: list(v) for k, v in cols.items()}
    out["objective"] = list(np.sum((np.asarray(X) - demo.states[None]) ** 2, axis=(1, 2)))
    out["achieved"] = list(1.0 - meas / ref) if ref > 0 else [float("nan")] * K.shape[0]
    out["certificate"] = [float("nan")] * K.shape[0]
    return K, out


def _scaled(
    demo: Demonstration, model: TaskModel, gains: Sequence[float], source: int
) -> tuple[np.ndarray, dict[str, list[Any]]]:
    """The demonstration's intent done more or less strongly: ``u + (g - 1) S(u)`` for each
    gain g (``S(u)`` the smooth part of the demo's inputs, :func:`smooth_change`; the demo's
    own noise is kept), in the input box. Continuous interfaces only."""
    if not gains or model.discrete_inputs is not None:
        return _empty(model)
    u = C.make_feasible(model, demo.inputs[None])[0]
    Su = smooth_change(u[None])[0]
    g = np.asarray(gains, dtype=np.float64)
    K = C.make_feasible(model, u[None] + (g - 1.0)[:, None, None] * Su[None])
    X = model.rollout(K, demo.context)
    b = g.size
    cols: dict[str, list[Any]] = {
        "generator": ["scaled"] * b,
        "param_name": ["gain"] * b,
        "param": list(g),
        "lam": [float("nan")] * b,
        "objective": list(np.sum((np.asarray(X) - demo.states[None]) ** 2, axis=(1, 2))),
        "source_demo": [source] * b,
        "achieved": list(g),
        "certificate": [float("nan")] * b,
    }
    return K, cols


def _mirror(
    demo: Demonstration,
    model: TaskModel,
    U: np.ndarray,
    cols: dict[str, list[Any]],
    cfg: MirrorConfig,
) -> tuple[np.ndarray, dict[str, list[Any]]]:
    """The mirrors of counterfactual inputs ``U`` (B, T, m) through the demo (see
    :class:`MirrorConfig`); mirrors equal to the demonstration are dropped."""
    if U.shape[0] == 0:
        return U, C.empty_columns()
    u = C.make_feasible(model, demo.inputs[None])[0]
    if model.discrete_inputs is not None:
        M = np.stack([mirror_discrete(u, v) for v in U])
    else:
        M = C.make_feasible(model, u[None] + cfg.step * (u[None] - U))
    keep = np.flatnonzero(np.any(M != u[None], axis=(1, 2)))
    M = M[keep]
    X = model.rollout(M, demo.context) if keep.size else np.zeros((0,))
    dist = np.sum((np.asarray(X) - demo.states[None]) ** 2, axis=(1, 2)) if keep.size else []
    b = int(keep.size)
    out: dict[str, list[Any]] = {
        "generator": [cols["generator"][i] for i in keep],
        "param_name": ["mirror_" + str(cols["param_name"][i]) for i in keep],
        "param": [cols["param"][i] for i in keep],
        "lam": [float("nan")] * b,
        "objective": list(dist),
        "source_demo": [cols["source_demo"][i] for i in keep],
        "achieved": [-float(cols["achieved"][i]) for i in keep],
        "certificate": [float("nan")] * b,
    }
    return M.reshape(b, *U.shape[1:]), out


# -- public functions -----------------------------------------------------------------------


def response_counterfactuals(
    demo: Demonstration,
    model: TaskModel,
    config: ResponseConfig = ResponseConfig(enabled=True),  # noqa: B008
    *,
    source: int = 0,
) -> Rollouts:
    """Response counterfactuals of one demonstration (:class:`ResponseConfig`): for every
    hypothesis other than the one the fitted response aims at, the demonstration with its
    intent replaced by that hypothesis' plan passed through the person's fitted response
    (onset and gain), its own execution noise kept. Deterministic (no rng). Meta:
    ``param`` the hypothesis index, ``lam`` the fitted onset step, ``achieved`` the fitted
    gain. On a discrete interface, with ``config.discrete``, the discrete response rows
    instead (the other hypotheses' decisions on the person's clock, with the demonstration's
    slips; ``lam`` the clock's period, ``achieved`` the share of decision steps at which the
    aim agrees), else none. ``config.enabled`` is not consulted."""
    demo = C.check_demo(demo, model)
    cfg = _check_cfg(config, ResponseConfig, "config")
    U, cols = response_rows(demo, model, cfg, C.check_source(source))
    return C.build(model, demo, U, cols)


def _check_cfg(cfg: Any, cls: type, name: str) -> Any:
    if not isinstance(cfg, cls):
        raise ConfigError(f"{name} must be a {cls.__name__}, got {type(cfg).__name__}")
    return cfg


def noisy_deformations(
    demo: Demonstration,
    model: TaskModel,
    rng: Any,
    config: NoisyConfig = NoisyConfig(),  # noqa: B008 (frozen, immutable default)
    *,
    source: int = 0,
) -> Rollouts:
    """Noisy deformations xi' = g(clip(U + A sigma)) of one demonstration.

    ``A`` is :func:`deformation_basis`; sigma ~ N(0, I) ``(T, m)`` per counterfactual; each
    deformation is rescaled to RMS ``fraction * RMS(U_demo)``. Returns ``len(fractions) *
    samples`` rollouts (B, T, m) with meta ``param = fraction``, ``objective =
    ||xi - xi'||^2`` and ``achieved`` = RMS(U' - U_demo) / RMS(U_demo) after clipping.
    """
    demo = C.check_demo(demo, model)
    cfg = _check_cfg(config, NoisyConfig, "config")
    U, cols = _noisy(demo, model, as_rng(rng), cfg, C.check_source(source))
    return C.build(model, demo, U, cols)


def sparse_inputs(
    demo: Demonstration,
    model: TaskModel,
    config: SparseConfig = SparseConfig(),  # noqa: B008
    *,
    source: int = 0,
) -> Rollouts:
    """Sparse-input counterfactuals (Eq. 5), one per effort fraction (or explicit lambda).

    Meta: ``lam`` the lambda of Eq. 5 whose solution this is, ``achieved`` the fraction of
    ||U_demo||_1 actually removed, ``certificate`` the duality gap (affine g; NaN when g is
    nonlinear or discrete snapping changed the inputs), ``objective`` Eq. 5's value.
    """
    demo = C.check_demo(demo, model)
    cfg = _check_cfg(config, SparseConfig, "config")
    U, cols = _sparse(demo, model, cfg, C.check_source(source))
    return C.build(model, demo, U, cols)


def consistent_inputs(
    demo: Demonstration,
    model: TaskModel,
    config: ConsistentConfig = ConsistentConfig(),  # noqa: B008
    *,
    source: int = 0,
) -> Rollouts:
    """Consistent-input counterfactuals (Eq. 6), one per change fraction (or explicit lambda).

    Meta: ``lam``, ``achieved`` the fraction of sum_t ||u_t - u_{t-1}||^2 removed,
    ``certificate`` the KKT residual (affine g), ``objective`` Eq. 6's value.
    """
    demo = C.check_demo(demo, model)
    cfg = _check_cfg(config, ConsistentConfig, "config")
    U, cols = _consistent(demo, model, cfg, C.check_source(source))
    return C.build(model, demo, U, cols)


def generate_counterfactuals(
    demo: Demonstration,
    model: TaskModel,
    rng: Any,
    config: GeneratorConfig = GeneratorConfig(),  # noqa: B008
    kinds: Sequence[str] | str = KINDS,
    source: int = 0,
) -> Rollouts:
    """All requested counterfactuals of one demonstration, in the order of ``kinds``.

    The demonstration itself is not included (Algorithm 1 adds D to the choice set). Features
    are computed once for the whole batch. ``rng`` is used by the noisy generator only.
    ``config.mirror`` (:class:`MirrorConfig`) shapes the sparse / consistent rows: by default
    they keep the demonstration's execution noise (``keep_noise``); each kind in
    ``mirror.of`` is followed by its mirrors through the demo (``param_name`` prefixed
    ``mirror_``, same ``generator`` label; mirrors equal to the demo are dropped), and
    ``mirror.gains`` adds ``"scaled"`` rows after the others when ``"sparse"`` is requested;
    ``response.enabled`` adds the ``"response"`` rows (:func:`response_counterfactuals`) last,
    whichever kinds are requested.
    """
    demo = C.check_demo(demo, model)
    cfg = _check_cfg(config, GeneratorConfig, "config")
    if isinstance(kinds, str):
        kinds = (kinds,)
    kinds = tuple(kinds)
    if not kinds:
        raise ConfigError("kinds must name at least one generator (noisy, sparse, consistent)")
    for k in kinds:
        if k not in KINDS:
            raise UnknownNameError(f"unknown generator {k!r} (known: {', '.join(KINDS)})")
    src = C.check_source(source)
    gen = as_rng(rng)
    parts_u, cols = [], C.empty_columns()
    for k in kinds:
        if k == "noisy":
            U, c = _noisy(demo, model, gen, cfg.noisy, src)
        elif k == "sparse":
            U, c = _sparse(demo, model, cfg.sparse, src)
        else:
            U, c = _consistent(demo, model, cfg.consistent, src)
        if k != "noisy" and cfg.mirror.keep_noise:
            U, c = _keep_noise(demo, model, U, c, k)
        parts_u.append(U)
        for key in cols:
            cols[key].extend(c[key])
        if k in cfg.mirror.of:
            M, cm = _mirror(demo, model, U, c, cfg.mirror)
            parts_u.append(M)
            for key in cols:
                cols[key].extend(cm[key])
    if cfg.mirror.gains and "sparse" in kinds:
        U, c = _scaled(demo, model, cfg.mirror.gains, src)
        parts_u.append(U)
        for key in cols:
            cols[key].extend(c[key])
    env = (
        envelope_bounds(demo, model)
        if cfg.envelope.enabled and model.discrete_inputs is None
        else None
    )
    if cfg.response.enabled:
        U, c = response_rows(demo, model, cfg.response, src, env)
        parts_u.append(U)
        for key in cols:
            cols[key].extend(c[key])
    U = np.concatenate(parts_u)
    if env is not None:
        U = np.clip(U, *env)
        u = C.make_feasible(model, demo.inputs[None])[0]
        keep = np.flatnonzero(np.any(U != u[None], axis=(1, 2)))  # clipped onto the demo
        if keep.size < U.shape[0]:
            U = U[keep]
            cols = {key: [v[i] for i in keep] for key, v in cols.items()}
    return C.build(model, demo, U, cols)


def envelope_bounds(demo: Demonstration, model: TaskModel) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)`` ``(m,)``: the demonstration's envelope ``[-e_j, e_j]`` (``e_j`` the
    largest ``|u_t[j]|`` of the demonstration) within the model's box."""
    low, high = C.bounds(model)
    u = C.make_feasible(model, demo.inputs[None])[0]
    e = np.max(np.abs(u), axis=0)  # (m,)
    lo, hi = np.maximum(low, -e), np.minimum(high, e)
    return lo, np.maximum(hi, lo)  # an axis whose box excludes 0: the demo's own range


__all__ = [
    "DISCRETE_LOG_LAMBDAS",
    "KINDS",
    "SLIPS_PER_SCALE",
    "causal_filter_matrix",
    "consistent_inputs",
    "discrete_slips",
    "generate_counterfactuals",
    "hold_segments",
    "input_noise_level",
    "mirror_discrete",
    "noisy_deformations",
    "response_counterfactuals",
    "smooth_change",
    "sparse_inputs",
]
