"""Optimisers shared by every estimator: exponentiated gradient (paper 000, Algorithm 1) and L-BFGS.

Both minimise ``fun(w) -> (loss, grad)`` and keep the same per-iteration history, a list of dicts with
keys ``iteration`` (0 for the start point), ``loss``, ``grad_norm``, ``step``, ``seconds`` (wall time
since the start) and ``diverged`` (how many evaluations since the previous record fell outside the
objective's domain and were backed off).

An objective may be infinite where a parameter leaves its domain (the MaxEnt partition function
diverges, so the negative log-likelihood is +inf there): ``fun`` may return ``inf`` or NaN or raise
:class:`hioc.DivergenceError`, and both optimisers then back off the step instead of failing. A
trial point where ``fun`` raises :class:`hioc.ConvergenceError` (the soft values are too close to
divergence to compute) is backed off the same way; at the starting weights either error is raised
again, naming the weights and what to change.

Both call ``callback(w, record)`` with every record (the start included); a callback that returns
True stops the optimisation there (``stopped=True``, ``converged=False``, history kept).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import minimize

from hioc._progress import progress_bar
from hioc._validation import check_param
from hioc.checkpoint import claim_stage
from hioc.errors import ConvergenceError, DivergenceError, InvalidParameterError

__all__ = ["OptimizeResult", "exponentiated_gradient", "lbfgs"]

Objective = Callable[[np.ndarray], tuple[float, np.ndarray]]


@dataclass
class OptimizeResult:
    """Outcome of an optimisation.

    Attributes
    ----------
    x : array, shape (d,)
        The best parameters found.
    loss : float
        The objective at ``x``.
    converged : bool
        Whether the stopping tolerance was met (rather than the iteration limit).
    message : str
    history : list of dict
        One record per accepted iteration (see the module docstring).
    stopped : bool
        Whether the callback stopped the optimisation.
    """

    x: np.ndarray
    loss: float
    converged: bool
    message: str
    history: list[dict[str, Any]] = field(default_factory=list)
    stopped: bool = False


Callback = Callable[[np.ndarray, dict[str, Any]], Any]
_STOPPED = "stopped by the callback"


def _safe(fun: Objective, w: np.ndarray) -> tuple[float, np.ndarray]:
    """Evaluate ``fun`` at a trial point, mapping divergence, soft values too close to divergence
    to compute (ConvergenceError) and non-finite values to ``(inf, nan gradient)``: the line
    searches back off such a step."""
    try:
        loss, grad = fun(w)
    except (DivergenceError, ConvergenceError):
        return np.inf, np.full_like(w, np.nan)
    loss = float(loss)
    grad = np.asarray(grad, dtype=np.float64)
    if not np.isfinite(loss) or not np.all(np.isfinite(grad)):
        return np.inf, np.full_like(w, np.nan)
    return loss, grad


def _start(fun: Objective, w: np.ndarray) -> tuple[float, np.ndarray]:
    """Evaluate ``fun`` at the starting weights: unlike a trial step, a failure here raises."""
    where = np.array2string(np.asarray(w), precision=4, threshold=8)
    try:
        loss, grad = fun(w)
    except ConvergenceError as exc:
        raise ConvergenceError(
            f"the objective cannot be evaluated at the starting weights w0 = {where}: {exc} "
            "Start from larger cost weights (further from divergence) or use a finite horizon."
        ) from exc
    except DivergenceError as exc:
        raise DivergenceError(
            f"the objective is infinite at the starting weights w0 = {where}: {exc} Start from "
            "larger cost weights or use a finite horizon."
        ) from exc
    loss, grad = _safe(lambda _w: (loss, grad), w)
    if not np.isfinite(loss):
        raise DivergenceError(
            f"the objective is infinite at the starting weights w0 = {where}; start from larger "
            "cost weights or use a finite horizon."
        )
    return loss, grad


def exponentiated_gradient(
    fun: Objective,
    w0: Any,
    *,
    step: float = 0.1,
    max_iter: int = 200,
    tol: float = 1e-7,
    positive: Any = None,
    max_backtracks: int = 40,
    progress: bool = False,
    desc: str = "exponentiated gradient",
    callback: Callback | None = None,
    line_search: bool = True,
) -> OptimizeResult:
    """Minimise ``fun`` by exponentiated gradient descent (paper 000, Algorithm 1).

    Positive coordinates are updated multiplicatively, ``w <- w * exp(-step * g)``, i.e. gradient
    steps on ``log w``-parameters with the gradient taken in ``w`` as in Algorithm 1; they stay strictly
    positive, so costs built from positive features stay positive and Dijkstra stays valid.
    Coordinates marked ``False`` in ``positive`` (for example value-feature weights that may be
    negative) take plain gradient steps ``w <- w - step * g``.

    The step adapts: a step that raises the loss, or leaves the objective's domain (infinite loss,
    divergence), is halved and retried; an accepted step grows the next one by 1.2. The record of
    the accepted step counts the tries outside the domain in ``diverged``.

    Parameters
    ----------
    fun : callable ``w -> (loss, grad)``
    w0 : array, shape (d,)
        Start; its positive coordinates must be > 0.
    step : float
        Initial step size alpha.
    max_iter : int
        Maximum number of accepted iterations.
    tol : float
        Stop when the relative decrease of the loss falls below ``tol``.
    positive : array of bool, shape (d,), optional
        Which coordinates are kept positive (default: all).
    callback : callable ``(w, record) -> bool | None``, optional
        Called with every accepted iterate (a copy) and its history record, the start included;
        returning True stops the optimisation there.
    line_search : bool
        False takes Algorithm 1's update literally with one fixed step ``alpha_k = step``: every
        step is accepted (the loss may rise), the step never changes, and the run stops at
        ``max_iter``, at a relative change below ``tol``, where the loss becomes infinite, or
        when the callback says so; the result's ``x`` is then the last iterate, not necessarily
        the best.
    """
    w = np.array(w0, dtype=np.float64)
    if w.ndim != 1:
        raise InvalidParameterError(f"w0 must be a 1-D array; got shape {w.shape}.")
    check_param("exponentiated_gradient", "step", step, float, 0.0, None)
    check_param("exponentiated_gradient", "max_iter", max_iter, int, 1, None, closed="left")
    check_param("exponentiated_gradient", "tol", tol, float, 0.0, None, closed="left")
    pos = np.ones(w.size, dtype=bool) if positive is None else np.asarray(positive, dtype=bool)
    if pos.shape != w.shape:
        raise InvalidParameterError(f"positive must have shape {w.shape}; got {pos.shape}.")
    if np.any(w[pos] <= 0):
        raise InvalidParameterError(
            "exponentiated gradient needs strictly positive starting weights where positive=True; "
            f"got min {w[pos].min():.3g}. Start from ones or a positive L-BFGS solution."
        )
    hooks = _hooks(callback)
    state = None if hooks is None else hooks.resume("eg")
    if state is not None and state["done"]:
        return _stored_result(state)
    t0 = time.perf_counter()
    if state is None:
        loss, grad = _start(fun, w)
        history = [_record(0, loss, grad, 0.0, t0)]
        if hooks is not None:
            hooks.save("eg", w, loss, grad, step, history)
        if callback is not None and callback(w.copy(), history[-1]):
            return OptimizeResult(w, loss, False, _STOPPED, history, stopped=True)
    else:  # continue from the checkpoint: the state after its last record, exactly
        w, loss, grad = state["x"].copy(), state["loss"], state["grad"].copy()
        step, history = float(state["step"]), state["history"]
        t0 -= history[-1]["seconds"]
        if len(history) >= 2 and history[-1]["iteration"] > 0:
            change = history[-2]["loss"] - history[-1]["loss"]
            if (abs(change) if not line_search else change) <= tol * max(1.0, abs(loss)):
                result = OptimizeResult(w, loss, True, "relative decrease below tol", history)
                hooks.finish("eg", result, grad)  # type: ignore[union-attr]
                return result
    first = history[-1]["iteration"] + 1
    converged, message, stopped = False, "iteration limit reached", False
    bar = progress_bar(total=max_iter, desc=desc, enabled=progress)
    bar.update(first - 1)
    for it in range(first, max_iter + 1):
        if not line_search:
            trial = np.where(pos, w * np.exp(-np.clip(step * grad, -50, 50)), w - step * grad)
            new_loss, new_grad = _safe(fun, trial)
            if not np.isfinite(new_loss):
                message = "the loss became infinite (fixed step, no line search)"
                break
            change = abs(loss - new_loss)
            w, loss, grad = trial, new_loss, new_grad
            history.append(_record(it, loss, grad, step, t0))
            if hooks is not None:
                hooks.save("eg", w, loss, grad, step, history)
            bar.update(1)
            bar.set_postfix(loss=f"{loss:.6g}")
            if callback is not None and callback(w.copy(), history[-1]):
                converged, message, stopped = False, _STOPPED, True
                break
            if change <= tol * max(1.0, abs(loss)):
                converged, message = True, "relative change below tol"
                break
            continue
        diverged = 0
        for _ in range(max_backtracks):
            trial = np.where(pos, w * np.exp(-np.clip(step * grad, -50, 50)), w - step * grad)
            new_loss, new_grad = _safe(fun, trial)
            if new_loss <= loss:
                break
            diverged += new_loss == np.inf
            step *= 0.5
        else:
            # Stalled, not converged: not even a tiny step lowers the loss (a kink, or noise).
            converged, message = False, "no step decreases the loss (step underflow)"
            break
        decrease = loss - new_loss
        w, loss, grad = trial, new_loss, new_grad
        history.append(_record(it, loss, grad, step, t0, diverged))
        if hooks is not None:  # the state the next iteration starts from (its step grown by 1.2)
            hooks.save("eg", w, loss, grad, step * 1.2, history)
        bar.update(1)
        bar.set_postfix(loss=f"{loss:.6g}")
        if callback is not None and callback(w.copy(), history[-1]):
            converged, message, stopped = False, _STOPPED, True
            break
        step *= 1.2
        if decrease <= tol * max(1.0, abs(loss)):
            converged, message = True, "relative decrease below tol"
            break
    bar.close()
    result = OptimizeResult(w, loss, converged, message, history, stopped=stopped)
    if hooks is not None and not stopped:  # a stopped stage stays resumable from its last record
        hooks.finish("eg", result, grad)
    return result


def lbfgs(
    fun: Objective,
    w0: Any,
    *,
    bounds: Any = None,
    max_iter: int = 200,
    tol: float = 1e-7,
    progress: bool = False,
    desc: str = "L-BFGS",
    callback: Callback | None = None,
    max_restarts: int = 20,
) -> OptimizeResult:
    """Minimise ``fun`` with scipy's L-BFGS-B.

    A quasi-Newton step can land outside the objective's domain (where ``fun`` is infinite). The
    line search is then shown a finite loss above every loss seen so far (with a zero gradient),
    so it cuts the step back, as it cannot interpolate ``inf``. If a run still ends right after
    such a step, it is restarted from the best point found with its curvature memory cleared, up
    to ``max_restarts`` times and while the restarts lower the loss; the message says how many
    restarts there were. ``diverged`` in the records counts the evaluations outside the domain.

    Parameters
    ----------
    fun : callable ``w -> (loss, grad)``
        May return ``inf`` (or raise DivergenceError) outside its domain; the line search backs off
        (it sees ``inf``, a loss above any finite one) and the next record counts those evaluations
        in ``diverged``. The result is the best point evaluated, never a point outside the domain.
    w0 : array, shape (d,)
    bounds : sequence of (low, high) pairs, optional
        Box constraints, e.g. ``[(1e-6, None)] * d`` to keep weights positive.
    max_iter : int
    tol : float
        Relative tolerance on the loss (scipy's ``ftol``); the gradient tolerance is ``tol`` too.
    callback : callable ``(w, record) -> bool | None``, optional
        Called with every iterate (a copy) and its history record, the start included; returning
        True stops the optimisation there.
    max_restarts : int
        Restarts after a run that ended on a step outside the domain.
    """
    w0 = np.array(w0, dtype=np.float64)
    check_param("lbfgs", "max_iter", max_iter, int, 1, None, closed="left")
    check_param("lbfgs", "tol", tol, float, 0.0, None, closed="left")
    check_param("lbfgs", "max_restarts", max_restarts, int, 0, None, closed="left")
    hooks = _hooks(callback)
    state = None if hooks is None else hooks.resume("lbfgs")
    if state is not None and state["done"]:
        return _stored_result(state)
    t0 = time.perf_counter()
    history: list[dict[str, Any]] = []
    best = {"x": w0, "loss": np.inf, "grad": np.full_like(w0, np.nan)}
    diverged = [0]  # evaluations outside the domain since the last record
    stopped = [False]

    worst = [-np.inf]  # the highest finite loss seen

    def wrapped(w: np.ndarray) -> tuple[float, np.ndarray]:
        loss, grad = _safe(fun, w)
        if loss < best["loss"]:
            best.update(x=w.copy(), loss=loss, grad=grad)
        if not np.isfinite(loss):
            # Outside the domain. scipy's line search cannot interpolate an infinite value (it
            # shrinks the step to nothing and stops), so it is shown a finite loss above every
            # loss seen: the sufficient-decrease test fails and the step is cut back properly.
            diverged[0] += 1
            return worst[0] + 1.0 + abs(worst[0]), np.zeros_like(w)
        worst[0] = max(worst[0], loss)
        return loss, grad

    bar = progress_bar(total=max_iter, desc=desc, enabled=progress)
    if state is not None:
        # Continue from the checkpoint: scipy keeps L-BFGS-B's curvature memory to itself, so the
        # stage restarts from the checkpointed iterate with an empty memory.
        w0, history = state["x"].copy(), state["history"]
        t0 -= history[-1]["seconds"]
        bar.update(len(history) - 1)
    initial, g0 = _start(fun, w0)
    best.update(x=w0.copy(), loss=initial, grad=g0)
    worst[0] = initial
    if state is None:
        history.append(_record(0, initial, g0, None, t0))
        if hooks is not None:
            hooks.save("lbfgs", w0, initial, g0, None, history)
        if callback is not None and callback(w0.copy(), history[-1]):
            bar.close()
            return OptimizeResult(w0, float(initial), False, _STOPPED, history, stopped=True)
    elif len(history) - 1 >= max_iter:
        bar.close()
        result = OptimizeResult(w0, float(initial), False, "iteration limit reached", history)
        hooks.finish("lbfgs", result, g0)  # type: ignore[union-attr]
        return result

    def on_iterate(intermediate_result: Any) -> None:  # scipy passes the iterate under this name
        record = _record(len(history), intermediate_result.fun, best["grad"], None, t0, diverged[0])
        history.append(record)
        diverged[0] = 0
        if hooks is not None:
            hooks.save(
                "lbfgs", np.array(intermediate_result.x, dtype=np.float64),
                intermediate_result.fun, best["grad"], None, history,
            )  # fmt: skip
        bar.update(1)
        bar.set_postfix(loss=f"{best['loss']:.6g}")
        if callback is not None and callback(
            np.array(intermediate_result.x, dtype=np.float64), record
        ):
            stopped[0] = True
            raise StopIteration  # scipy >= 1.11 ends the minimisation at this iterate

    start, restarts = w0, 0
    while True:
        before, n_records = best["loss"], len(history)
        res = minimize(
            wrapped,
            start,
            jac=True,
            method="L-BFGS-B",
            bounds=bounds,
            callback=on_iterate,
            options={
                "maxiter": min(max_iter - (len(history) - 1), 2**31 - 1),  # scipy's C int
                "ftol": tol,
                "gtol": tol,
            },
        )
        # Did the run's last iteration step outside the domain? (scipy may record the iterate
        # after the failed trial, so look at the last record of this run too.)
        last = history[-1]["diverged"] if len(history) > n_records else 0
        if stopped[0] or diverged[0] + last == 0 or restarts >= max_restarts:
            break  # ended normally (or by the callback), not on a step outside the domain
        if len(history) - 1 >= max_iter:
            break
        if restarts and before - best["loss"] <= tol * max(1.0, abs(best["loss"])):
            break  # the last restart gained nothing: the minimum is at the domain's edge
        start, restarts = best["x"], restarts + 1
    bar.close()
    if stopped[0]:
        return OptimizeResult(
            best["x"], float(best["loss"]), False, _STOPPED, history, stopped=True
        )
    message = str(res.message)
    if restarts:
        message += f" (after {restarts} restart(s) from steps outside the objective's domain)"
    result = OptimizeResult(best["x"], float(best["loss"]), bool(res.success), message, history)
    if hooks is not None:
        hooks.finish("lbfgs", result, best["grad"])
    return result


def _hooks(callback: Any) -> Any:
    """The checkpoint hooks of the stage running (a :class:`hioc.checkpoint.StageCheckpoint`
    inside ``fit(..., checkpoint=...)``), or None."""
    return claim_stage()


def _stored_result(state: dict[str, Any]) -> OptimizeResult:
    """A stage a checkpoint holds as finished: its result, without evaluating anything."""
    return OptimizeResult(
        state["x"].copy(), float(state["loss"]), bool(state["converged"]), str(state["message"]),
        state["history"], stopped=bool(state["stopped"]),
    )  # fmt: skip


def _record(
    it: int, loss: float, grad: np.ndarray, step: float | None, t0: float, diverged: int = 0
) -> dict[str, Any]:
    return {
        "iteration": it,
        "loss": float(loss),
        "grad_norm": float(np.linalg.norm(grad)),
        "step": None if step is None else float(step),  # None: the line search chose it (L-BFGS)
        "seconds": time.perf_counter() - t0,
        "diverged": int(diverged),
    }
