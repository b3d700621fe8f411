"""Finite-difference matrices and the smooth deformation shape (private)."""

from __future__ import annotations

import math

import numpy as np

from .._validation import check_positive_int


def difference_matrix(T: int, order: int = 1, pad: bool = True) -> np.ndarray:
    """Finite-difference matrix R of the given order.

    With ``pad=True`` (the trajectory-deformation convention) the sequence is padded with
    zeros on both sides, so R is the ``(T + order, T)`` full convolution with the stencil of
    (1 - z)^order and R^T R is positive definite. With ``pad=False`` R is the ``(T - order, T)``
    matrix of the interior differences (``order=1``: rows are u_t - u_{t-1}, t = 1..T-1).
    """
    T = check_positive_int(T, "T")
    order = check_positive_int(order, "order")
    stencil = np.array([(-1.0) ** j * math.comb(order, j) for j in range(order + 1)])
    if pad:
        R = np.zeros((T + order, T))
        for j, c in enumerate(stencil):  # order + 1 diagonals, not a loop over waypoints
            R[np.arange(T) + j, np.arange(T)] = c
        return R
    rows = max(T - order, 0)
    R = np.zeros((rows, T))
    for j, c in enumerate(stencil[::-1]):
        R[np.arange(rows), np.arange(rows) + j] = c
    return R


def deformation_basis(T: int, order: int = 3) -> np.ndarray:
    """The ``(T, T)`` deformation shape A = (R^T R)^{-1}, scaled to ||A||_F^2 = T.

    Column t is the smooth response to an impulse at input step t (the trajectory-deformation
    shape; R is the zero-padded finite-difference matrix of ``order``, 3 = jerk); ``order=0``
    is A = I (white deformations, local in time). With the scaling,
    ``A @ z`` for standard-normal ``z`` has unit mean-square per step, so deformations can be
    sized relative to the demonstration's inputs.
    """
    if int(order) == 0:  # white deformations: A = I (already ||A||_F^2 = T)
        return np.eye(check_positive_int(T, "T"))
    R = difference_matrix(T, order, pad=True)
    A = np.linalg.inv(R.T @ R)
    A = 0.5 * (A + A.T)
    return A * np.sqrt(A.shape[0] / np.sum(A * A))
