"""One BLAS thread inside the library's hot entry points (private).

The learners (with their planner calls), the counterfactual generators' solvers and
``run_repetition`` do many tiny dense linear-algebra calls (L-BFGS-B steps, k x k solves,
small matrix products). A multi-threaded BLAS (OpenBLAS
defaults to one thread per core) gains nothing on such sizes and loses a lot when the cores
are shared: its spinning worker threads compete with other processes, which made the README
example 3-10x slower on a busy two-core machine. The entry points decorated with
:func:`single_blas_thread` therefore run with BLAS limited to one thread and restore the
previous setting on return. Results are unchanged (one thread is also what the experiment
engine uses for bit-identical cells).

The user's explicit choice wins: when any of ``OPENBLAS_NUM_THREADS``, ``OMP_NUM_THREADS``,
``MKL_NUM_THREADS``, ``BLIS_NUM_THREADS`` or ``CHOICESET_BLAS_THREADS`` is set, BLAS is left
as configured (``CHOICESET_BLAS_THREADS=default`` keeps the BLAS default without changing the
other variables).
"""

from __future__ import annotations

import contextlib
import functools
import os
import threading
from collections.abc import Callable, Iterator
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

#: Environment variables that express a user's explicit BLAS threading choice.
USER_THREAD_VARIABLES = (
    "CHOICESET_BLAS_THREADS",
    "OPENBLAS_NUM_THREADS",
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "BLIS_NUM_THREADS",
)

_lock = threading.Lock()
_depth = 0  # process-wide: BLAS thread counts are process-wide too
_limiter: Any = None
_controller: Any = None


def _user_chose() -> bool:
    return any(os.environ.get(v) for v in USER_THREAD_VARIABLES)


def _get_controller() -> Any:
    global _controller
    if _controller is None:
        # load scipy's own BLAS first: a controller only sees the libraries loaded when it is
        # made, and scipy.linalg / scipy.optimize bring a second OpenBLAS besides numpy's
        import scipy.linalg  # noqa: F401
        from threadpoolctl import ThreadpoolController

        _controller = ThreadpoolController()
    return _controller


@contextlib.contextmanager
def blas_single_thread() -> Iterator[None]:
    """Limit BLAS to one thread inside the block (nested and concurrent uses are counted, the
    outermost exit restores the previous limits)."""
    global _depth, _limiter
    if _user_chose():
        yield
        return
    with _lock:
        if _depth == 0:
            _limiter = _get_controller().limit(limits=1, user_api="blas")
        _depth += 1
    try:
        yield
    finally:
        with _lock:
            _depth -= 1
            if _depth == 0:
                _limiter.restore_original_limits()
                _limiter = None


def single_blas_thread(func: F) -> F:
    """Decorator: run ``func`` inside :func:`blas_single_thread`."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with blas_single_thread():
            return func(*args, **kwargs)

    return wrapper  # type: ignore[return-value]
