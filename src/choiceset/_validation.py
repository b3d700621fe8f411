"""Small, explicit input checks shared by the whole package (private)."""

from __future__ import annotations

import numbers
from typing import Any

import numpy as np

from ._errors import ChoiceSetError, ConfigError, EmptyError, NonFiniteError, ShapeError


def as_float_array(x: Any, name: str, ndim: int | None = None) -> np.ndarray:
    """Convert ``x`` to a C-contiguous float64 array, checking dimensions and finiteness.

    Complex input is refused (complex dtype, even with zero imaginary parts): it is never a
    valid feature, weight or reward, and a float conversion would silently drop the imaginary
    part.
    """
    try:
        raw = np.asarray(x)
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"{name} must be a numeric array ({exc})") from None
    if _has_text(raw):
        raise ShapeError(
            f"{name} must be a numeric array, got text (dtype {raw.dtype}); convert strings "
            "to numbers explicitly"
        )
    try:
        complex_input = np.iscomplexobj(raw) or (
            raw.dtype == object and any(isinstance(v, complex) for v in raw.flat)
        )
        if not complex_input:
            arr = raw.astype(np.float64, copy=False)
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"{name} must be a numeric array ({exc})") from None
    if complex_input:  # a float64 conversion would drop the imaginary part silently
        raise ShapeError(
            f"{name} must be real, got complex values (dtype {raw.dtype}); pass the real "
            "part explicitly if that is what is meant"
        )
    if ndim is not None and arr.ndim != ndim:
        raise ShapeError(f"{name} must be {ndim}-D, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.size(arr) - np.count_nonzero(np.isfinite(arr)))
        raise NonFiniteError(f"{name} contains {bad} NaN or infinite value(s)")
    # np.ascontiguousarray would turn a 0-d array into shape (1,): keep the caller's shape
    return arr if arr.flags.c_contiguous else np.array(arr, order="C")


def _has_text(raw: np.ndarray) -> bool:
    """Strings or bytes anywhere in ``raw``: numeric text ("1.0") is never read as a number."""
    if raw.dtype.kind in "USa":
        return True
    return raw.dtype == object and any(isinstance(v, str | bytes) for v in raw.flat)


def as_matrix(x: Any, name: str, width: int | None = None, allow_empty: bool = False) -> np.ndarray:
    """A finite float64 (n, k) matrix; a 1-D vector is read as a single row."""
    arr = as_float_array(x, name)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2:
        raise ShapeError(f"{name} must be a 2-D (n, k) array, got shape {arr.shape}")
    if not allow_empty and arr.shape[0] == 0:
        raise EmptyError(f"{name} is empty (shape {arr.shape})")
    if width is not None and arr.shape[1] != width:
        raise ShapeError(f"{name} has {arr.shape[1]} feature columns, expected {width}")
    return arr


#: Largest accepted rationality beta (every ``rationality=`` argument and the experiment specs).
#:
#: The Boltzmann model depends on beta only through ``beta * (r_i - r_j)``. At beta = 1e12 any
#: reward gap above 1e-10 already gives odds below e^-100, i.e. the argmax limit, while a
#: one-ulp rounding of a reward of size 1 (2.2e-16) still moves a log-probability by only
#: 2e-4. Beyond it results would be decided by the rounding of the inputs rather than by the
#: model, so larger values are refused instead of silently computed. Up to it the discrete
#: likelihood and posterior and the Boltzmann choice are exact in the limit: beta multiplies
#: reward differences only (never a raw reward), ties stay exact ties and ``beta * gap`` may
#: overflow only to an exact probability of 0.
MAX_RATIONALITY = 1e12


def check_rationality(beta: Any, name: str = "rationality") -> float:
    """Rationality beta must be a finite real number in ``[0, MAX_RATIONALITY]``."""
    if isinstance(beta, bool) or not isinstance(beta, numbers.Real | np.floating | np.integer):
        if isinstance(beta, str | bytes | np.str_ | np.bytes_):
            raise ConfigError(f"{name} must be a real number >= 0, got the text {beta!r}")
        if isinstance(beta, complex | np.complexfloating):
            raise ConfigError(f"{name} must be a real number >= 0, got complex {beta!r}")
        try:
            beta = float(beta)
        except (TypeError, ValueError):
            raise ConfigError(f"{name} must be a real number >= 0, got {beta!r}") from None
    b = float(beta)
    if not np.isfinite(b):
        raise NonFiniteError(f"{name} must be finite, got {b}")
    if b < 0:
        raise ConfigError(f"{name} must be >= 0, got {b}")
    if b > MAX_RATIONALITY:
        raise ConfigError(
            f"{name} must be <= MAX_RATIONALITY = {MAX_RATIONALITY:g}, got {b:g} "
            "(larger values are numerically the argmax limit)"
        )
    return b


def check_real(value: Any, name: str, nonfinite: type[ChoiceSetError] = NonFiniteError) -> float:
    """A finite real scalar (bools refused); NaN/inf raise ``nonfinite`` (ConfigError for
    configuration values, NonFiniteError for data)."""
    if isinstance(value, bool | str | bytes | np.str_ | np.bytes_):
        raise ConfigError(f"{name} must be a real number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be a real number, got {value!r}") from None
    if not np.isfinite(v):
        raise nonfinite(f"{name} must be finite, got {value!r}")
    return v


def check_positive_int(n: Any, name: str, minimum: int = 1) -> int:
    if isinstance(n, bool) or not isinstance(n, numbers.Integral):
        raise ConfigError(f"{name} must be an integer >= {minimum}, got {n!r}")
    if int(n) < minimum:
        raise ConfigError(f"{name} must be >= {minimum}, got {n}")
    return int(n)


def as_rng(rng: Any, name: str = "rng") -> np.random.Generator:
    """Accept a ``numpy.random.Generator`` or an integer seed; anything else is an error.

    ``None`` is refused on purpose: randomness in choiceset is always explicit.
    """
    if isinstance(rng, np.random.Generator):
        return rng
    if isinstance(rng, numbers.Integral) and not isinstance(rng, bool):
        return np.random.default_rng(int(rng))
    if isinstance(rng, np.random.SeedSequence):
        return np.random.default_rng(rng)
    raise ConfigError(
        f"{name} must be a numpy.random.Generator, a SeedSequence or an int seed, got {rng!r}"
    )


def check_finite_result(x: np.ndarray, what: str) -> np.ndarray:
    """Guard used on outputs: no NaN ever leaves the library silently."""
    from ._errors import NumericalError

    if not np.all(np.isfinite(x) | (np.isneginf(x))):
        raise NumericalError(f"{what} is not finite; inputs are out of the supported range")
    return x
