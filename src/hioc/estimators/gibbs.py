"""Gibbs IOC and inverse optimal heuristic control (IOHC), paper 000 (Ratliff, Ziebart et al. 2009).

The model is a Gibbs (softmax) policy over a small set of candidate actions at every decision:

    p(a | o) = exp(-E~(o, a)) / sum_{a' in A_o} exp(-E~(o, a'))                          (Eq. 1, 2)

    E~(o, a) = w_v . f_v(o, a)  +  w_c . F*(o, a)
             = w_v . f_v(o, a)  +  C(o, a) + J(T(o, a))

* ``phi(o, a)`` is the action as a short path of edges starting at the current node; ``C(o, a)`` is
  its cost and ``T(o, a)`` the node where it ends (Sec. 2.2);
* ``J`` is the **hard** cost-to-go to the goal (Dijkstra on edge costs ``w_c . f_c``), not a soft
  value;
* ``F*(o, a)`` is the cost-feature count along ``phi(o, a)`` and then along the shortest path from
  its end, so that ``w_c . F*(o, a) = C(o, a) + J(T(o, a))``;
* ``f_v(o, a)`` are value features (behavioural-cloning features of the observation, which may hold
  the history of the trip, and the action); see :mod:`hioc.value_features`. With ``w_v = 0`` the
  model is the (generalised) Gibbs IOC model of Eq. 1.

Learning minimises the negative log-likelihood of the demonstrated decisions (Eq. 3)

    l(w) = sum_t [ E~(o_t, a_t) + log sum_a exp(-E~(o_t, a)) ] + lambda / 2 ||w||^2,

whose (sub)gradient is ``sum_t G(o_t, a_t) - E_p[G(o_t, a)]`` with ``G = (f_v; F*)``. The parameter
vector is ``w = (w_v; w_c)`` in that order (value weights first, as in the paper); for a plain Gibbs
model ``w_v`` is empty and ``w = w_c``. :func:`gibbs_nll` is Eq. 3 as printed (a sum over
decisions); :class:`GibbsIOC` minimises it divided by the number of trajectories (the mean NLL per
demonstration, as every hioc estimator), so its ``l2`` means what MaxEntIOC's does. The decision
data and the evaluation of ``C`` and ``J`` live in :mod:`hioc.decision_set`; the losses
(:func:`gibbs_nll`, :func:`gibbs_policy` and the convex surrogates of Sec. 4) in
:mod:`hioc.estimators.surrogates`.
"""

from __future__ import annotations

from concurrent.futures import Executor
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import scipy.sparse as sp

from hioc._io import check_saved_value, load_model
from hioc._validation import InstanceOf, Interval, Options, check_param
from hioc.decision_set import DecisionSet, segment_log_partition
from hioc.decisions import DecisionArrays, concat_ranges, reaches
from hioc.errors import ConvergenceError, InvalidParameterError, ModelFileError, NoPathError
from hioc.estimators.base import Estimator, EstimatorCallback
from hioc.estimators.parallel_terms import decision_loss
from hioc.estimators.surrogates import SURROGATES, gibbs_nll, gibbs_policy
from hioc.graph import Graph
from hioc.optim import OptimizeResult, exponentiated_gradient, lbfgs
from hioc.planning import check_node, cost_to_go
from hioc.value_features import ValueFeatures, value_features_from_config

__all__ = ["GibbsIOC", "gibbs_nll", "gibbs_policy"]  # the two functions live in .surrogates

_MAX_INIT = 1e100  # start weights beyond this overflow a path's cost (E edges x features)


class GibbsIOC(Estimator):
    """Gibbs IOC / inverse optimal heuristic control estimator (paper 000, Eq. 2 and 3, Sec. 3).

    Without value features this is the (generalised) Gibbs IOC model of Eq. 1; with value features
    it is IOHC (Eq. 2). ``fit`` follows the three-stage strategy of Sec. 3:

    1. ``w_v = 0``; optimise ``w_c`` on the almost-convex Gibbs NLL (optionally started from the
       minimiser of a convex surrogate of Sec. 4, ``surrogate_init``);
    2. ``w_c`` fixed; optimise the convex problem in ``w_v`` (with ``q_feature=True`` the fixed
       Q-values ``C + J`` of stage 1 enter as one more value feature with a positive weight, started
       at 1, so stage 2 can only improve on stage 1);
    3. ``w_v`` and ``w_c`` jointly.

    Stages 2 and 3 run only when there are value features. Every stage minimises the **mean** NLL
    per trajectory (Eq. 3 divided by the number of demonstrations) plus ``l2 / 2 ||w||^2``, as
    every estimator on :class:`hioc.estimators.base.Estimator`.

    The hyperparameters follow :class:`hioc.MaxEntIOC` (same names, same validation messages);
    the defaults that differ are ``optimizer="eg"`` (paper 000's Algorithm 1), ``max_iter=200`` and
    ``tol=1e-7`` (first-order steps, see ``docs/gibbs.md``).

    Parameters
    ----------
    value_features : ValueFeatures, optional
        ``f_v(o, a)``; ``None`` gives plain Gibbs IOC.
    l2 : float, default 0.0
        Regularisation ``lambda`` per demonstration.
    optimizer : {"eg", "lbfgs"}, default "eg"
        Exponentiated gradient (Algorithm 1) or L-BFGS-B. EG keeps cost weights strictly positive by
        multiplicative steps; value weights, which may be negative, take additive steps (the
        ``positive`` mask of :func:`hioc.optim.exponentiated_gradient`). L-BFGS bounds the cost
        weights below by 0 and leaves value weights free.
    step : float, default 0.1
        Initial EG step size (adapted by backtracking).
    max_iter : int, default 200
        Iterations per stage, at least 1.
    tol : float, default 1e-7
        Relative loss decrease to stop a stage, in (0, inf).
    surrogate_init : {None, "perceptron", "expert_augmentation", "soft_backup"}, default None
        Convex surrogate (Sec. 4) optimised first, from ``init``, to start stage 1.
    q_feature : bool, default False
        Use stage 1's fixed Q-values as a value feature in stage 2 (Sec. 3).
    init : None, float or array of shape (d,), default None
        Starting cost weights: one value for every cost weight, or one per cost feature; ``None``
        is 1.0 (Algorithm 1 starts log-weights at 0). Positive for ``optimizer="eg"``. Value
        weights always start at 0.
    progress : bool, default True
        Progress bars on a terminal (silent in CI and in pipes).
    executor : concurrent.futures.Executor or None, default None
        Evaluate the NLL of stages 1 and 3 (and the surrogate of ``surrogate_init``) on this
        executor, in chunks of whole trajectories (see
        :mod:`hioc.estimators.parallel_terms`); stage 2, which needs no Dijkstra, stays here. The
        chunks' terms are summed in a fixed order; the fit equals the serial one to ~1e-10. Not
        saved in model files: pass it again to ``load`` (``executor=None`` for none).

    Attributes
    ----------
    weights_ : array, shape (k + d,)
        ``(w_v; w_c)``.
    value_weights_ : array, shape (k,)
    cost_weights_ : array, shape (d,)
    history_ : list of dict
        Every optimiser record of every stage, in order (keys ``iteration``, ``loss``,
        ``grad_norm``, ``step``, ``seconds``, ``stage``). Each stage starts with its ``iteration``
        0 record (the loss at the stage's start).
    stage_results_ : dict of str to OptimizeResult
        Keys ``"init:<surrogate>"`` (with ``surrogate_init``), ``"stage1"``, ``"stage2"``,
        ``"stage3"`` (those that ran); empty after :meth:`load`.
    loss_ : float
        Final mean NLL per trajectory + ``l2 / 2 ||w||^2`` on the training data.
    converged_ : bool
        Whether every stage met its stopping tolerance (rather than ``max_iter`` or a callback).
    n_iter_ : int
        Accepted iterations over all stages (the records with ``iteration > 0``).
    n_features_in_ : int
        ``k + d``, the length of ``weights_``.
    n_value_features_, n_cost_features_ : int
    """

    _kind: ClassVar[str] = "hioc.GibbsIOC"
    _format: ClassVar[int] = 2  # the layout of GibbsIOC's state (1: summed loss, refused)
    _parameter_constraints: ClassVar[dict[str, list[Any]]] = {
        "value_features": [InstanceOf(ValueFeatures), None],
        "l2": [Interval(float, 0.0, None, closed="left")],
        "optimizer": [Options("eg", "lbfgs")],
        "step": [Interval(float, 0.0, None)],
        "max_iter": [Interval(int, 1, None, closed="left")],
        "tol": [Interval(float, 0.0, None)],
        "surrogate_init": [Options(*SURROGATES), None],
        "q_feature": [InstanceOf(bool)],
        "init": [None, Interval(float, None, None), "array-like"],
        "progress": [InstanceOf(bool)],
        "executor": [None, InstanceOf(Executor)],
    }

    def __init__(
        self,
        *,
        value_features: ValueFeatures | None = None,
        l2: float = 0.0,
        optimizer: str = "eg",
        step: float = 0.1,
        max_iter: int = 200,
        tol: float = 1e-7,
        surrogate_init: str | None = None,
        q_feature: bool = False,
        init: Any = None,
        progress: bool = True,
        executor: Executor | None = None,
    ) -> None:
        self.value_features = value_features
        self.l2 = l2
        self.optimizer = optimizer
        self.step = step
        self.max_iter = max_iter
        self.tol = tol
        self.surrogate_init = surrogate_init
        self.q_feature = q_feature
        self.init = init
        self.progress = progress
        self.executor = executor

    def _loss(self, data: DecisionSet, loss: str = "gibbs_nll") -> Any:
        """``w -> (summed loss, summed grad)`` of ``gibbs_nll`` or a surrogate, here or on the
        executor."""
        if self.executor is not None:
            return decision_loss(self.executor, data, loss)
        fn = gibbs_nll if loss == "gibbs_nll" else SURROGATES[loss]
        return lambda w: fn(data, w)

    def _initial_costs(self, d: int) -> np.ndarray:
        name = type(self).__name__
        init = 1.0 if self.init is None else self.init
        if np.ndim(init) == 0:
            w = np.full(d, float(init))
        else:
            w = np.array(init, dtype=np.float64)
            if w.shape != (d,):
                raise InvalidParameterError(
                    f"The 'init' parameter of {name} must have shape ({d},), one start weight "
                    f"per cost feature. Got shape {w.shape} instead."
                )
        if not np.all(w <= _MAX_INIT):
            raise InvalidParameterError(
                f"The 'init' parameter of {name} must hold cost weights of at most {_MAX_INIT:g} "
                f"(larger ones overflow the path costs). Got {self.init!r} instead."
            )
        if not (np.all(w > 0) if self.optimizer == "eg" else np.all(w >= 0)):
            need = "positive" if self.optimizer == "eg" else "non-negative"
            raise InvalidParameterError(
                f"The 'init' parameter of {name} must hold {need} cost weights with "
                f"optimizer={self.optimizer!r}. Got {self.init!r} instead."
            )
        return w

    # -- fitting
    def fit(self, trajectories: Any, *, callback: EstimatorCallback | None = None) -> GibbsIOC:
        """Fit the weights to demonstrations by the three-stage strategy of Sec. 3.

        Parameters
        ----------
        trajectories : sequence or DecisionSet or DecisionArrays
            Demonstrations (:class:`hioc.Demonstration`), sequences of :class:`hioc.Decision` (one
            trip each), single decisions, a :class:`hioc.decisions.DecisionArrays`, or an already
            built :class:`DecisionSet`.
        callback : callable ``(estimator, record) -> bool | None``, optional
            Called on every recorded iterate of every stage (``record`` is the ``history_`` entry;
            ``estimator.weights_`` is the iterate as a full ``(w_v; w_c)``, with ``w_v = 0`` before
            stage 2). Return True to stop the fit there (``converged_`` is then False).

        Returns
        -------
        self
        """
        self._validate_params()
        data = self._data(trajectories)
        for graph in data.arrays.graphs:
            feats = graph.edge_features if graph.feature_kind == "edge" else graph.node_features
            lo = feats.min() if not sp.issparse(feats) else min(feats.data.min(initial=0.0), 0.0)
            if lo < 0:
                raise InvalidParameterError(
                    f"cost features must be non-negative so that positive cost weights give "
                    f"non-negative edge costs (Dijkstra); a graph has a feature value {lo:.4g}. "
                    "Shift or rescale the features, e.g. f - f.min(axis=0)."
                )
        k, d = data.n_value_features, data.n_cost_features
        wc = self._initial_costs(d)
        n = float(data.n_trajectories)
        l2 = float(self.l2)
        self.n_value_features_, self.n_cost_features_ = k, d
        results: dict[str, OptimizeResult] = {}

        def run(name: str, fun: Any, w0: np.ndarray, positive: np.ndarray, to_full: Any):
            """Optimise one stage; the callback sees the full (w_v; w_c) of every iterate."""
            on_record = self._optimizer_callback(callback, name)
            res = self._optimize(fun, w0, positive, name, lambda w, r: on_record(to_full(w), r))
            results[name] = res
            return res

        def costs_only(w_: np.ndarray) -> np.ndarray:
            return np.concatenate([np.zeros(k), w_])

        final = costs_only(wc)
        stopped = False
        if self.surrogate_init is not None:
            surrogate = self._loss(data, self.surrogate_init)

            def fun_init(wc_: np.ndarray) -> tuple[float, np.ndarray]:
                loss, grad = surrogate(np.concatenate([np.zeros(k), wc_]))
                return loss / n + 0.5 * l2 * float(wc_ @ wc_), grad[k:] / n + l2 * wc_

            res = run(f"init:{self.surrogate_init}", fun_init, wc, np.ones(d, bool), costs_only)
            wc = np.maximum(res.x, 1e-12) if self.optimizer == "eg" else res.x
            final, stopped = costs_only(res.x), res.stopped

        nll = self._loss(data)
        if not stopped:
            # Stage 1: w_v = 0, the almost-convex Gibbs model (Thm 3.2).
            def fun1(wc_: np.ndarray) -> tuple[float, np.ndarray]:
                loss, grad = nll(np.concatenate([np.zeros(k), wc_]))
                return loss / n + 0.5 * l2 * float(wc_ @ wc_), grad[k:] / n + l2 * wc_

            res = run("stage1", fun1, wc, np.ones(d, bool), costs_only)
            final, stopped = costs_only(res.x), res.stopped
        if k > 0 and not stopped:
            final = self._stages_2_and_3(data, res.x, run, n, l2, nll)
        self._finish_fit(results)
        self.stage_results_ = results
        self._set_iterate(final, "fit")
        self.loss_ = self._objective(data, self.weights_, nll)
        self.n_features_in_ = k + d
        return self

    def _stages_2_and_3(
        self, data: DecisionSet, wc: np.ndarray, run: Any, n: float, l2: float, nll: Any
    ) -> np.ndarray:
        """Stage 2 (value weights, cost weights fixed; convex) and stage 3 (joint); the final w."""
        k = data.n_value_features
        ev = data.evaluate(wc)
        q = ev.action_cost + ev.end_value
        if self.q_feature:
            fv = np.column_stack([data.value_matrix, q])
            base = np.zeros(data.n_actions_total)
            w2 = np.concatenate([np.zeros(k), [1.0]])
            pos2 = np.concatenate([np.zeros(k, bool), [True]])
        else:
            fv, base = data.value_matrix, q
            w2, pos2 = np.zeros(k), np.zeros(k, bool)
        fixed_l2 = 0.5 * l2 * float(wc @ wc)

        def fun2(w_: np.ndarray) -> tuple[float, np.ndarray]:
            energies = fv @ w_ + base
            lse, p = segment_log_partition(energies, data.offsets)
            beta = -p
            beta[data.chosen] += 1.0
            g = fv.T @ beta / n
            g[:k] += l2 * w_[:k]
            reg = 0.5 * l2 * float(w_[:k] @ w_[:k]) + fixed_l2
            return float(np.sum(energies[data.chosen] + lse)) / n + reg, g

        def stage2_full(w_: np.ndarray) -> np.ndarray:
            # w_q * (C + J under w_c) is C + J under w_q * w_c: the same shortest paths.
            scale = max(float(w_[k]), 1e-12) if self.q_feature else 1.0
            return np.concatenate([w_[:k], wc * scale])

        res = run("stage2", fun2, w2, pos2, stage2_full)
        if res.stopped:
            return stage2_full(res.x)

        def fun3(w_: np.ndarray) -> tuple[float, np.ndarray]:
            loss, grad = nll(w_)
            return loss / n + 0.5 * l2 * float(w_ @ w_), grad / n + l2 * w_

        pos3 = np.concatenate([np.zeros(k, bool), np.ones(data.n_cost_features, bool)])
        return run("stage3", fun3, stage2_full(res.x), pos3, lambda w_: w_).x

    def _set_iterate(self, w: np.ndarray, stage: str) -> None:
        """``weights_`` and its two parts: ``w`` is a full ``(w_v; w_c)``."""
        k = int(self.n_value_features_)
        self.weights_ = np.array(w, dtype=np.float64)
        self.value_weights_ = self.weights_[:k]
        self.cost_weights_ = self.weights_[k:]

    def _objective(self, data: DecisionSet, w: np.ndarray, nll: Any = None) -> float:
        """Mean NLL per trajectory + l2 / 2 ||w||^2 (what every stage minimises)."""
        loss = (gibbs_nll(data, w) if nll is None else nll(w))[0] / data.n_trajectories
        return float(loss + 0.5 * float(self.l2) * float(w @ w))

    def _optimize(
        self, fun: Any, w0: np.ndarray, positive: np.ndarray, name: str, callback: Any
    ) -> OptimizeResult:
        desc = f"GibbsIOC {name}"
        if self.optimizer == "eg":
            return exponentiated_gradient(
                fun,
                w0,
                step=float(self.step),
                max_iter=int(self.max_iter),
                tol=float(self.tol),
                positive=positive,
                progress=self.progress,
                desc=desc,
                callback=callback,
            )
        bounds = [(0.0, None) if p else (None, None) for p in positive]
        return lbfgs(
            fun,
            w0,
            bounds=bounds,
            max_iter=int(self.max_iter),
            tol=float(self.tol),
            progress=self.progress,
            desc=desc,
            callback=callback,
        )

    def _data(self, trajectories: Any) -> DecisionSet:
        if isinstance(trajectories, DecisionSet):
            if trajectories.value_features is not self.value_features:
                raise InvalidParameterError(
                    "the DecisionSet was built with other value features than this estimator's; "
                    "build it with DecisionSet(trajectories, estimator.value_features)."
                )
            return trajectories
        return DecisionSet(trajectories, self.value_features)

    # -- prediction
    def predict_proba(self, trajectories: Any) -> list[np.ndarray]:
        """``p(a | o)`` (Eq. 2) at every decision: a list of (n_actions,) arrays summing to one."""
        self._check_fitted()
        return gibbs_policy(self._data(trajectories), self.weights_)

    def predict(self, trajectories: Any) -> np.ndarray:
        """Index of the most likely action at every decision, shape (n_decisions,)."""
        return np.array(
            [int(np.argmax(p)) for p in self.predict_proba(trajectories)], dtype=np.int64
        )

    def decision_log_likelihood(self, trajectories: Any) -> np.ndarray:
        """``log p(a_t | o_t)`` of every demonstrated decision, shape (n_decisions,).

        Computed in log space (``gibbs_policy(..., log=True)``): finite wherever the energies are,
        even where ``p`` itself underflows to 0. Its mean is paper 000's Table 2 metric.
        """
        self._check_fitted()
        data = self._data(trajectories)
        log_p = np.concatenate(gibbs_policy(data, self.weights_, log=True))
        return log_p[data.chosen]

    def log_likelihood(self, trajectories: Any) -> np.ndarray:
        """Log-probability of every trajectory (the sum over its decisions), shape (n_traj,)."""
        self._check_fitted()
        data = self._data(trajectories)
        return data.per_trajectory(self.decision_log_likelihood(data))

    # -- generation
    def sample(
        self,
        graph: Graph,
        start: int,
        goal: int,
        n: int,
        rng: np.random.Generator,
        *,
        max_steps: int | None = None,
    ) -> list[np.ndarray]:
        """Draw ``n`` paths from ``start`` to ``goal`` from the fitted policy, step by step.

        At every step the candidates are the out-edges whose head can reach the goal, and the next
        edge is drawn from ``p(a | o)`` (Eq. 2) with the walk so far as the history, so value
        features that read the history (IOHC) steer the walk as they do in the likelihood.

        Parameters
        ----------
        graph : Graph
        start, goal : int
        n : int
            Number of paths.
        rng : numpy.random.Generator
        max_steps : int, optional
            Longest walk (default ``100 * graph.n_nodes``); a longer one raises
            :class:`hioc.ConvergenceError`.

        Returns
        -------
        list of array of int, each from ``start`` to ``goal``.
        """
        self._check_fitted()
        start = check_node(graph, start, "start")
        goal = check_node(graph, goal, "goal")
        check_param("GibbsIOC.sample", "n", n, int, 1, None, closed="left")
        check_param("GibbsIOC.sample", "max_steps", max_steps, int, 1, None, closed="left",
                    allow_none=True)  # fmt: skip
        if not isinstance(rng, np.random.Generator):
            raise InvalidParameterError(
                f"rng must be a numpy.random.Generator (np.random.default_rng(seed)); got {rng!r}."
            )
        if graph.n_features != self.n_cost_features_:
            raise InvalidParameterError(
                f"the graph has {graph.n_features} cost features but this model was fitted with "
                f"{self.n_cost_features_}; sample on a graph of the same feature space."
            )
        costs = graph.edge_costs(self.cost_weights_)
        j = cost_to_go(graph, costs, goal).values
        if not np.isfinite(j[start]):
            raise NoPathError(f"the goal {goal} cannot be reached from the start {start}.")
        limit = 100 * graph.n_nodes if max_steps is None else int(max_steps)
        # Once per call, per edge: can its head reach the goal; C + J of taking it (Eq. 1).
        usable = reaches(graph, goal, graph.heads)
        energy = costs + j[graph.heads]
        paths = [[start] for _ in range(n)]
        at = np.full(n, start, dtype=np.int64)  # the node every walk stands at
        active = np.arange(n) if start != goal else np.zeros(0, dtype=np.int64)
        for _ in range(limit):
            if active.size == 0:
                break
            probs, cand, offsets = self._step_policy(graph, goal, usable, energy, paths, active, at)
            # One uniform per walk, inverse CDF within its segment of candidates.
            cum = np.cumsum(probs)
            base = np.concatenate([[0.0], cum[offsets[1:-1] - 1]])
            u = base + rng.random(active.size) * (cum[offsets[1:] - 1] - base)
            pick = np.minimum(np.searchsorted(cum, u, side="right"), offsets[1:] - 1)
            pick = np.maximum(pick, offsets[:-1])
            nxt = graph.heads[cand[pick]]
            for i, v in zip(active.tolist(), nxt.tolist(), strict=True):
                paths[i].append(v)
            at[active] = nxt
            active = active[nxt != goal]
        else:
            if active.size:
                raise ConvergenceError(
                    f"{active.size} of {n} sampled walks did not reach the goal {goal} within "
                    f"{limit} steps; raise max_steps or check the fitted weights."
                )
        return [np.asarray(p, dtype=np.int64) for p in paths]

    def _step_policy(self, graph, goal, usable, energy, paths, active, at):
        """Candidate out-edges of every active walk and their Gibbs probabilities (flat)."""
        nodes = at[active]
        lo, hi = graph.indptr[nodes], graph.indptr[nodes + 1]
        cand = concat_ranges(lo, hi)
        ok = usable[cand]
        if ok.all():
            offsets = np.concatenate([[0], np.cumsum(hi - lo)])
        else:
            owner = np.repeat(np.arange(nodes.size), hi - lo)[ok]
            cand = cand[ok]
            offsets = np.concatenate([[0], np.cumsum(np.bincount(owner, minlength=nodes.size))])
        energies = energy[cand]
        if self.n_value_features_ > 0:
            # The walks' records are built from the graph here, so they are not checked again.
            arrays = DecisionArrays.from_walks(
                graph, goal, [paths[i] for i in active], offsets, cand
            )
            energies = energies + self.value_features.transform(arrays) @ self.value_weights_
        _, probs = segment_log_partition(energies, offsets)
        return probs, cand, offsets

    # -- persistence
    def _get_state(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        vf = self.value_features
        return {}, {
            "gibbs_format": self._format,
            "value_features": None if vf is None else vf.get_config(),
            "n_value_features": int(self.n_value_features_),
            "n_cost_features": int(self.n_cost_features_),
        }

    def _set_state(self, arrays: dict[str, np.ndarray], extra: dict[str, Any]) -> None:
        k = check_saved_value(extra, "n_value_features", "int")
        d = check_saved_value(extra, "n_cost_features", "int")
        if k < 0 or d < 1 or k + d != self.weights_.size:
            raise ModelFileError(
                f"n_value_features {k} + n_cost_features {d} do not add up to the "
                f"{self.weights_.size} weights."
            )
        have = 0 if self.value_features is None else int(self.value_features.n_features)
        if have != k:
            raise ModelFileError(
                f"the model has {k} value weights but the value features given have {have} "
                "columns; pass the value features it was fitted with."
            )
        self.n_value_features_, self.n_cost_features_ = k, d
        self._set_iterate(self.weights_, "load")
        self.stage_results_ = {}

    @classmethod
    def _upgrade_params(cls, params: dict[str, Any], header: dict[str, Any]) -> dict[str, Any]:
        if header["extra"].get("gibbs_format") != cls._format:
            raise ModelFileError(
                "it holds a GibbsIOC model of an older layout (a loss summed over decisions and "
                "`cost_init`), whose weights mean something else now; refit and save it again."
            )
        return params

    @classmethod
    def load(cls, path: str | Path, **params: Any) -> GibbsIOC:
        """Read a model written by :meth:`save` (see :meth:`Estimator.load`).

        Built-in value features are rebuilt from their saved ``get_config()``; pass your own again
        with ``GibbsIOC.load(path, value_features=...)``.

        Raises
        ------
        ModelFileError
            Not an intact GibbsIOC file, or one of the first layout (a summed loss,
            ``cost_init``): refit and save again.
        """
        if "value_features" not in params:
            header, _ = load_model(path, cls._kind)
            config = header["extra"].get("value_features")
            if config is not None:
                params["value_features"] = value_features_from_config(config)
        return super().load(path, **params)
