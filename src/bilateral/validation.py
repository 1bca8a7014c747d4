"""Input checks shared by every module (never ``assert``: ``python -O`` strips it)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from bilateral.errors import ConfigError, InputError, NonFiniteError, NotPSDError, ShapeError

__all__ = [
    "as_array",
    "as_weight_matrix",
    "check_integer_multiple",
    "check_names",
    "check_observation",
    "check_positive",
]


def as_array(
    field: str,
    value: object,
    shape: tuple[int, ...] | None = None,
    *,
    allow_inf: bool = False,
) -> np.ndarray:
    """Return ``value`` as a float array after checking its shape and finiteness.

    Parameters
    ----------
    field : str
        Name used in the error message.
    value : array_like
        The value to check.
    shape : tuple of int, optional
        Required shape; ``None`` accepts any shape.
    allow_inf : bool
        Accept ``+inf``/``-inf`` entries (used for absent bounds). NaN is never accepted.
    """
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ShapeError(field, f"cannot be read as a numeric array ({exc})") from None
    if shape is not None and arr.shape != tuple(shape):
        raise ShapeError(field, f"expected shape {tuple(shape)}, got {arr.shape}")
    if np.isnan(arr).any():
        raise NonFiniteError(field, "contains NaN")
    if not allow_inf and np.isinf(arr).any():
        raise NonFiniteError(field, "contains infinity")
    return arr


def as_weight_matrix(field: str, value: object, n: int, *, definite: bool, tol: float = 1e-12) -> np.ndarray:
    """Return a symmetric weight matrix of size ``n``, checked for (semi-)definiteness.

    A 1-D input of length ``n`` is read as the diagonal.

    Parameters
    ----------
    field : str
        Name used in the error message.
    value : (n,) or (n, n) array_like
        The diagonal, or the matrix.
    n : int
        Required size.
    definite : bool
        ``True`` requires positive definiteness (``R`` of (2.13)), ``False`` positive
        semi-definiteness (``Q`` and ``P`` of (2.13)).
    tol : float
        Eigenvalue tolerance, relative to the largest entry (at least 1).
    """
    arr = as_array(field, value)
    if arr.ndim == 1:
        if arr.shape != (n,):
            raise ShapeError(field, f"expected a diagonal of length {n}, got {arr.shape}")
        arr = np.diag(arr)
    if arr.shape != (n, n):
        raise ShapeError(field, f"expected shape ({n}, {n}), got {arr.shape}")
    scale = max(1.0, float(np.max(np.abs(arr))))
    if not np.allclose(arr, arr.T, atol=1e-12 * scale, rtol=0.0):
        raise NotPSDError(field, "is not symmetric")
    eig_min = float(np.linalg.eigvalsh(arr).min())
    if definite and eig_min <= tol * scale:
        raise NotPSDError(field, f"must be positive definite (smallest eigenvalue {eig_min:.3g})")
    if not definite and eig_min < -tol * scale:
        raise NotPSDError(field, f"must be positive semi-definite (smallest eigenvalue {eig_min:.3g})")
    return 0.5 * (arr + arr.T)


def check_positive(field: str, value: float, *, allow_zero: bool = False) -> float:
    """Return ``value`` as a float, requiring it to be finite and > 0 (or >= 0).

    Parameters
    ----------
    field : str
        Name used in the error message.
    value : float
        The number to check.
    allow_zero : bool
        Accept 0.
    """
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(field, f"must be a number, got {value!r}") from None
    if not np.isfinite(v):
        raise NonFiniteError(field, f"must be finite, got {v}")
    if v < 0.0 or (v == 0.0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise InputError(field, f"must be {bound}, got {v}")
    return v


def check_names(field: str, values: Sequence[str], allowed: Sequence[str]) -> None:
    """Raise :class:`~bilateral.errors.InputError` if an entry of ``values`` is not one of ``allowed``.

    Parameters
    ----------
    field : str
        Name used in the error message.
    values : sequence of str
        The names to check.
    allowed : sequence of str
        The accepted names.
    """
    for v in values:
        if v not in allowed:
            raise InputError(field, f"unknown value {v!r}; expected one of {list(allowed)}")


def check_integer_multiple(field: str, period: float, step: float) -> int:
    """Number of integration steps per control period; raise unless ``period`` is an integer multiple of ``step``.

    Parameters
    ----------
    field : str
        The integration-step key, named in the error message.
    period : float
        Control period [s].
    step : float
        Integration step [s].
    """
    ratio = period / step
    n = round(ratio)
    if ratio < 1.0 - 1e-9:
        raise ConfigError(
            field,
            f"the control period {period:g} s is shorter than the integration step {step:g} s: "
            f"lower {field} or lengthen the period",
        )
    if n < 1 or abs(ratio - n) > 1e-9 * max(1.0, ratio):
        raise ConfigError(
            field,
            f"the control period {period:g} s is not an integer multiple of the "
            f"integration step {step:g} s (ratio {ratio:.6g})",
        )
    return int(n)


_FLOAT = np.dtype(float)


def check_observation(value: object, n: int, names: Sequence[str] | None = None) -> np.ndarray:
    """A controller's observation as a float array ``(n,)``, checked once per step.

    Raises :class:`~bilateral.errors.InputError` (not numbers), :class:`~bilateral.errors.ShapeError`
    (another shape) or :class:`~bilateral.errors.NonFiniteError` naming ``observation[i]`` (and
    ``names[i]``) for a NaN or infinite entry.

    Parameters
    ----------
    value : array_like
        The observation.
    n : int
        Its length.
    names : sequence of str, optional
        The entries' names, for the messages.
    """
    if type(value) is np.ndarray and value.dtype == _FLOAT and value.shape == (n,):
        x = value  # (the common case, without the conversion's cost)
    else:
        try:
            x = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise InputError("observation", f"expected a ({n},) array of numbers, got {type(value).__name__}") from None
        if x.shape != (n,):
            raise ShapeError("observation", f"expected shape ({n},), got {x.shape}")
    if not all(map(math.isfinite, x.tolist())):
        i = int(np.flatnonzero(~np.isfinite(x))[0])
        label = f"observation[{i}]" + (f" ({names[i]})" if names is not None else "")
        raise NonFiniteError(label, f"is {x[i]}")
    return x
