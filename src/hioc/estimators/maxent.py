"""Maximum-entropy inverse optimal control on graphs (Ziebart et al. 2008; paper 002 Eq. 4).

The model: edge costs linear in features, ``c_w = F w``, and demonstrated paths distributed as
``P(path) = exp(-C_w(path)) / Z_w(start)`` over the paths from their start to their goal (see
:mod:`hioc.planning`). Fitting minimises the mean negative log-likelihood of the demonstrations,

    NLL(w) = (1/n) sum_i [ C_w(path_i) - V_w(start_i) ] + (l2 / 2) ||w||^2,

whose gradient is the familiar feature-expectation difference

    dNLL/dw = (1/n) sum_i [ f(path_i) - E_w[f | start_i, goal_i] ] + l2 w,

because ``dV(start)/dc_e`` is the expected number of visits of edge ``e``. Demonstrations that share a
graph and a goal share one backward pass (soft values) and one forward pass (the start mass is the
count of their starts), so a fit costs one pair of passes per distinct (graph, goal).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from concurrent.futures import Executor
from typing import Any, ClassVar

import numpy as np

from hioc._validation import InstanceOf, Interval, Options, as_float_array, check_param
from hioc.data import Demonstration
from hioc.errors import (
    ConvergenceError,
    DivergenceError,
    InvalidDemonstrationError,
    InvalidParameterError,
)
from hioc.estimators.base import Estimator, EstimatorCallback
from hioc.graph import Graph
from hioc.optim import OptimizeResult, exponentiated_gradient, lbfgs
from hioc.parallel import ChunkedTask, default_chunks, split_contiguous
from hioc.planning import (
    expected_edge_visits,
    most_likely_path,
    path_log_probability,
    sample_paths,
    soft_cost_to_go,
    soft_policy,
)

__all__ = [
    "MaxEntIOC",
    "group_demonstrations",
    "grouped_objective",
    "maxent_objective",
    "parallel_objective",
]


def group_demonstrations(
    demos: Sequence[Demonstration],
) -> list[tuple[Graph, int, np.ndarray, np.ndarray]]:
    """Group demonstrations by (graph, goal): ``(graph, goal, start_mass (N,), feature_sum (d,))``.

    Demonstrations of one group share one backward and one forward pass of the objective. The
    feature sums take time in the demonstrations' length, not the graph's size (no (E,) visit
    vector), so regrouping at every :func:`maxent_objective` call costs next to nothing.
    """
    groups: dict[tuple[int, int], list[Demonstration]] = {}
    for demo in demos:
        groups.setdefault((id(demo.graph), demo.goal), []).append(demo)
    out = []
    for members in groups.values():
        graph = members[0].graph
        starts = np.bincount([d.start for d in members], minlength=graph.n_nodes).astype(np.float64)
        edges = np.concatenate([d.edges for d in members])
        out.append((graph, members[0].goal, starts, _path_features(graph, edges)))
    return out


def _path_features(graph: Graph, edges: np.ndarray) -> np.ndarray:
    """``sum_e f_e`` over the edge ids ``edges`` (repeats counted), shape (d,): equal to
    ``graph.feature_counts`` of their visit counts, in O(len(edges)) instead of O(E)."""
    ids, times = np.unique(edges, return_counts=True)
    if graph.feature_kind == "edge":
        rows = graph.edge_features[ids]
    else:  # an edge carries the features of its head; dense or scipy-sparse rows
        rows = graph.node_features[graph.heads[ids]]
    counts = np.asarray(times.astype(np.float64) @ rows, dtype=np.float64).ravel()
    if not np.all(np.isfinite(counts)):
        raise InvalidParameterError(
            f"the feature counts of these demonstrations ({edges.size} edges) overflow; give "
            "features of a sensible size."
        )
    return counts


def maxent_objective(
    weights: Any,
    demos: Sequence[Demonstration],
    *,
    l2: float = 0.0,
    horizon: int | None = None,
    tol: float = 1e-10,
) -> tuple[float, np.ndarray]:
    """Mean negative log-likelihood of ``demos`` and its gradient at ``weights``.

    Returns ``(nll, grad (d,))``. Weights outside the model's domain are refused rather than given
    an infinite value: negative or overflowing edge costs raise :class:`hioc.InvalidParameterError`,
    an infinite partition function (infinite horizon) :class:`hioc.DivergenceError`. (The
    optimisers see ``inf`` there instead, through :func:`grouped_objective`, and back off.)
    Malformed arguments raise :class:`hioc.InvalidParameterError`.
    """
    owner = "maxent_objective"
    demos = _check_demos(demos, owner)
    d = demos[0].graph.n_features
    w = as_float_array(weights, "weights", f"({d},)")
    if w.shape != (d,) or not np.all(np.isfinite(w)):
        raise InvalidParameterError(
            f"weights must be a finite array of shape ({d},) to match the graph's {d} features; "
            f"got shape {w.shape}" + ("." if w.shape != (d,) else " with non-finite entries.")
        )
    check_param(owner, "l2", l2, float, 0.0, None, closed="left")
    check_param(owner, "horizon", horizon, int, 1, None, closed="left", allow_none=True)
    check_param(owner, "tol", tol, float, 0.0, None)
    demos = _check_horizon_fits(demos, horizon)
    graphs = {id(demo.graph): demo.graph for demo in demos}
    all_costs = {}
    for key, graph in graphs.items():
        costs = all_costs[key] = graph.edge_costs(w)  # refuses overflowing costs, naming them
        if costs.size and costs.min() < 0:
            raise InvalidParameterError(
                f"weights must give non-negative edge costs (MaxEnt IOC's path distribution needs "
                f"them); these give a cost of {costs.min():.3g}. Use non-negative weights for "
                "non-negative features."
            )
    groups = group_demonstrations(demos)
    nll, grad = grouped_objective(w, groups, len(demos), l2, horizon, tol, known_costs=all_costs)
    if not np.isfinite(nll):
        raise DivergenceError(
            "the MaxEnt partition function is infinite (or too close to it to solve) at these "
            "weights: raise the weights so that looping is costly, or pass horizon=T."
        )
    return nll, grad


def _check_horizon_fits(demos: list[Demonstration], horizon: int | None) -> list[Demonstration]:
    """A demonstration longer than the horizon has probability zero: refuse it rather than fit."""
    if horizon is not None:
        for i, d in enumerate(demos):
            if d.edges.size > horizon:
                raise InvalidDemonstrationError(
                    f"demonstration {i} has {d.edges.size} edges, more than horizon={horizon}, so "
                    "it has probability zero under the model; raise the horizon to at least "
                    f"{max(x.edges.size for x in demos)} or pass horizon=None."
                )
    return demos


def grouped_objective(
    w: np.ndarray,
    groups: list[tuple[Graph, int, np.ndarray, np.ndarray]],
    n_demos: int,
    l2: float,
    horizon: int | None,
    tol: float,
    warm: dict[tuple[int, int], Any] | None = None,
    *,
    known_costs: dict[int, np.ndarray] | None = None,
) -> tuple[float, np.ndarray]:
    """The objective over :func:`group_demonstrations`' groups of ``n_demos`` demonstrations.

    ``warm`` (a dict) keeps each group's last soft values to warm-start the next evaluation
    (:func:`hioc.soft_cost_to_go`'s ``warm_start``). ``known_costs`` may hold the edge costs at
    ``w`` already computed, by ``id(graph)`` (:func:`maxent_objective` computes them to check them).
    Returns ``(nll, grad (d,))`` as :func:`maxent_objective`.
    """
    nll = 0.0
    grad = np.zeros_like(w)
    cost_cache: dict[int, np.ndarray] = dict(known_costs or {})
    for graph, goal, starts, demo_features in groups:
        costs = cost_cache.get(id(graph))
        if costs is None:
            try:
                costs = cost_cache[id(graph)] = graph.edge_costs(w)
            except InvalidParameterError:  # the costs overflow: outside the domain, like Z = inf
                return np.inf, np.full_like(w, np.nan)
        if costs.size and costs.min() < 0:
            return np.inf, np.full_like(w, np.nan)
        key = (id(graph), goal)
        try:
            soft = soft_cost_to_go(
                graph, costs, goal, horizon, tol=tol,
                warm_start=None if warm is None else warm.get(key),
            )  # fmt: skip
            visits = expected_edge_visits(graph, costs, starts, goal, horizon, values=soft, tol=tol)
        except (DivergenceError, ConvergenceError):
            # Z infinite, or too close to it to solve: outside the model's domain for the optimiser.
            return np.inf, np.full_like(w, np.nan)
        if warm is not None and horizon is None:
            warm[key] = soft
        # sum over the group's demos of C(path) - V(start)
        nll += float(demo_features @ w - starts @ np.where(starts > 0, soft.values, 0.0))
        grad += demo_features - graph.feature_counts(visits)
    nll /= n_demos
    grad /= n_demos
    if l2 == 0:  # (skipping + 0 keeps huge weights from giving 0 * inf = NaN)
        return nll, grad
    return nll + 0.5 * l2 * float(w @ w), grad + l2 * w


def parallel_objective(
    executor: Executor,
    groups: list[tuple[Graph, int, np.ndarray, np.ndarray]],
    n_demos: int,
    l2: float,
    horizon: int | None,
    tol: float,
    n_chunks: int | None = None,
) -> Any:
    """:func:`grouped_objective` evaluated on ``executor``: returns ``fun(w) -> (nll, grad)``.

    The groups are split into at most ``n_chunks`` contiguous chunks of similar size (edges;
    default: :data:`hioc.parallel.CHUNKS_PER_WORKER` per worker, :func:`hioc.parallel.
    default_chunks`); a
    chunk holds its graphs once each and per group only (graph index, goal, start mass (N,),
    demonstrated feature sum (d,)). A chunk is shipped to a worker once per fit (see
    :class:`hioc.parallel.ChunkedTask`); every evaluation then sends only ``w``, the horizon and
    the tolerance, and gets back one ``(nll term, gradient term (d,))`` per group. The terms are
    summed in the groups' order, as :func:`grouped_objective` does, so the result does not depend
    on which worker finished first. Workers solve the soft values from scratch (no warm start
    across evaluations, which would tie the result to the scheduling), so the result equals the
    serial warm-started one to the solver's tolerance (~1e-10), not bit for bit.
    """
    sizes = [g[0].n_edges for g in groups]
    if n_chunks is None:
        n_chunks = default_chunks(executor, len(groups))
    chunks = []
    for part in split_contiguous(sizes, n_chunks):
        index: dict[int, int] = {}
        graphs: list[Graph] = []
        items = []
        for j in part:
            graph, goal, starts, feats = groups[j]
            if id(graph) not in index:
                index[id(graph)] = len(graphs)
                graphs.append(graph)
            items.append((index[id(graph)], goal, starts, feats))
        chunks.append((graphs, items))
    task = ChunkedTask(executor, _chunk_terms, chunks)

    def fun(w: np.ndarray) -> tuple[float, np.ndarray]:
        nll = 0.0
        grad = np.zeros_like(w)
        for terms in task.map(w, horizon, tol):
            if terms is None:
                return np.inf, np.full_like(w, np.nan)
            for nll_term, grad_term in terms:
                nll += nll_term
                grad += grad_term
        nll /= n_demos
        grad /= n_demos
        if l2 == 0:
            return nll, grad
        return nll + 0.5 * l2 * float(w @ w), grad + l2 * w

    fun.task = task  # type: ignore[attr-defined]
    return fun


def _chunk_terms(
    chunk: tuple[list[Graph], list[tuple[int, int, np.ndarray, np.ndarray]]],
    w: np.ndarray,
    horizon: int | None,
    tol: float,
) -> list[tuple[float, np.ndarray]] | None:
    """Worker side of :func:`parallel_objective`: each group's terms, or None outside the domain."""
    graphs, items = chunk
    costs = []
    for graph in graphs:
        try:
            costs.append(graph.edge_costs(w))
        except InvalidParameterError:
            return None
    out = []
    for gi, goal, starts, demo_features in items:
        graph, c = graphs[gi], costs[gi]
        if c.size and c.min() < 0:
            return None
        try:
            soft = soft_cost_to_go(graph, c, goal, horizon, tol=tol)
            visits = expected_edge_visits(graph, c, starts, goal, horizon, values=soft, tol=tol)
        except (DivergenceError, ConvergenceError):
            return None
        nll = float(demo_features @ w - starts @ np.where(starts > 0, soft.values, 0.0))
        out.append((nll, demo_features - graph.feature_counts(visits)))
    return out


def _check_demos(demos: Any, owner: str) -> list[Demonstration]:
    if isinstance(demos, Demonstration):
        demos = [demos]
    if demos is not None and (
        isinstance(demos, (str, bytes, dict)) or not isinstance(demos, Iterable)
    ):
        raise InvalidDemonstrationError(
            f"{owner} needs a list of hioc.Demonstration; got a {type(demos).__name__} "
            f"({demos!r:.60}). Wrap node paths as hioc.Demonstration(graph, nodes)."
        )
    demos = list(demos) if demos is not None else []
    if not demos:
        raise InvalidDemonstrationError(
            f"{owner} needs at least one demonstration; got an empty list."
        )
    for i, d in enumerate(demos):
        if not isinstance(d, Demonstration):
            raise InvalidDemonstrationError(
                f"demonstration {i} is a {type(d).__name__}, not a hioc.Demonstration; wrap node "
                "paths as hioc.Demonstration(graph, nodes)."
            )
    d0 = demos[0].graph.n_features
    for i, d in enumerate(demos):
        if d.graph.n_features != d0:
            raise InvalidDemonstrationError(
                f"demonstration {i}'s graph has {d.graph.n_features} features but demonstration 0's "
                f"has {d0}; every graph must use the same features."
            )
    return demos


class MaxEntIOC(Estimator):
    """Maximum-entropy IOC with linear costs on graphs.

    Parameters
    ----------
    l2 : float, default 0.0
        L2 regularisation strength on the weights.
    optimizer : {"lbfgs", "eg"}, default "lbfgs"
        L-BFGS-B, or exponentiated gradient (paper 000, Algorithm 1), which keeps every weight
        positive.
    positive : bool, default True
        With L-BFGS, bound the weights to ``[0, inf)`` so costs stay non-negative for non-negative
        features. (Exponentiated gradient is always positive.) With ``False`` the weights are free, and
        a step that makes some cost negative is treated as outside the model's domain (infinite loss).
    horizon : int or None, default None
        Bound on the number of edges of a path (finite-horizon MaxEnt), or None for all paths.
    init : None, float or array of shape (d,), default None
        Starting weights (a float: that value for every weight). Default: ones, doubled until the
        partition function is finite.
    max_iter : int, default 100
    tol : float, default 1e-6
        Relative tolerance on the loss.
    step : float, default 0.1
        Initial step of exponentiated gradient.
    progress : bool, default True
        Show a progress bar on a terminal.
    executor : concurrent.futures.Executor or None, default None
        Evaluate the per-(graph, goal) terms of the objective in parallel on this executor (a
        ``ProcessPoolExecutor``, a Dask ``Client.get_executor()``, ...); see
        :func:`parallel_objective` for what is shipped. The partial sums are reduced in a fixed
        order; the fit equals the serial one to ~1e-10. Not saved in model files: pass it again
        to ``load`` (``executor=None`` for none).

    Attributes
    ----------
    weights_ : array, shape (d,)
        The fitted cost weights.
    history_ : list of dict
        One record per iteration: ``iteration``, ``loss``, ``grad_norm``, ``step``, ``seconds``,
        ``stage`` (``"fit"``), ``diverged`` (see :mod:`hioc.optim`).
    loss_ : float
        Final mean negative log-likelihood (with the L2 term).
    converged_ : bool
    n_iter_ : int
    n_features_in_ : int

    Examples
    --------
    >>> import numpy as np, hioc
    >>> g = hioc.Graph.from_grid((5, 5), np.ones((5, 5, 1)) * 2.0, connectivity=4)
    >>> demo = hioc.Demonstration(g, [0, 1, 2, 7, 12])
    >>> model = hioc.MaxEntIOC(progress=False).fit([demo])
    >>> model.weights_.shape
    (1,)
    """

    _kind = "hioc.MaxEntIOC"
    _parameter_constraints: ClassVar[dict[str, list[Any]]] = {
        "l2": [Interval(float, 0.0, None, closed="left")],
        "optimizer": [Options("lbfgs", "eg")],
        "positive": [InstanceOf(bool)],
        "horizon": [Interval(int, 1, None, closed="left"), None],
        "init": [None, Interval(float, -1e10, 1e10, closed="both"), "array-like"],
        "max_iter": [Interval(int, 1, None, closed="left")],
        "tol": [Interval(float, 0.0, None)],
        "step": [Interval(float, 0.0, None)],
        "progress": [InstanceOf(bool)],
        "executor": [None, InstanceOf(Executor)],
    }

    def __init__(
        self,
        *,
        l2: float = 0.0,
        optimizer: str = "lbfgs",
        positive: bool = True,
        horizon: int | None = None,
        init: Any = None,
        max_iter: int = 100,
        tol: float = 1e-6,
        step: float = 0.1,
        progress: bool = True,
        executor: Executor | None = None,
    ) -> None:
        self.l2 = l2
        self.optimizer = optimizer
        self.positive = positive
        self.horizon = horizon
        self.init = init
        self.max_iter = max_iter
        self.tol = tol
        self.step = step
        self.progress = progress
        self.executor = executor

    # ---------------------------------------------------------------------------------- fitting
    def fit(
        self, demos: Sequence[Demonstration], *, callback: EstimatorCallback | None = None
    ) -> MaxEntIOC:
        """Fit the cost weights to demonstrations (each may have its own graph, start and goal).

        ``callback(model, record)`` is called with every history record (``model.weights_`` is
        the iterate meanwhile); returning True stops the fit there.
        """
        self._validate_params()
        demos = _check_horizon_fits(_check_demos(demos, type(self).__name__), self.horizon)
        d = demos[0].graph.n_features
        if self.init is None:
            w0 = np.ones(d)
        elif isinstance(self.init, (int, float, np.number)):
            w0 = np.full(d, float(self.init))
        else:
            w0 = np.asarray(self.init, dtype=np.float64)
        if w0.shape != (d,) or not np.all(np.isfinite(w0)):
            raise InvalidParameterError(
                f"The 'init' parameter of MaxEntIOC must be a finite array of shape ({d},) to match "
                f"the {d} features. Got shape {w0.shape} instead."
            )
        if np.abs(w0).max() > 1e10:  # far beyond any useful weight; the solvers lose the paths
            raise InvalidParameterError(
                "The 'init' parameter of MaxEntIOC must have entries in [-1e+10, 1e+10]. Got "
                f"max |init| = {np.abs(w0).max():.3g} instead."
            )
        for graph in {id(x.graph): x.graph for x in demos}.values():
            try:
                graph.edge_costs(w0)
            except InvalidParameterError as err:
                raise InvalidParameterError(
                    f"The 'init' parameter of MaxEntIOC gives unusable edge costs ({err}). Start "
                    "from smaller weights, or init=None."
                ) from None
        if (self.optimizer == "eg" or self.positive) and np.any(w0 < 0):
            raise InvalidParameterError(
                "The 'init' parameter of MaxEntIOC must be non-negative when positive=True or "
                f"optimizer='eg'. Got min {w0.min():.3g} instead."
            )
        groups = group_demonstrations(demos)
        n = len(demos)
        warm: dict[tuple[int, int], Any] = {}

        def fun(w: np.ndarray) -> tuple[float, np.ndarray]:
            return grouped_objective(w, groups, n, self.l2, self.horizon, 1e-10, warm)

        if self.executor is not None:
            fun = parallel_objective(self.executor, groups, n, self.l2, self.horizon, 1e-10)

        if self.init is None:
            # Ones may lie where the partition function diverges (cheap edges, many loops): double
            # them until it is finite. Scaling every weight up only raises the costs.
            for _ in range(30):
                if np.isfinite(fun(w0)[0]):
                    break
                w0 = 2.0 * w0
        if fun(w0)[0] == np.inf:
            raise DivergenceError(
                "the MaxEnt partition function diverges at the starting weights (or some cost is "
                "negative): start from larger weights with init=..., or pass horizon=T."
            )
        on_record = self._optimizer_callback(callback, "fit")
        if self.optimizer == "eg":
            res: OptimizeResult = exponentiated_gradient(
                fun, np.maximum(w0, 1e-8), step=self.step, max_iter=self.max_iter, tol=self.tol,
                progress=self.progress, desc="MaxEntIOC (EG)", callback=on_record,
            )  # fmt: skip
        else:
            bounds = [(0.0, None)] * d if self.positive else None
            res = lbfgs(
                fun, w0, bounds=bounds, max_iter=self.max_iter, tol=self.tol,
                progress=self.progress, desc="MaxEntIOC (L-BFGS)", callback=on_record,
            )  # fmt: skip
        self._finish_fit({"fit": res}, final=res)
        return self

    # ------------------------------------------------------------------------------- prediction
    def costs(self, graph: Graph) -> np.ndarray:
        """Learned edge costs of ``graph``, shape (E,)."""
        w = self._check_fitted()
        if not isinstance(graph, Graph):
            raise InvalidParameterError(
                f"graph must be a hioc.Graph; got {type(graph).__name__}. Build one with "
                "hioc.Graph.from_edges(...) or Graph.from_grid(...)."
            )
        if graph.n_features != w.size:
            raise InvalidParameterError(
                f"the graph has {graph.n_features} features but this MaxEntIOC was fitted with "
                f"{w.size}; give a graph with the same features."
            )
        return graph.edge_costs(w)

    def objective(
        self, demos: Sequence[Demonstration], weights: Any = None
    ) -> tuple[float, np.ndarray]:
        """Mean NLL (with the L2 term) and its gradient at ``weights`` (default: the fitted ones)."""
        w = self._check_fitted() if weights is None else weights
        return maxent_objective(w, demos, l2=self.l2, horizon=self.horizon)

    def log_likelihood(self, demos: Sequence[Demonstration]) -> np.ndarray:
        """Log-probability of every demonstration under the fitted model, shape (n,)."""
        w = self._check_fitted()
        demos = _check_demos(demos, "log_likelihood")
        cache: dict[tuple[int, int], Any] = {}
        out = np.empty(len(demos))
        for i, demo in enumerate(demos):
            key = (id(demo.graph), demo.goal)
            costs = demo.graph.edge_costs(w)
            if key not in cache:
                cache[key] = soft_cost_to_go(demo.graph, costs, demo.goal, self.horizon)
            out[i] = path_log_probability(
                demo.graph, costs, demo.nodes, self.horizon, values=cache[key]
            )
        return out

    def policy(self, graph: Graph, goal: int) -> np.ndarray:
        """Next-edge probabilities of every edge given its tail, towards ``goal``, shape (E,)."""
        return soft_policy(graph, self.costs(graph), goal, self.horizon)

    def sample(
        self, graph: Graph, start: int, goal: int, n: int, rng: np.random.Generator
    ) -> list[np.ndarray]:
        """``n`` paths sampled from the fitted model."""
        return sample_paths(graph, self.costs(graph), start, goal, n, rng, self.horizon)

    def most_likely_path(self, graph: Graph, start: int, goal: int) -> np.ndarray:
        """The most probable (cheapest) path under the fitted costs."""
        return most_likely_path(graph, self.costs(graph), start, goal, self.horizon)
