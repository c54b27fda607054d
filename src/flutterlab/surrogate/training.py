"""Accuracy-convergence training of a surrogate (thesis Algorithm 1, inner loop of Algorithm 2).

Starting from an (optionally empty) training set, each iteration

1. draws ``n_increment`` new Latin-hypercube points in the prior box (Eq. 4.12),
2. runs the high-fidelity model on them (``run_batch``),
3. refits the surrogate on all training runs,
4. computes the accuracy ``A_i = RRMS`` of the surrogate on a fixed set of
   validation ("comparison") runs drawn once, by LHS, at the start, and
5. stops when ``|A_i - A_{i-1}| <= accuracy`` (``i >= 2``), or when the training
   set reaches ``max_train`` runs, or when cancelled.

``RRMS = sqrt( sum (f_hat - f)^2 / sum f^2 )`` over every validation run and
output where both are finite (:func:`~flutterlab.surrogate.kriging.rrms`), a
fraction, so ``accuracy=0.01`` is the thesis' "A = 1 %".  The mean predictive
standard deviation over the validation runs (per output) is the ``sigma_i`` that
Algorithm 2 (PIDB) uses as width parameter.

:func:`iter_training` yields a :class:`TrainingState` after every iteration
(for apps that step through it); :func:`train_surrogate` runs it to the end
and returns a :class:`TrainingResult`.

``run_batch(thetas) -> features`` takes an ``(n, d)`` array and returns an
``(n, p)`` array (NaN rows for failed runs are allowed, see ``nan_policy`` of
the surrogate); typically it maps a continuation over an executor and turns
each branch into features.  The first call carries the validation runs and the
first training increment together, so an executor can run them in parallel.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Callable, Iterator

import numpy as np
from sklearn.base import clone

from .._cancel import is_cancelled
from ..errors import ParameterError, ShapeError
from ..sampling import as_generator, check_box, latin_hypercube
from .kriging import MultiOutputKriging, rrms

__all__ = ["TrainingState", "TrainingResult", "iter_training", "train_surrogate"]


@dataclass
class TrainingState:
    """Snapshot after one iteration of the convergence loop."""

    iteration: int
    n_train: int
    rrms: float
    conv: float  # |A_i - A_{i-1}|, NaN at the first iteration
    mean_std: np.ndarray  # (p,) mean predictive std over validation runs, output units
    surrogate: object
    done: bool
    status: str  # "running", "converged", "max_train", "cancelled"


@dataclass
class TrainingResult:
    """Outcome of :func:`train_surrogate`.

    ``history`` lists ``(n_train, rrms)`` per iteration; ``mean_std`` is the
    per-output mean predictive std of the final surrogate on the validation runs.
    """

    surrogate: object
    history: list
    mean_std: np.ndarray
    X_train: np.ndarray
    Y_train: np.ndarray
    X_val: np.ndarray
    Y_val: np.ndarray
    converged: bool
    status: str
    message: str
    states: list = field(default_factory=list, repr=False)

    @property
    def mean_std_overall(self) -> float:
        """Mean of :attr:`mean_std` over the outputs (NaN-ignoring)."""
        return float(np.nanmean(self.mean_std)) if self.mean_std.size else float("nan")

    @property
    def n_runs(self) -> int:
        """High-fidelity runs spent (training + validation)."""
        return int(self.X_train.shape[0] + self.X_val.shape[0])




def _call(run_batch, X, d):
    Y = np.asarray(run_batch(np.asarray(X, dtype=float)), dtype=float)
    if Y.ndim == 1:
        Y = Y[:, None]
    if Y.ndim != 2 or Y.shape[0] != X.shape[0]:
        raise ShapeError(f"run_batch must return an array of shape ({X.shape[0]}, p), got {Y.shape}")
    return Y


def iter_training(
    run_batch: Callable[[np.ndarray], np.ndarray],
    lower,
    upper,
    n_increment: int,
    *,
    n_validation: int | None = None,
    accuracy: float = 0.01,
    max_train: int | None = None,
    surrogate=None,
    X_init=None,
    Y_init=None,
    X_val=None,
    Y_val=None,
    rng=None,
    cancel=None,
) -> Iterator[TrainingState]:
    """Generator form of :func:`train_surrogate`; yields a state per iteration.

    After the generator is exhausted its return value (``StopIteration.value``)
    is the :class:`TrainingResult`.
    """
    lo, hi = check_box(lower, upper)
    d = lo.size
    if isinstance(n_increment, bool) or not isinstance(n_increment, (int, np.integer)) or n_increment < 1:
        raise ParameterError(f"parameter 'n_increment' must be a positive integer, got {n_increment!r}")
    if not (np.isfinite(accuracy) and accuracy >= 0):
        raise ParameterError(f"parameter 'accuracy' must be finite and >= 0, got {accuracy!r}")
    if max_train is None:
        max_train = 20 * int(n_increment)
    if max_train < n_increment:
        raise ParameterError(f"parameter 'max_train' must be >= n_increment, got {max_train!r}")
    gen = as_generator(rng)
    template = surrogate if surrogate is not None else MultiOutputKriging(
        bounds=np.vstack([lo, hi]), random_state=int(gen.integers(0, 2**31 - 1))
    )

    # Existing data (e.g. retained from an earlier iteration of Algorithm 2).
    if X_init is not None:
        Xt = np.asarray(X_init, dtype=float).reshape(-1, d)
        Yt = np.asarray(Y_init, dtype=float)
        Yt = Yt[:, None] if Yt.ndim == 1 else Yt
        if Yt.shape[0] != Xt.shape[0]:
            raise ShapeError("X_init and Y_init must have the same number of rows")
    else:
        Xt, Yt = np.empty((0, d)), None

    new_X = latin_hypercube(lo, hi, int(n_increment), gen)
    if X_val is not None:
        Xv = np.asarray(X_val, dtype=float).reshape(-1, d)
        if Y_val is None:
            Yv = _call(run_batch, Xv, d)
            Yn = _call(run_batch, new_X, d)
        else:
            Yv = np.asarray(Y_val, dtype=float)
            Yv = Yv[:, None] if Yv.ndim == 1 else Yv
            Yn = _call(run_batch, new_X, d)
    else:
        nv = int(n_increment if n_validation is None else n_validation)
        if nv < 1:
            raise ParameterError(f"parameter 'n_validation' must be >= 1, got {n_validation!r}")
        Xv = latin_hypercube(lo, hi, nv, gen)
        both = _call(run_batch, np.vstack([Xv, new_X]), d)
        Yv, Yn = both[:nv], both[nv:]

    prev = None
    it = 0
    states = []
    status, message = "running", ""
    while True:
        it += 1
        Xt = np.vstack([Xt, new_X])
        Yt = Yn if Yt is None else np.vstack([Yt, Yn])
        model = clone(template).fit(Xt, Yt)
        mean, std = model.predict(Xv, return_std=True)
        mean = mean.reshape(Yv.shape)
        std = std.reshape(Yv.shape)
        A = rrms(Yv, mean)
        conv = abs(A - prev) if prev is not None else float("nan")
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns -> NaN
            mstd = np.nanmean(np.where(np.isfinite(Yv), std, np.nan), axis=0) if Yv.size else np.array([])
        prev = A
        if it >= 2 and np.isfinite(conv) and conv <= accuracy:
            status, message = "converged", f"RRMS changed by {conv:.3g} <= {accuracy:.3g} at {Xt.shape[0]} runs"
        elif Xt.shape[0] + n_increment > max_train:
            status, message = "max_train", f"stopped at max_train={max_train} training runs (RRMS {A:.3g})"
        elif is_cancelled(cancel):
            status, message = "cancelled", f"cancelled after {it} iterations"
        state = TrainingState(it, int(Xt.shape[0]), float(A), float(conv), mstd, model, status != "running", status)
        states.append(state)
        yield state
        if status != "running":
            break
        if is_cancelled(cancel):
            status, message = "cancelled", f"cancelled after {it} iterations"
            break
        new_X = latin_hypercube(lo, hi, int(n_increment), gen)
        Yn = _call(run_batch, new_X, d)

    last = states[-1]
    return TrainingResult(
        surrogate=last.surrogate,
        history=[(s.n_train, s.rrms) for s in states],
        mean_std=last.mean_std,
        X_train=Xt,
        Y_train=Yt,
        X_val=Xv,
        Y_val=Yv,
        converged=status == "converged",
        status=status,
        message=message,
        states=states,
    )


def train_surrogate(
    run_batch: Callable[[np.ndarray], np.ndarray],
    lower,
    upper,
    n_increment: int,
    *,
    n_validation: int | None = None,
    accuracy: float = 0.01,
    max_train: int | None = None,
    surrogate=None,
    X_init=None,
    Y_init=None,
    X_val=None,
    Y_val=None,
    rng=None,
    progress=None,
    cancel=None,
) -> TrainingResult:
    """Grow a training set by LHS increments until the validation RRMS converges.

    Parameters
    ----------
    run_batch : callable ``(n, d) -> (n, p)``
        High-fidelity model over a batch of parameter vectors.
    lower, upper : sequence (d,)
        Prior box.
    n_increment : int
        ``N0``, runs added per iteration.
    n_validation : int, optional
        Size of the fixed validation set (default ``n_increment``); ignored if
        ``X_val`` is given.
    accuracy : float
        ``A``, stop when the RRMS changes by at most this (fraction) between
        consecutive iterations.
    max_train : int, optional
        Cap on training runs (default ``20 * n_increment``); reaching it ends the
        loop with ``status="max_train"``.
    surrogate : estimator, optional
        Template cloned and fitted each iteration (default
        :class:`MultiOutputKriging` over the prior box).
    X_init, Y_init : arrays, optional
        Training runs to start from (data retained from a previous iteration).
    X_val, Y_val : arrays, optional
        Validation runs to use (``Y_val`` computed if omitted).
    rng : Generator or int or None
    progress : callable, optional
        ``progress(fraction, message)`` after each iteration (the package's one progress signature):
        ``fraction`` is the training runs so far over ``max_train`` (without a cap i/(i+1) at
        iteration i; 1 when the loop stops), the
        message names the iteration, runs and validation RRMS.  Use :func:`iter_training` for the
        :class:`TrainingState` of each iteration.
    cancel : callable or threading.Event, optional
        Checked after each iteration; when true the loop stops.

    Returns
    -------
    TrainingResult
    """
    gen = iter_training(
        run_batch,
        lower,
        upper,
        n_increment,
        n_validation=n_validation,
        accuracy=accuracy,
        max_train=max_train,
        surrogate=surrogate,
        X_init=X_init,
        Y_init=Y_init,
        X_val=X_val,
        Y_val=Y_val,
        rng=rng,
        cancel=cancel,
    )
    while True:
        try:
            state = next(gen)
        except StopIteration as stop:
            return stop.value
        if progress is not None:
            frac = 1.0 if state.done else (min(1.0, state.n_train / max(int(max_train), 1)) if max_train
                                           else state.iteration / (state.iteration + 1))
            progress(frac, f"training iteration {state.iteration}: {state.n_train} runs, validation RRMS "
                           f"{state.rrms:.4g} ({state.status})")
