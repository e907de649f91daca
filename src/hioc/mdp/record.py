"""The tabular MDP record: sparse stochastic transitions, features, initial distribution, discount.

A :class:`TabularMDP` stores the transition law as a CSR matrix with one row per state-action pair
``sa = s * n_actions + a`` and one column per successor state, so memory and time scale with the
number of non-zero transitions, not with ``S^2 A``. An empty row means the action is not available in
that state. Terminal (absorbing) states take no action and collect no further reward.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from hioc._validation import as_float_array
from hioc.errors import InvalidMDPError
from hioc.mdp import kernels as K

__all__ = ["TabularMDP"]

ROW_TOL = 1e-9
"""A transition row must sum to one within this (absolute) tolerance."""


def _sa(n_actions: int, sa: int) -> str:
    return f"state {sa // n_actions}, action {sa % n_actions}"


@dataclass(frozen=True, eq=False)
class TabularMDP:
    """A finite MDP with sparse stochastic transitions (frozen; validated on construction).

    Build one with :meth:`from_dense`, :meth:`from_graph` or :meth:`from_gym`; the constructor takes
    the CSR arrays directly.

    Parameters
    ----------
    n_states, n_actions : int
        ``S`` and ``A``.
    indptr : array of int, shape (S * A + 1,)
        Row pointers: the successors of ``(s, a)`` are ``next_states[indptr[s*A+a]:indptr[s*A+a+1]]``.
    next_states : array of int, shape (nnz,)
        Successor state of every stored transition (a successor repeated within a row adds up).
    probs : array of float, shape (nnz,)
        ``P(s' | s, a)`` of every stored transition; every non-empty row sums to 1.
    initial : array of float, shape (S,), optional
        Initial state distribution (default: all mass on state 0).
    terminal : array of bool, shape (S,), optional
        Absorbing states where the episode ends (value 0, no action). Default: none.
    discount : float
        ``gamma`` in [0, 1]. With ``horizon=None`` (infinite horizon), 1 is allowed only when the
        process can end in a terminal state; otherwise the soft values diverge.
    horizon : int or None
        Number of actions of an episode, ``H >= 1``; None for the infinite horizon.
    state_features : array of float, shape (S, d1), optional
        Reward features of acting in a state.
    action_features : array of float, shape (S, A, d2), optional
        Reward features of a state-action pair.
    transition_features : array of float, shape (nnz, d3), optional
        Reward features of every stored transition (aligned with ``next_states``).

    The reward of ``(s, a)`` under weights ``w`` (d1 + d2 + d3,) is ``features() @ w``: the three
    blocks side by side, the transition block averaged over the successors.
    """

    n_states: int
    n_actions: int
    indptr: np.ndarray
    next_states: np.ndarray
    probs: np.ndarray
    initial: np.ndarray | None = None
    terminal: np.ndarray | None = None
    discount: float = 1.0
    horizon: int | None = None
    state_features: np.ndarray | None = None
    action_features: np.ndarray | None = None
    transition_features: np.ndarray | None = None
    _transpose: tuple = field(init=False, repr=False)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        S, A = _positive_int("n_states", self.n_states), _positive_int("n_actions", self.n_actions)
        set_(self, "n_states", S)
        set_(self, "n_actions", A)
        indptr = np.asarray(self.indptr)
        if indptr.shape != (S * A + 1,) or not np.issubdtype(indptr.dtype, np.integer):
            raise InvalidMDPError(
                f"indptr must be an integer array of shape (n_states * n_actions + 1,) = "
                f"({S * A + 1},); got shape {indptr.shape}, dtype {indptr.dtype}."
            )
        nxt, probs = np.asarray(self.next_states), np.asarray(self.probs, dtype=np.float64)
        nnz = nxt.size
        if indptr[0] != 0 or indptr[-1] != nnz or np.any(np.diff(indptr) < 0):
            raise InvalidMDPError(
                f"indptr must start at 0, be non-decreasing and end at len(next_states) = {nnz}; got "
                f"indptr[0] = {indptr[0]}, indptr[-1] = {indptr[-1]}."
            )
        if nxt.ndim != 1 or (nnz and not np.issubdtype(nxt.dtype, np.integer)):
            raise InvalidMDPError(f"next_states must be a 1-D integer array; got {nxt.dtype}.")
        if probs.shape != (nnz,):
            raise InvalidMDPError(
                f"probs must have the shape of next_states, ({nnz},); got {probs.shape}."
            )
        bad = np.flatnonzero((nxt < 0) | (nxt >= S)) if nnz else np.empty(0, int)
        if bad.size:
            k = int(bad[0])
            sa = int(np.searchsorted(indptr, k, side="right") - 1)
            raise InvalidMDPError(
                f"transition of {_sa(A, sa)} leads to state {int(nxt[k])}, outside 0..{S - 1}."
            )
        bad = np.flatnonzero(~(probs >= 0) | ~np.isfinite(probs))
        if bad.size:
            k = int(bad[0])
            sa = int(np.searchsorted(indptr, k, side="right") - 1)
            raise InvalidMDPError(
                f"transition probability P({int(nxt[k])} | {_sa(A, sa)}) = {float(probs[k])!r} must be a "
                "finite number >= 0."
            )
        counts = np.diff(indptr)
        rows = np.repeat(np.arange(S * A), counts)
        sums = np.bincount(rows, weights=probs, minlength=S * A)
        bad = np.flatnonzero((counts > 0) & (np.abs(sums - 1.0) > ROW_TOL))
        if bad.size:
            sa = int(bad[0])
            raise InvalidMDPError(
                f"the successor probabilities of {_sa(A, sa)} sum to {float(sums[sa])!r}, not 1 "
                f"({bad.size} such rows). Normalise each row (or leave it empty to make the action "
                "unavailable)."
            )
        term = np.zeros(S, bool) if self.terminal is None else np.asarray(self.terminal)
        if term.shape != (S,) or term.dtype != bool:
            raise InvalidMDPError(
                f"terminal must be a boolean array of shape ({S},); got shape {term.shape}, dtype "
                f"{term.dtype}."
            )
        available = (counts > 0).reshape(S, A)
        stuck = np.flatnonzero(~available.any(axis=1) & ~term)
        if stuck.size:
            raise InvalidMDPError(
                f"state {int(stuck[0])} has no available action and is not terminal ({stuck.size} "
                "such states). Give it a transition row or mark it in terminal=."
            )
        init = (
            np.zeros(S)
            if self.initial is None
            else as_float_array(self.initial, "initial", f"({S},)", InvalidMDPError)
        )
        if self.initial is None:
            init[0] = 1.0
        if init.shape != (S,) or not np.all(np.isfinite(init)) or np.any(init < 0):
            raise InvalidMDPError(
                f"initial must be a finite non-negative array of shape ({S},); got shape {init.shape}."
            )
        if abs(init.sum() - 1.0) > ROW_TOL:
            raise InvalidMDPError(f"initial must sum to 1; it sums to {float(init.sum())!r}.")
        gamma = self.discount
        if not isinstance(gamma, int | float | np.floating) or not 0.0 <= float(gamma) <= 1.0:
            raise InvalidMDPError(f"discount must be a float in [0, 1]; got {gamma!r}.")
        set_(self, "discount", float(gamma))
        h = self.horizon
        if h is not None:
            if isinstance(h, bool) or not isinstance(h, int | np.integer) or h < 1:
                raise InvalidMDPError(
                    f"horizon must be an int >= 1 (the number of actions of an episode) or None for "
                    f"the infinite horizon; got {h!r}."
                )
            set_(self, "horizon", int(h))
        elif self.discount == 1.0 and not term.any():
            raise InvalidMDPError(
                "an infinite horizon with discount=1 needs terminal states (otherwise every soft "
                "value is infinite); pass discount < 1, a horizon, or terminal=."
            )
        set_(self, "indptr", indptr.astype(np.int64, copy=False))
        set_(self, "next_states", nxt.astype(np.int32, copy=False))
        set_(self, "probs", probs)
        set_(self, "initial", init)
        set_(self, "terminal", term)
        set_(self, "state_features", _features("state_features", self.state_features, (S,)))
        set_(self, "action_features", _features("action_features", self.action_features, (S, A)))
        set_(self, "transition_features",
             _features("transition_features", self.transition_features, (nnz,)))  # fmt: skip
        set_(self, "_transpose", K.transpose(self.indptr, self.next_states, self.probs, S))

    # ------------------------------------------------------------------ builders
    @classmethod
    def from_dense(
        cls,
        transitions: Any,
        *,
        initial: Any = None,
        terminal: Any = None,
        discount: float = 1.0,
        horizon: int | None = None,
        state_features: Any = None,
        action_features: Any = None,
        transition_features: Any = None,
    ) -> TabularMDP:
        """Build from a dense transition tensor ``P[s, a, s']`` (S, A, S).

        Zero entries are dropped; a row of zeros makes the action unavailable. Rows of terminal
        states are ignored. ``transition_features`` is dense too, (S, A, S, d).
        """
        P = as_float_array(transitions, "transitions", "(S, A, S)", InvalidMDPError)
        if P.ndim != 3 or P.shape[0] != P.shape[2]:
            raise InvalidMDPError(
                f"transitions must have shape (n_states, n_actions, n_states); got {P.shape}."
            )
        S, A, _ = P.shape
        neg = np.argwhere(~(P >= 0))
        if neg.size:
            s, a, t = (int(v) for v in neg[0])
            raise InvalidMDPError(
                f"transition probability P({t} | state {s}, action {a}) = {float(P[s, a, t])!r} must be a "
                "finite number >= 0."
            )
        if terminal is not None:
            term = np.asarray(terminal)
            if term.shape == (S,) and term.dtype == bool:
                P = P.copy()
                P[term] = 0.0
        flat = P.reshape(S * A, S)
        rows, cols = np.nonzero(flat)
        indptr = np.zeros(S * A + 1, np.int64)
        np.cumsum(np.bincount(rows, minlength=S * A), out=indptr[1:])
        tf = None
        if transition_features is not None:
            tf = np.asarray(transition_features, dtype=np.float64)
            if tf.ndim != 4 or tf.shape[:3] != (S, A, S):
                raise InvalidMDPError(
                    f"transition_features must have shape (S, A, S, d) = ({S}, {A}, {S}, d); got "
                    f"{tf.shape}."
                )
            tf = tf.reshape(S * A, S, -1)[rows, cols]
        return cls(
            S, A, indptr, cols, flat[rows, cols], initial=initial, terminal=terminal,
            discount=discount, horizon=horizon, state_features=state_features,
            action_features=action_features, transition_features=tf,
        )  # fmt: skip

    @classmethod
    def from_graph(
        cls,
        graph: Any,
        *,
        terminal: Any,
        initial: Any = None,
        discount: float = 1.0,
        horizon: int | None = None,
    ) -> TabularMDP:
        """The deterministic MDP of a :class:`hioc.Graph`: action ``a`` of node ``s`` follows its
        ``a``-th out-edge.

        ``n_actions`` is the largest out-degree; nodes with fewer edges have the rest unavailable.
        The stored transitions are the graph's edges in the graph's order, so the graph's edge
        features (or the features of the entered node) become ``transition_features``. hioc graphs
        carry cost features: ``reward = -cost`` means weights ``-w``. ``terminal`` is a node id, a
        list of ids or a boolean mask (the goal); nodes without out-edges must be among them.
        """
        n, deg = graph.n_nodes, graph.out_degree
        A = int(max(1, deg.max(initial=0)))
        term = np.zeros(n, bool)
        t = np.asarray(terminal)
        if t.dtype == bool:
            if t.shape != (n,):
                raise InvalidMDPError(f"terminal mask must have shape ({n},); got {t.shape}.")
            term = t.copy()
        else:
            ids = np.atleast_1d(t).astype(np.int64)
            if np.any((ids < 0) | (ids >= n)):
                raise InvalidMDPError(f"terminal node ids must lie in 0..{n - 1}; got {ids}.")
            term[ids] = True
        counts = np.zeros((n, A), np.int64)
        counts[np.arange(A)[None, :] < deg[:, None]] = 1
        counts[term] = 0
        keep = ~term[graph.tails]
        indptr = np.zeros(n * A + 1, np.int64)
        np.cumsum(counts.ravel(), out=indptr[1:])
        if graph.feature_kind == "edge":
            feats = graph.edge_features
        else:
            feats = graph.node_features[graph.heads]
            feats = feats.toarray() if hasattr(feats, "toarray") else np.asarray(feats)
        return cls(
            n, A, indptr, graph.heads[keep], np.ones(int(keep.sum())), initial=initial,
            terminal=term, discount=discount, horizon=horizon,
            transition_features=np.asarray(feats, dtype=np.float64)[keep],
        )  # fmt: skip

    @classmethod
    def from_gym(
        cls, env: Any, *, horizon: int | None = None, discount: float = 1.0
    ) -> tuple[TabularMDP, np.ndarray]:
        """Read a tabular environment; returns ``(mdp, reward)``.

        Two shapes are understood, without importing either package: seals' ``TabularModelPOMDP`` /
        ``TabularModelMDP`` (``transition_matrix`` (S, A, S), ``reward_matrix``, ``horizon``,
        ``initial_state_dist``; the reward is returned as given, (S,) or (S, A), or (S, A, S)
        averaged over successors), and gymnasium's toy-text environments (``env.unwrapped.P[s][a]``
        lists of ``(prob, next_state, reward, done)``; states entered with ``done`` become terminal,
        the reward is the expected one, (S, A)). ``horizon`` defaults to the environment's.
        """
        base = getattr(env, "unwrapped", env)
        if hasattr(base, "transition_matrix"):
            P = np.asarray(base.transition_matrix, dtype=np.float64)
            reward = np.asarray(base.reward_matrix, dtype=np.float64)
            if reward.ndim == 3:
                reward = np.einsum("sat,sat->sa", P, reward)
            h = horizon if horizon is not None else getattr(base, "horizon", None)
            init = getattr(base, "initial_state_dist", None)
            return cls.from_dense(P, initial=init, discount=discount, horizon=h), reward
        if not hasattr(base, "P"):
            raise InvalidMDPError(
                f"{type(env).__name__} is not a tabular environment: it has neither "
                "transition_matrix (seals) nor P[s][a] (gymnasium toy text)."
            )
        S, A = int(base.observation_space.n), int(base.action_space.n)
        P = np.zeros((S, A, S))
        R = np.zeros((S, A))
        term = np.zeros(S, bool)
        for s in range(S):
            for a in range(A):
                for p, s2, r, done in base.P[s][a]:
                    P[s, a, s2] += p
                    R[s, a] += p * r
                    term[s2] |= bool(done) and p > 0
        init = getattr(base, "initial_state_distrib", None)
        h = (
            horizon
            if horizon is not None
            else getattr(getattr(env, "spec", None), "max_episode_steps", None)
        )
        return cls.from_dense(P, initial=init, terminal=term, discount=discount, horizon=h), R

    # ------------------------------------------------------------------ derived quantities
    @property
    def n_transitions(self) -> int:
        """Number of stored (non-zero) transitions ``nnz``."""
        return int(self.next_states.size)

    @property
    def available(self) -> np.ndarray:
        """Boolean (S, A): which actions each state offers (False everywhere in terminal states)."""
        ok = (np.diff(self.indptr) > 0).reshape(self.n_states, self.n_actions)
        return ok & ~self.terminal[:, None]

    @property
    def n_features(self) -> int:
        """Columns of :meth:`features` (0 without features)."""
        blocks = (self.state_features, self.action_features, self.transition_features)
        return sum(0 if b is None else b.shape[-1] for b in blocks)

    @cached_property
    def _feature_matrix(self) -> np.ndarray:
        S, A = self.n_states, self.n_actions
        blocks = []
        if self.state_features is not None:
            blocks.append(np.repeat(self.state_features, A, axis=0))
        if self.action_features is not None:
            blocks.append(self.action_features.reshape(S * A, -1))
        if self.transition_features is not None:
            tf = self.transition_features * self.probs[:, None]
            rows = np.repeat(np.arange(S * A), np.diff(self.indptr))
            out = np.zeros((S * A, tf.shape[1]))
            np.add.at(out, rows, tf)
            blocks.append(out)
        if not blocks:
            raise InvalidMDPError(
                "this MDP has no reward features; pass state_features, action_features or "
                "transition_features."
            )
        out = np.hstack(blocks)
        out.setflags(write=False)
        return out

    def features(self) -> np.ndarray:
        """Expected reward features of every state-action pair, shape (S * A, d), read-only."""
        return self._feature_matrix

    def rewards(self, weights: Any) -> np.ndarray:
        """Linear rewards ``features() @ w`` as an (S, A) array."""
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != (self.n_features,) or not np.all(np.isfinite(w)):
            raise InvalidMDPError(
                f"weights must be a finite array of shape ({self.n_features},); got shape {w.shape}."
            )
        return (self.features() @ w).reshape(self.n_states, self.n_actions)

    def transposed(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(tptr, tsa, tprob)``: the transitions grouped by successor state (for forward passes)."""
        return self._transpose

    def dense(self) -> np.ndarray:
        """The dense transition tensor ``P[s, a, s']`` (S, A, S); for small MDPs and tests."""
        S, A = self.n_states, self.n_actions
        P = np.zeros((S * A, S))
        rows = np.repeat(np.arange(S * A), np.diff(self.indptr))
        np.add.at(P, (rows, self.next_states), self.probs)  # repeated successors add up
        return P.reshape(S, A, S)

    def replace(self, **changes: Any) -> TabularMDP:
        """A copy with some fields changed (for example ``horizon`` or ``discount``), re-validated."""
        fields = ("n_states", "n_actions", "indptr", "next_states", "probs", "initial", "terminal",
                  "discount", "horizon", "state_features", "action_features", "transition_features")  # fmt: skip
        unknown = set(changes) - set(fields)
        if unknown:
            raise InvalidMDPError(f"unknown TabularMDP fields {sorted(unknown)}; valid: {fields}.")
        return TabularMDP(**{f: changes.get(f, getattr(self, f)) for f in fields})

    def __repr__(self) -> str:
        h = "infinite" if self.horizon is None else self.horizon
        return (
            f"TabularMDP(n_states={self.n_states}, n_actions={self.n_actions}, "
            f"n_transitions={self.n_transitions}, horizon={h}, discount={self.discount}, "
            f"terminal={int(self.terminal.sum())}, n_features={self.n_features})"
        )


def _positive_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise InvalidMDPError(f"{name} must be an int >= 1; got {value!r}.")
    return int(value)


def _features(name: str, values: Any, rows: tuple[int, ...]) -> np.ndarray | None:
    if values is None:
        return None
    f = as_float_array(values, name, str((*rows, "d")), InvalidMDPError)
    if f.ndim != len(rows) + 1 or f.shape[:-1] != rows:
        raise InvalidMDPError(f"{name} must have shape {(*rows, 'd')}; got {f.shape}.")
    bad = np.argwhere(~np.isfinite(f))
    if bad.size:
        raise InvalidMDPError(
            f"{name} has a non-finite value at index {tuple(int(i) for i in bad[0])}."
        )
    f = np.array(f, order="C", copy=True)
    f.setflags(write=False)
    return f
