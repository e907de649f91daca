"""Sampling episodes from the MCE policy, and a stochastic gridworld to sample them in."""

from __future__ import annotations

from typing import Any

import numpy as np

from hioc.errors import InvalidMDPError
from hioc.mdp import kernels as K
from hioc.mdp.inference import SoftValues
from hioc.mdp.record import TabularMDP
from hioc.mdp.trajectory import MDPTrajectory

__all__ = ["sample_trajectories", "slippery_grid"]

# stay, up, down, left, right
_MOVES = np.array([[0, 0], [-1, 0], [1, 0], [0, -1], [0, 1]])


def slippery_grid(
    height: int,
    width: int,
    *,
    slip: float = 0.2,
    n_terrains: int = 4,
    patch: int = 8,
    horizon: int | None = 100,
    discount: float = 1.0,
    start: str = "corner",
    rng: np.random.Generator,
) -> TabularMDP:
    """A ``height x width`` gridworld with 5 actions (stay, up, down, left, right) that slip.

    An action moves as intended with probability ``1 - slip`` and in each of the other four
    directions with ``slip / 4`` (moves off the grid stay put), so every state-action pair has up to
    five successors: ``nnz`` is about ``25 S``. State features: one-hot terrain types drawn per
    ``patch x patch`` block, then a constant feature (d = n_terrains + 1). ``start``: "corner" (the
    top-left cell) or "uniform" (every cell alike).
    """
    for name, v in (("height", height), ("width", width), ("n_terrains", n_terrains),
                    ("patch", patch)):  # fmt: skip
        if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
            raise InvalidMDPError(f"{name} must be an int >= 1; got {v!r}.")
    if start not in ("corner", "uniform"):
        raise InvalidMDPError(f"start must be 'corner' or 'uniform'; got {start!r}.")
    if not 0.0 <= slip <= 1.0:
        raise InvalidMDPError(f"slip must be a probability in [0, 1]; got {slip!r}.")
    S, A = height * width, 5
    rows, cols = np.divmod(np.arange(S), width)
    # successor of every (state, direction): (S, 5)
    r2 = np.clip(rows[:, None] + _MOVES[None, :, 0], 0, height - 1)
    c2 = np.clip(cols[:, None] + _MOVES[None, :, 1], 0, width - 1)
    succ = (r2 * width + c2).astype(np.int32)
    # action a reaches direction k with probability (1 - slip) if k == a else slip / 4
    probs = np.full((A, 5), slip / 4.0)
    np.fill_diagonal(probs, 1.0 - slip)
    n_per = int((probs[0] > 0).sum())  # the same count for every action
    nxt = np.broadcast_to(succ[:, None, :], (S, A, 5))
    p = np.broadcast_to(probs[None], (S, A, 5))
    if n_per < 5:
        mask = np.broadcast_to(probs[None] > 0, (S, A, 5))
        nxt, p = nxt[mask], p[mask]
    indptr = np.arange(0, S * A * n_per + 1, n_per, dtype=np.int64)
    terrain_blocks = rng.integers(0, n_terrains, ((height + patch - 1) // patch,
                                                  (width + patch - 1) // patch))  # fmt: skip
    terrain = terrain_blocks[rows // patch, cols // patch]
    feats = np.zeros((S, n_terrains + 1))
    feats[np.arange(S), terrain] = 1.0
    feats[:, -1] = 1.0
    return TabularMDP(
        S, A, indptr, np.ascontiguousarray(nxt).ravel(), np.ascontiguousarray(p).ravel(),
        initial=np.full(S, 1.0 / S) if start == "uniform" else None, horizon=horizon,
        discount=discount, state_features=feats,
    )  # fmt: skip


def sample_trajectories(
    mdp: TabularMDP,
    values: SoftValues,
    n: int,
    rng: np.random.Generator,
    *,
    length: int | None = None,
    start: Any = None,
) -> list[MDPTrajectory]:
    """``n`` episodes drawn from the MCE policy of ``values`` (start states from ``mdp.initial``).

    Each runs ``length`` steps (default: the horizon; required for an infinite horizon) or until it
    enters a terminal state (episodes that start in one take no action and are left out).
    ``start`` fixes the start state(s) instead.
    """
    T = mdp.horizon if length is None else int(length)
    if T is None or T < 1 or (mdp.horizon is not None and T > mdp.horizon):
        raise InvalidMDPError(
            f"length must be an int in 1..horizon ({mdp.horizon}) (required without a horizon); "
            f"got {length!r}."
        )
    S, A = mdp.n_states, mdp.n_actions
    if start is None:
        s = rng.choice(S, size=n, p=mdp.initial)
    else:
        s = np.broadcast_to(np.asarray(start, dtype=np.int64), (n,)).copy()
    states = np.full((n, T + 1), -1, np.int64)
    actions = np.full((n, T), -1, np.int64)
    states[:, 0] = s
    alive = ~mdp.terminal[s]
    V = values.values if values.finite else np.stack([values.values, values.values])
    for t in range(T):
        idx = np.flatnonzero(alive)
        if idx.size == 0:
            break
        cur = states[idx, t]
        sa = (cur[:, None] * A + np.arange(A)[None, :]).ravel()
        tt = np.full(sa.size, t if values.finite else 0, np.int64)
        q = K.step_q(mdp.indptr, mdp.next_states, mdp.probs, values.reward, mdp.discount, V, tt, sa)
        pi = np.exp(q.reshape(-1, A) - V[tt[::A], cur][:, None])
        cdf = np.cumsum(pi, axis=1)
        a = np.minimum((rng.random(idx.size)[:, None] * cdf[:, -1:] >= cdf).sum(axis=1), A - 1)
        a = np.where(pi[np.arange(idx.size), a] > 0, a, np.argmax(pi, axis=1))
        nxt = K.sample_successors(mdp.indptr, mdp.next_states, mdp.probs, cur * A + a,
                                  rng.random(idx.size))  # fmt: skip
        actions[idx, t] = a
        states[idx, t + 1] = nxt
        alive[idx] = ~mdp.terminal[nxt]
    out = []
    for i in range(n):
        k = int(np.sum(actions[i] >= 0))
        if k:  # an episode that starts in a terminal state takes no action: left out
            out.append(MDPTrajectory(mdp, states[i, : k + 1], actions[i, :k]))
    return out
