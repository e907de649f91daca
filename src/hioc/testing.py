"""The contract test every hioc estimator passes (as scikit-learn's ``check_estimator``).

:func:`check_estimator` takes an unfitted estimator with small settings and a small dataset its
``fit`` accepts, and checks the contract of :class:`hioc.estimators.base.Estimator` (see
``docs``/CONTRACT): ``__init__`` only stores, parameters round-trip, unfitted use raises, ``fit``
returns ``self`` with the common fitted attributes and history, the callback sees every record and
can stop the fit, ``score`` is the mean log-likelihood, save / load round-trips exactly and refuses
damaged files, every constrained parameter is validated with the one message format, and two fits
of the same data are bit-identical.

A failed check raises ``AssertionError`` naming the estimator and the broken rule.
"""

from __future__ import annotations

import re
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from hioc._io import load_model, save_model
from hioc._validation import validate_parameter
from hioc.errors import HiocError, InvalidParameterError, NotFittedError
from hioc.estimators.base import HISTORY_KEYS, Estimator, same_param

__all__ = ["check_estimator"]

COMMON_FITTED = ("weights_", "loss_", "history_", "n_iter_", "converged_", "n_features_in_")


class _Invalid:
    """A value no constraint accepts."""

    def __repr__(self) -> str:
        return "<invalid value>"


# Tried in order; the first that a parameter's constraints reject is used (plus _Invalid()).
_CANDIDATES: tuple[Any, ...] = (float("nan"), -1.0, -1, "not-a-valid-option", [[1.5, "x"]], 1.5)


def _fail(estimator: Any, message: str) -> None:
    raise AssertionError(f"check_estimator({type(estimator).__name__}): {message}")


def _check(ok: Any, estimator: Any, message: str) -> None:
    if not ok:
        _fail(estimator, message)


def _raises(error: type[BaseException], fn: Any, estimator: Any, what: str) -> BaseException:
    try:
        fn()
    except error as exc:
        return exc
    except Exception as exc:  # the wrong kind of error is a failure, with its type named
        _fail(estimator, f"{what} raised {type(exc).__name__}({exc}) instead of {error.__name__}")
    _fail(estimator, f"{what} did not raise {error.__name__}")
    raise AssertionError  # unreachable


def check_estimator(estimator: Estimator, data: Any) -> None:
    """Check that ``estimator`` follows the hioc estimator contract on ``data``.

    Parameters
    ----------
    estimator : Estimator
        An unfitted instance with small settings (it is cloned, never fitted itself).
    data : sequence
        A small dataset its ``fit`` accepts (``len(data)`` demonstrations).

    Raises
    ------
    AssertionError
        Naming the first rule the estimator breaks.
    """
    cls = type(estimator)
    name = cls.__name__
    _check(isinstance(estimator, Estimator), estimator, "is not a hioc.estimators.base.Estimator")
    params = estimator.get_params()

    # __init__ stores its arguments unchanged, and nothing else.
    fresh = cls(**params)
    _check(
        sorted(vars(fresh)) == sorted(params),
        estimator,
        f"__init__ must store exactly its parameters; it stored {sorted(vars(fresh))}",
    )
    for k, v in params.items():
        _check(getattr(fresh, k) is v, estimator, f"__init__ changed parameter {k!r}")
    _check(repr(cls()) == f"{name}()", estimator, f"repr of a default instance is {repr(cls())!r}")

    # get_params / set_params round trip; unknown names refused.
    other = cls()
    _check(other.set_params(**params) is other, estimator, "set_params must return self")
    _check(
        all(same_param(other.get_params()[k], v) for k, v in params.items()),
        estimator,
        "set_params(**get_params()) does not give back the same parameters",
    )
    _raises(
        InvalidParameterError,
        lambda: cls().set_params(no_such_parameter=1),
        estimator,
        "set_params(no_such_parameter=1)",
    )

    # Unfitted use raises NotFittedError.
    with tempfile.TemporaryDirectory() as tmp:
        for what, fn in (
            ("log_likelihood", lambda: cls(**params).log_likelihood(data)),
            ("score", lambda: cls(**params).score(data)),
            ("save", lambda: cls(**params).save(Path(tmp) / "unfitted")),
        ):
            _raises(NotFittedError, fn, estimator, f"{what} before fit")

    # fit returns self, with the common fitted attributes; parameters untouched.
    model = cls(**params)
    before = set(vars(model))
    _check(model.fit(data) is model, estimator, "fit must return self")
    _check(
        all(same_param(model.get_params()[k], v) for k, v in params.items()),
        estimator,
        "fit changed a parameter",
    )
    new = sorted(k for k in set(vars(model)) - before if not k.startswith("_"))
    _check(
        all(k.endswith("_") for k in new),
        estimator,
        f"fitted attributes must end in '_'; got {[k for k in new if not k.endswith('_')]}",
    )
    missing = [k for k in COMMON_FITTED if k not in vars(model)]
    _check(not missing, estimator, f"fit did not set {missing}")
    _check_fitted_attributes(model)

    # log_likelihood has one entry per demonstration; score is its mean.
    ll = np.asarray(model.log_likelihood(data))
    n = len(data) if hasattr(data, "__len__") else ll.size
    _check(ll.shape == (n,), estimator, f"log_likelihood has shape {ll.shape}, not ({n},)")
    _check(np.all(np.isfinite(ll)), estimator, "log_likelihood of the training data is not finite")
    score = model.score(data)
    _check(
        isinstance(score, float) and score == float(np.mean(ll)),
        estimator,
        f"score {score!r} is not mean(log_likelihood) = {float(np.mean(ll))!r}",
    )
    # loss_ = mean NLL per demonstration + 0.5 l2 ||w||^2 (the same meaning of l2 everywhere).
    l2 = float(params.get("l2", 0.0) or 0.0)
    expected = -score + 0.5 * l2 * float(model.weights_ @ model.weights_)
    _check(
        np.isclose(model.loss_, expected, rtol=1e-6, atol=1e-9),
        estimator,
        f"loss_ {model.loss_!r} is not -score + 0.5 * l2 * |w|^2 = {expected!r}",
    )

    _check_callback(estimator, cls, params, data, model)
    _check_files(estimator, cls, model, data, ll)
    _check_parameter_validation(estimator, cls, params, data)

    # Two fits with the same data are bit-identical.
    again = cls(**params).fit(data)
    _check(
        again.weights_.tobytes() == model.weights_.tobytes()
        and again.loss_ == model.loss_
        and [r["loss"] for r in again.history_] == [r["loss"] for r in model.history_],
        estimator,
        "two fits of the same data differ",
    )


def _check_fitted_attributes(model: Any) -> None:
    w = model.weights_
    _check(
        isinstance(w, np.ndarray) and w.ndim == 1 and w.dtype == np.float64,
        model,
        f"weights_ must be a 1-D float64 array; got {type(w).__name__} {getattr(w, 'shape', '')}",
    )
    _check(np.all(np.isfinite(w)), model, "weights_ is not finite")
    _check(
        isinstance(model.n_features_in_, int) and model.n_features_in_ == w.size,
        model,
        f"n_features_in_ {model.n_features_in_!r} is not len(weights_) = {w.size}",
    )
    _check(
        isinstance(model.loss_, float) and np.isfinite(model.loss_),
        model,
        f"loss_ must be a finite float; got {model.loss_!r}",
    )
    _check(isinstance(model.converged_, bool), model, "converged_ must be a bool")
    history = model.history_
    _check(isinstance(history, list) and history, model, "history_ must be a non-empty list")
    for i, record in enumerate(history):
        missing = [k for k in HISTORY_KEYS if k not in record]
        _check(not missing, model, f"history_[{i}] lacks {missing}")
        _check(isinstance(record["stage"], str), model, f"history_[{i}]['stage'] is not a str")
    _check(history[0]["iteration"] == 0, model, "history_[0] must be the start (iteration 0)")
    counted = sum(1 for r in history if r["iteration"] > 0)
    _check(
        model.n_iter_ == counted,
        model,
        f"n_iter_ {model.n_iter_} is not the number of records with iteration > 0 ({counted})",
    )


def _check_callback(estimator: Any, cls: type, params: dict, data: Any, fitted: Any) -> None:
    seen: list[dict[str, Any]] = []
    weights_seen: list[bool] = []

    def watch(est: Any, record: dict[str, Any]) -> None:
        seen.append(record)
        weights_seen.append(isinstance(getattr(est, "weights_", None), np.ndarray))

    model = cls(**params).fit(data, callback=watch)
    _check(
        seen == model.history_,
        estimator,
        f"the callback saw {len(seen)} records, history_ has {len(model.history_)} (must be "
        "called once with every record)",
    )
    _check(all(weights_seen), estimator, "estimator.weights_ is not the iterate in the callback")
    _check(
        model.weights_.tobytes() == fitted.weights_.tobytes(),
        estimator,
        "a callback that returns None changed the fit",
    )
    stop_at = min(2, len(fitted.history_))
    calls = []

    def stop(est: Any, record: dict[str, Any]) -> bool:
        calls.append(record)
        return len(calls) >= stop_at

    stopped = cls(**params).fit(data, callback=stop)
    _check(
        len(calls) == stop_at and len(stopped.history_) == stop_at,
        estimator,
        f"a callback returning True at call {stop_at} did not stop the fit there ({len(calls)} "
        f"calls, {len(stopped.history_)} records)",
    )
    _check(not stopped.converged_, estimator, "a fit stopped by its callback must not converge")


def _check_files(estimator: Any, cls: type, model: Any, data: Any, ll: np.ndarray) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = model.save(Path(tmp) / "model")
        _check(
            isinstance(path, Path) and path.name == "model.npz" and path.is_file(),
            estimator,
            f"save('dir/model') must write dir/model.npz and return its Path; got {path!r}",
        )
        header, arrays = load_model(path, cls._kind)
        external = {k: getattr(model, k) for k in header["extra"].get("external_params", [])}
        for where in (path, Path(tmp) / "model"):
            loaded = cls.load(where, **external)
            _check(type(loaded) is cls, estimator, f"load returned a {type(loaded).__name__}")
            _check(
                loaded.weights_.tobytes() == model.weights_.tobytes(),
                estimator,
                "loaded weights_ differ from the saved ones",
            )
            for attr in ("loss_", "history_", "n_iter_", "converged_", "n_features_in_"):
                _check(
                    getattr(loaded, attr) == getattr(model, attr),
                    estimator,
                    f"loaded {attr} differs from the saved one",
                )
            _check(
                all(same_param(loaded.get_params()[k], v) for k, v in model.get_params().items()),
                estimator,
                "loaded parameters differ from the saved ones",
            )
            _check(
                np.array_equal(np.asarray(loaded.log_likelihood(data)), ll),
                estimator,
                "the loaded model's log_likelihood differs",
            )
        raw = path.read_bytes()
        damaged = Path(tmp) / "damaged.npz"
        lengths = sorted({0, 1, 10, len(raw) // 3, len(raw) // 2, len(raw) - 100, len(raw) - 1})
        for length in [x for x in lengths if 0 <= x < len(raw)]:
            damaged.write_bytes(raw[:length])
            _raises(
                HiocError,
                lambda: cls.load(damaged, **external),
                estimator,
                f"loading a copy truncated to {length} of {len(raw)} bytes",
            )
        # Every bad parameter value in a file is refused as it is by fit.
        for pname, constraints in cls._parameter_constraints.items():
            bad = _invalid_value(cls.__name__, pname, constraints, jsonable=True)
            if bad is None or pname in external:
                continue
            forged = dict(header["params"], **{pname: bad})
            save_model(damaged, header["kind"], forged, arrays, header["extra"])
            _raises(
                HiocError,
                lambda: cls.load(damaged, **external),
                estimator,
                f"loading a file with {pname}={bad!r}",
            )


def _invalid_value(owner: str, name: str, constraints: list, *, jsonable: bool = False) -> Any:
    """The first candidate the constraints reject (None if all pass)."""
    for cand in _CANDIDATES:
        if jsonable and isinstance(cand, float) and np.isnan(cand):
            continue
        try:
            validate_parameter(owner, name, cand, constraints)
        except InvalidParameterError:
            return cand
    return None if jsonable else _Invalid()


def _check_parameter_validation(estimator: Any, cls: type, params: dict, data: Any) -> None:
    table = cls._parameter_constraints
    _check(
        set(table) == set(params),
        estimator,
        f"_parameter_constraints must list every parameter; it has {sorted(table)}, the "
        f"signature {sorted(params)}",
    )
    for pname, constraints in table.items():
        values = [_Invalid(), _invalid_value(cls.__name__, pname, constraints)]
        for bad in values:
            model = cls(**{**params, pname: bad})  # __init__ only stores
            err = _raises(
                InvalidParameterError,
                lambda m=model: m.fit(data),
                estimator,
                f"fit with {pname}={bad!r}",
            )
            pattern = (
                rf"The '{re.escape(pname)}' parameter of {re.escape(cls.__name__)} must be .+\. "
                r"Got .+ instead\."
            )
            _check(
                re.fullmatch(pattern, str(err), flags=re.S),
                estimator,
                f"the message for {pname}={bad!r} does not follow the one format: {err}",
            )
