"""Input checks shared by the REPS solvers: each raises a ``ValueError`` naming the problem."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp


def check_epsilon(epsilon: float) -> float:
    """Return ``epsilon`` as a float after checking that it is finite and > 0.

    Raises:
        ValueError: if epsilon is not a finite positive number.
    """
    try:
        value = float(epsilon)
    except (TypeError, ValueError):
        raise ValueError(f"epsilon must be a positive number, got {epsilon!r}") from None
    if not np.isfinite(value) or value <= 0.0:
        raise ValueError(f"epsilon must be finite and > 0, got {value}")
    return value


def check_finite_array(name: str, values: object, ndim: int) -> np.ndarray:
    """Return ``values`` as a float64 array of ``ndim`` dimensions with only finite entries.

    Raises:
        ValueError: on the wrong number of dimensions, NaN or infinite entries.
    """
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimension(s), got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        bad = int(np.count_nonzero(~np.isfinite(array)))
        raise ValueError(f"{name} contains {bad} NaN or infinite value(s)")
    return array


def check_matrix(name: str, matrix: object, n_rows: int) -> np.ndarray | sp.csr_array:
    """Check a (dense or scipy-sparse) 2-D matrix of finite values with ``n_rows`` rows.

    Returns:
        The matrix as float64 (a CSR array when the input was sparse).

    Raises:
        ValueError: on a wrong shape or non-finite entries.
    """
    if sp.issparse(matrix):
        out = sp.csr_array(matrix, dtype=np.float64)
        if not np.all(np.isfinite(out.data)):
            raise ValueError(f"{name} contains NaN or infinite values")
    else:
        out = check_finite_array(name, matrix, 2)
    if out.shape[0] != n_rows:
        raise ValueError(f"{name} has {out.shape[0]} rows, expected {n_rows} (one per sample)")
    return out


def check_sample_weights(sample_weights: object | None, n: int) -> np.ndarray:
    """Return the sampling distribution q (n,), normalised to sum 1 (uniform when None).

    Raises:
        ValueError: if the weights have the wrong shape, are negative, non-finite or all zero.
    """
    if n == 0:
        raise ValueError("no samples: at least one sample is needed")
    if sample_weights is None:
        return np.full(n, 1.0 / n)
    weights = check_finite_array("sample_weights", sample_weights, 1)
    if weights.shape[0] != n:
        raise ValueError(f"sample_weights has {weights.shape[0]} entries, expected {n}")
    return check_distribution("sample_weights", weights, normalise=True)


def check_distribution(
    name: str, values: object, *, normalise: bool = False, atol: float = 1e-8
) -> np.ndarray:
    """Check that ``values`` is a probability distribution (non-negative, finite, sums to 1).

    Args:
        name: the argument's name for error messages.
        values: the candidate distribution (any shape).
        normalise: accept any non-negative weights with a positive sum and rescale them.
        atol: tolerance on the sum when ``normalise`` is False.

    Returns:
        The distribution as a float64 array (normalised to sum 1).

    Raises:
        ValueError: on negative, non-finite entries, or a sum that is not 1 (or not > 0).
    """
    array = np.asarray(values, dtype=np.float64)
    if array.size == 0:
        raise ValueError(f"{name} is empty")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} contains NaN or infinite values")
    if np.any(array < 0):
        raise ValueError(f"{name} has negative entries (min {array.min():g}): not a distribution")
    total = float(array.sum())
    if normalise:
        if total <= 0:
            raise ValueError(f"{name} sums to {total:g}: not a distribution")
        return array / total
    if abs(total - 1.0) > atol:
        raise ValueError(f"{name} sums to {total:.10g}, not 1: not a distribution")
    return array / total


def check_positive(name: str, value: object, *, allow_zero: bool = False) -> float:
    """Return ``value`` as a float after checking that it is finite and > 0 (or >= 0).

    Raises:
        ValueError: naming ``name`` when the value is not a number, not finite or out of range.
    """
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not np.isfinite(number) or number < 0.0 or (number == 0.0 and not allow_zero):
        raise ValueError(f"{name} must be finite and {'>=' if allow_zero else '>'} 0, got {value}")
    return number


def check_log_weights(name: str, log_weights: object, n: int | None = None) -> np.ndarray:
    """Return log-weights (1-D) after checking: no NaN, no +inf, at least one finite entry.

    ``-inf`` (a zero weight) is allowed.

    Raises:
        ValueError: naming ``name``.
    """
    array = np.asarray(log_weights, dtype=np.float64)
    if array.ndim != 1 or (n is not None and array.shape[0] != n):
        want = f"({n},)" if n is not None else "1-D"
        raise ValueError(f"{name} must have shape {want}, got {array.shape}")
    if np.any(np.isnan(array)) or np.any(array == np.inf):
        raise ValueError(f"{name} contains NaN or +infinity")
    if not np.any(np.isfinite(array)):
        raise ValueError(f"{name} has no finite entry: every weight is zero")
    return array


def check_probability_rows(name: str, values: object) -> np.ndarray:
    """Return (N, K) non-negative finite weights whose every row has a positive sum.

    Rows need not be normalised (a sampler scales each draw by its row's total).

    Raises:
        ValueError: naming ``name`` and the fault (NaN, a negative entry, an all-zero row).
    """
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] == 0:
        raise ValueError(f"{name} must have shape (N, K) with K >= 1, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} contains NaN or infinite values")
    if np.any(array < 0):
        raise ValueError(f"{name} has negative entries (min {array.min():g})")
    if array.shape[0] and not np.all(array.sum(axis=1) > 0):
        raise ValueError(f"{name} has a row of zeros: not a distribution")
    return array
