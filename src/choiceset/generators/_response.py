"""Response counterfactuals: the demonstration as this person would have made it for each
other hypothesis, with the response they demonstrated (private).

A limited person under-does what they want: they start late and close the gap to what they
aim at gradually. An alternative that does *more* of what they did, done faster than they can
respond, beats the demonstration under their own reward and is evidence against it. Instead,
the person's response is fitted from the demonstration with a generic causal human-operator
model and every other hypothesis' plan is passed through that same response:

1. the plans ``U*_h`` of every hypothesis in the demo's context (``plan_many`` when the model
   has it, else ``plan``; cached per model and context), rolled out to ``X*_h``;
2. the response: from an onset step ``t0`` on (before it the person leaves the inputs at
   zero), at every step the input moves the next state a fraction ``k`` of the way from
   where the inputs held so far lead it (the next state with zero input) to the plan's next
   state, ``u_t = k B_t^+ (x*_{t+1} - x^0_{t+1})`` in the input box, with ``B_t`` the
   input-to-next-state block of the affine dynamics (``linear_dynamics``, or the
   finite-difference Jacobian at the demonstration when g is nonlinear). ``(h_hat, k, t0)``
   are fitted by least squares on the one-step prediction error of the demonstrated inputs
   (closed loop: from the states the demonstration reached): for every hypothesis and
   onset ``0 .. T`` (``t0 = T``: no response at all) the least-squares gain in
   ``gain_range``, and the best pair;
3. for every ``h != h_hat``: ``clip(U_D + R_h - R_h_hat)`` with ``R_h`` the noise-free
   response to ``X*_h``: the demonstration with its own execution noise, its intent replaced
   by h's. With affine dynamics and no clipping the response is linear in the target, so this
   is exactly the run the fitted person would have produced for h with the same noise.

Only the demonstration and the robot's model are used (dynamics, features' hypotheses,
bounds, planner), never the simulated person. Discrete interfaces get the discrete response
rows instead (:mod:`._discrete_response`).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from .._errors import ShapeError
from ..tasks._protocol import Demonstration, TaskModel
from . import _common as C
from ._config import ResponseConfig

#: Plans cached per (model, context): ``{(id(model), context bytes): (model, plans (H, T, m))}``.
_PLANS: dict[tuple[int, bytes], tuple[Any, np.ndarray]] = {}
_PLANS_MAX = 512


def hypothesis_plans(model: TaskModel, context: np.ndarray) -> np.ndarray:
    """``(H, T, m)`` the model's plan for every row of ``model.hypotheses`` in ``context``
    (one ``plan_many`` call when the model offers it), clipped to the input box; cached per
    model object and context (plans are deterministic functions of both)."""
    ctx = np.ascontiguousarray(context, dtype=np.float64)
    hyps = np.asarray(model.hypotheses, dtype=np.float64)
    key = (id(model), ctx.tobytes() + hyps.tobytes())
    hit = _PLANS.get(key)
    if hit is not None and hit[0] is model:
        return hit[1]
    T, m = int(model.horizon), int(model.input_dim)
    many = getattr(model, "plan_many", None)
    if callable(many):
        u = np.asarray(many(hyps, ctx), dtype=np.float64)
    else:
        u = np.stack([np.asarray(model.plan(w, ctx), dtype=np.float64) for w in hyps])
    if u.shape != (hyps.shape[0], T, m):
        raise ShapeError(f"plans must be {(hyps.shape[0], T, m)}, got shape {u.shape}")
    u = C.make_feasible(model, u)
    u.setflags(write=False)
    if len(_PLANS) >= _PLANS_MAX:
        _PLANS.clear()
    _PLANS[key] = (model, u)
    return u


def _affine(model: TaskModel, demo: Demonstration, fd_step: float) -> tuple[np.ndarray, ...]:
    """``(G, c0)`` of the affine dynamics, or of g linearised at the demonstration."""
    lin = C.linear(model, demo.context)
    if lin is not None:
        return lin
    u = demo.inputs.reshape(-1)
    J, x = C.jacobian(model, u, demo.context, fd_step)
    return J, x - J @ u


def _input_pinvs(Gb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(P, moves)`` of ``Gb`` ``(T + 1, d, T, m)``: ``P[t]`` ``(m, d)`` the pseudo-inverse of
    the input-to-next-state block ``B_t = Gb[t + 1, :, t, :]`` and whether ``B_t`` moves
    anything, for every t at once (one stacked ``pinv``: bit for bit the per-step ones)."""
    T = Gb.shape[2]
    steps = np.arange(T)
    B = Gb[steps + 1, :, steps, :]  # (T, d, m)
    moves = np.any(B, axis=(1, 2))
    P = np.zeros((T, B.shape[2], B.shape[1]))
    if moves.any():
        P[moves] = np.linalg.pinv(B[moves])
    return P, moves


def simulate_response(
    G: np.ndarray,
    c0: np.ndarray,
    targets: np.ndarray,
    gains: np.ndarray,
    onsets: np.ndarray,
    low: np.ndarray,
    high: np.ndarray,
    pinvs: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """``(N, T, m)`` inputs of the causal tracking response, batched over N candidates.

    ``targets`` ``(N, T + 1, d)`` the state trajectories aimed at, ``gains`` ``(N,)`` the
    fraction k of the gap closed per step, ``onsets`` ``(N,)`` the first step with input.
    ``u_t = clip(k B_t^+ (x*_{t+1} - x^0_{t+1}))`` for ``t >= t0``, else 0, where ``x^0_{t+1}``
    is the next state with the inputs so far and zero input at t (``vec x = G vec u + c0``).
    ``pinvs``: :func:`_input_pinvs` of G when the caller has them already.
    """
    n = targets.shape[0]
    T1, d = targets.shape[1], targets.shape[2]
    T = T1 - 1
    m = G.shape[1] // T
    Gb = G.reshape(T1, d, T, m)
    cb = c0.reshape(T1, d)
    u = np.zeros((n, T, m))
    P_all, moves = _input_pinvs(Gb) if pinvs is None else pinvs
    for t in range(T):
        if not moves[t]:
            continue  # this input moves nothing: the person sends none
        P = P_all[t]  # (m, d)
        auto = cb[t + 1] + np.einsum("dsm,nsm->nd", Gb[t + 1, :, :t, :], u[:, :t])
        step = gains[:, None] * ((targets[:, t + 1] - auto) @ P.T)
        u[:, t] = np.where((t >= onsets)[:, None], np.clip(step, low, high), 0.0)
    return u


class ResponseFit(NamedTuple):
    """The response fitted to one demonstration (:func:`fit_response`).

    Attributes:
        aimed: the hypothesis index the demonstration is best explained as aimed at.
        gain: the fitted gain k.
        onset: the fitted onset step t0 (``T``: no response at all).
        responses: ``(H, T, m)`` the noise-free responses to every hypothesis' plan under the
            fitted ``(k, t0)``.
        sse: ``(H,)`` the fit's least sum of squared residuals per aimed hypothesis.
        evidence: ``(H,)`` nats by which the demonstration rejects each hypothesis as the
            person's aim: ``(sse_h - sse_min) / (2 s^2)`` times ``n_eff / n`` (``s^2`` the
            residual variance of the best fit, ``n_eff / n = (1 - rho) / (1 + rho)`` for the
            lag-1 autocorrelation ``rho > 0`` of its residuals, else 1); 0 for ``aimed``.
    """

    aimed: int
    gain: float
    onset: int
    responses: np.ndarray
    sse: np.ndarray
    evidence: np.ndarray


def _aim_evidence(sse: np.ndarray, resid: np.ndarray, n_params: int) -> np.ndarray:
    """``(H,)`` the profile log-likelihood ratio (nats) of the best aim over each aim, with the
    residual variance of the best fit and an AR(1) effective-sample-size correction.

    ``resid`` ``(T, m)`` the best fit's residuals. Under white Gaussian execution noise the
    profile log-likelihood of aim h is ``-sse_h / (2 s^2)`` up to a constant; residuals that
    are correlated in time carry less information, so the ratio is scaled by
    ``(1 - rho) / (1 + rho)`` (the AR(1) effective sample size over n) for the pooled lag-1
    autocorrelation ``rho`` when it is positive. A perfect fit (``s^2 = 0``) rejects every aim
    that fits worse (infinite evidence)."""
    n = resid.size
    best = float(np.min(sse))
    gap = np.maximum(sse - best, 0.0)
    s2 = best / max(n - n_params, 1)
    if not s2 > 1e-300:
        return np.where(gap > 0.0, np.inf, 0.0)
    r = resid - resid.mean(axis=0, keepdims=True)
    den = float(np.sum(r * r))
    rho = float(np.sum(r[1:] * r[:-1]) / den) if den > 1e-300 else 0.0
    factor = (1.0 - rho) / (1.0 + rho) if 0.0 < rho < 1.0 else (1.0 if rho <= 0.0 else 0.0)
    return gap / (2.0 * s2) * factor


def fit_response(
    demo: Demonstration,
    model: TaskModel,
    cfg: ResponseConfig,
    bounds: tuple[np.ndarray, np.ndarray] | None = None,
) -> ResponseFit:
    """Fit ``(h_hat, k, t0)`` to one demonstration; returns them with the noise-free
    responses ``R`` ``(H, T, m)`` to every hypothesis' plan under the fitted ``(k, t0)``,
    the fit's least sum of squared residuals per hypothesis ``(H,)`` and the evidence (nats)
    against each hypothesis as the aim (:class:`ResponseFit`).

    The fit is the one-step prediction error of the demonstrated inputs: with the states the
    demonstration actually reached, the model predicts ``u_t = clip(k B_t^+ (x*_{t+1} -
    x^0_{t+1}))`` from ``t0`` on and ``u_t = 0`` before it; the residual is the person's
    execution noise, white under the model, so least squares over the inputs is its maximum
    likelihood (a closed-loop fit: the person's corrections of their own noise are part of
    the prediction). For every hypothesis and onset the gain is the least-squares one of
    the unclipped prediction, clamped to ``gain_range``, and the sum of squares is then
    evaluated with the clipping; the best (hypothesis, onset) wins, ties to the lowest
    hypothesis index and onset."""
    T, m, d = int(model.horizon), int(model.input_dim), int(model.state_dim)
    low, high = C.bounds(model) if bounds is None else bounds
    G, c0 = _affine(model, demo, cfg.fd_step)
    plans = hypothesis_plans(model, demo.context)
    H = plans.shape[0]
    Xs = np.asarray(model.rollout(plans, demo.context), dtype=np.float64)  # (H, T+1, d)
    u = C.make_feasible(model, demo.inputs[None])[0]
    Gb = G.reshape(T + 1, d, T, m)
    cb = c0.reshape(T + 1, d)
    g = np.zeros((H, T, m))  # the unit-gain correction the model predicts at every step
    pinvs, moves = _input_pinvs(Gb)
    for t in range(T):
        if not moves[t]:
            continue
        auto = cb[t + 1] + np.einsum("dsm,sm->d", Gb[t + 1, :, :t, :], u[:t])
        g[:, t] = (Xs[:, t + 1] - auto[None]) @ pinvs[t].T
    lo_k, hi_k = cfg.gain_range
    # least-squares gain per (h, t0) over the steps t >= t0 (unclipped prediction k g_t)
    ug = np.einsum("htm,tm->ht", g, u)
    gg = np.einsum("htm,htm->ht", g, g)
    zero = np.zeros((H, 1))
    sug = np.concatenate([np.cumsum(ug[:, ::-1], axis=1)[:, ::-1], zero], axis=1)  # (H, T+1)
    sgg = np.concatenate([np.cumsum(gg[:, ::-1], axis=1)[:, ::-1], zero], axis=1)
    ok = sgg > 1e-300
    k_ls = np.clip(np.where(ok, sug / np.where(ok, sgg, 1.0), lo_k), lo_k, hi_k)  # (H, T+1)
    onsets = np.arange(T + 1)
    pred = np.clip(k_ls[:, :, None, None] * g[:, None], low, high)  # (H, T+1, T, m)
    resid = np.sum((u[None, None] - pred) ** 2, axis=3)  # (H, T+1, T)
    active = onsets[None, :, None] <= np.arange(T)[None, None, :]  # t >= t0
    sse = np.sum(np.where(active, resid, np.sum(u**2, axis=1)[None, None, :]), axis=2)
    h_hat, t0 = (int(i) for i in np.unravel_index(int(np.argmin(sse)), sse.shape))
    k = float(k_ls[h_hat, t0])
    onset = np.full(H, t0, dtype=np.int64)
    R = simulate_response(G, c0, Xs, np.full(H, k), onset, low, high, (pinvs, moves))
    best = np.where(np.arange(T)[:, None] >= t0, u - pred[h_hat, t0], u)  # (T, m)
    per_h = sse.min(axis=1)
    evidence = _aim_evidence(per_h, best, n_params=3)
    evidence[h_hat] = 0.0
    return ResponseFit(h_hat, k, t0, R, per_h, evidence)


def response_rows(
    demo: Demonstration,
    model: TaskModel,
    cfg: ResponseConfig,
    source: int,
    bounds: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, dict[str, list[Any]]]:
    """The response counterfactuals of one demonstration and their provenance columns
    (``param``: the hypothesis index aimed at; ``achieved``: the fitted gain k; ``lam``: the
    fitted onset step). Only hypotheses the demonstration rejects as the aim by at least
    ``cfg.min_evidence`` nats get a row; counterfactuals equal to the demonstration are
    dropped."""
    T, m = int(model.horizon), int(model.input_dim)
    if model.discrete_inputs is not None:
        if not cfg.discrete:
            return np.zeros((0, T, m)), C.empty_columns()
        from ._discrete_response import discrete_response_rows

        return discrete_response_rows(demo, model, cfg, source)
    fit = fit_response(demo, model, cfg, bounds)
    h_hat, k, t0, R = fit.aimed, fit.gain, fit.onset, fit.responses
    u = C.make_feasible(model, demo.inputs[None])[0]
    # a row aimed at h is evidence against h, so it is kept only where the demonstration
    # rejects h as the person's aim by at least ``min_evidence`` nats
    others = np.array(
        [h for h in range(R.shape[0]) if h != h_hat and fit.evidence[h] >= cfg.min_evidence],
        dtype=np.int64,
    )
    K = C.make_feasible(model, u[None] + R[others] - R[h_hat][None])
    keep = np.flatnonzero(np.any(K != u[None], axis=(1, 2)))
    K, others = K[keep], others[keep]
    b = int(keep.size)
    if b == 0:
        return np.zeros((0, T, m)), C.empty_columns()
    X = np.asarray(model.rollout(K, demo.context))
    cols: dict[str, list[Any]] = {
        "generator": ["response"] * b,
        "param_name": ["hypothesis"] * b,
        "param": [float(h) for h in others],
        "lam": [float(t0)] * b,
        "objective": list(np.sum((X - demo.states[None]) ** 2, axis=(1, 2))),
        "source_demo": [source] * b,
        "achieved": [k] * b,
        "certificate": [float("nan")] * b,
    }
    return K, cols
