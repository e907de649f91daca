"""Demonstrations on a tabular MDP: the states visited and the actions taken, from time 0."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from hioc.errors import InvalidDemonstrationError
from hioc.mdp.record import TabularMDP

__all__ = ["MDPTrajectory"]


@dataclass(frozen=True, eq=False)
class MDPTrajectory:
    """One demonstrated episode ``s_0, a_0, s_1, a_1, ..., s_{T-1}, a_{T-1} [, s_T]``.

    Parameters
    ----------
    mdp : TabularMDP
        The MDP the episode ran in.
    states : array of int, shape (T,) or (T + 1,)
        Visited states; the optional last one is where the episode stopped (it takes no action).
    actions : array of int, shape (T,)
        Action taken in each of the first ``T`` states, ``T >= 1``.

    Every action must be available in its state, no action may be taken in a terminal state, every
    recorded successor must have positive probability, and with a finite horizon ``T <= H``.
    A shorter episode is a prefix: its likelihood marginalises over what came after it.
    """

    mdp: TabularMDP
    states: np.ndarray
    actions: np.ndarray

    def __post_init__(self) -> None:
        mdp = self.mdp
        if not isinstance(mdp, TabularMDP):
            raise InvalidDemonstrationError(
                f"mdp must be a hioc.mdp.TabularMDP; got {type(mdp).__name__}."
            )
        s = _ids("states", self.states, mdp.n_states)
        a = _ids("actions", self.actions, mdp.n_actions)
        T = a.size
        if T < 1 or s.size not in (T, T + 1):
            raise InvalidDemonstrationError(
                f"a trajectory needs T >= 1 actions and T or T + 1 states; got {s.size} states and "
                f"{T} actions."
            )
        if mdp.horizon is not None and T > mdp.horizon:
            raise InvalidDemonstrationError(
                f"the trajectory takes {T} actions, more than the MDP's horizon {mdp.horizon}."
            )
        acting = s[:T]
        term = np.flatnonzero(mdp.terminal[acting])
        if term.size:
            t = int(term[0])
            raise InvalidDemonstrationError(
                f"step {t} takes action {int(a[t])} in terminal state {int(acting[t])}; end the "
                "trajectory there."
            )
        ok = mdp.available[acting, a]
        if not ok.all():
            t = int(np.flatnonzero(~ok)[0])
            raise InvalidDemonstrationError(
                f"step {t}: action {int(a[t])} is not available in state {int(acting[t])}."
            )
        if s.size > 1:
            sa = acting[: s.size - 1].astype(np.int64) * mdp.n_actions + a[: s.size - 1]
            for t, (row, nxt) in enumerate(zip(sa, s[1:], strict=True)):
                lo, hi = mdp.indptr[row], mdp.indptr[row + 1]
                if not np.any(mdp.next_states[lo:hi] == nxt):
                    raise InvalidDemonstrationError(
                        f"step {t}: state {int(acting[t])}, action {int(a[t])} cannot lead to state "
                        f"{int(nxt)} (probability 0)."
                    )
        s.setflags(write=False)
        a.setflags(write=False)
        object.__setattr__(self, "states", s)
        object.__setattr__(self, "actions", a)

    @property
    def n_steps(self) -> int:
        """Number of actions ``T``."""
        return int(self.actions.size)

    def state_actions(self) -> np.ndarray:
        """Flat state-action ids ``s_t * A + a_t`` of the ``T`` steps, (T,) int64."""
        return self.states[: self.n_steps] * self.mdp.n_actions + self.actions

    def feature_counts(self, discount: float | None = None) -> np.ndarray:
        """Sum over the steps of the expected features of ``(s_t, a_t)`` (d,), optionally discounted."""
        f = self.mdp.features()[self.state_actions()]
        if discount is None:
            return f.sum(axis=0)
        return (discount ** np.arange(self.n_steps)) @ f


def _ids(name: str, values: Any, n: int) -> np.ndarray:
    v = np.array(values, copy=True)
    if v.ndim != 1 or (v.size and not np.issubdtype(v.dtype, np.integer)):
        raise InvalidDemonstrationError(f"{name} must be a 1-D integer array; got {v!r}.")
    v = v.astype(np.int64)
    bad = np.flatnonzero((v < 0) | (v >= n))
    if bad.size:
        raise InvalidDemonstrationError(
            f"{name}[{int(bad[0])}] = {int(v[bad[0]])} lies outside 0..{n - 1}."
        )
    return v
