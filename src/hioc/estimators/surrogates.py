"""The losses of the Gibbs / IOHC model (paper 000): the NLL of Eq. 3 and its convex surrogates.

:func:`gibbs_policy` is the policy of Eq. 1-2 and :func:`gibbs_nll` the negative log-likelihood of
Eq. 3; the convex surrogates of Sec. 4 are each a ``(loss, grad)`` function of the same ``w``:

* :func:`perceptron_loss`, ``h(w) = sum_i C(xi_i) - min_xi C(xi)`` (Eq. 6), a convex lower bound;
* :func:`expert_augmentation_loss` (Sec. 4.2), the expert's energy replaced by the cost of the rest
  of its own trajectory: a convex upper bound of ``l``;
* :func:`soft_backup_loss` (Algorithm 2, Theorem 4.1), the expert's ``J`` replaced by soft backups
  along its trajectory.

**Note on Eq. 9.** The paper states ``h <= l <= l~ <= h + |xi| log |A|``. Because the soft backup
lowers the energy of the expert's action (``J~ <= J``), the modified policy gives the expert's
actions *more* probability, and in fact ``h <= l~ <= l <= h + |xi| log |A|``: the soft-backup
objective is a convex *lower* bound that lies between the perceptron and the NLL. The tests check
the ordering that holds (and show that ``l <= l~`` fails on random instances).

Every function here is the paper's objective as printed: a **sum**
over the decisions of all trajectories (no regulariser). :class:`hioc.GibbsIOC` divides by the
number of trajectories. The bounds need complete action sets (every action set holds a first step
of a shortest path, as with :func:`hioc.decisions_from_path`'s out-edges) and trajectories that are
chains of decisions ending at the goal (:meth:`DecisionSet.require_chains`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hioc._validation import check_param
from hioc.decision_set import DecisionSet, segment_log_partition
from hioc.errors import InvalidParameterError

__all__ = [
    "SURROGATES",
    "expert_augmentation_loss",
    "gibbs_nll",
    "gibbs_policy",
    "perceptron_loss",
    "soft_backup_loss",
]


def gibbs_policy(data: DecisionSet, w: Any, *, log: bool = False) -> list[np.ndarray]:
    """The Gibbs / IOHC policy ``p(a | o)`` of Eq. 1 and 2 at every decision.

    Parameters
    ----------
    data : DecisionSet
    w : array, shape (k + d,)
        ``(w_v; w_c)``.
    log : bool, default False
        Return ``log p(a | o) = -E~(o, a) - log sum_a' exp(-E~(o, a'))``, computed in log space
        from the energies (a segment log-sum-exp), so it stays finite where ``p`` underflows to 0.

    Returns
    -------
    list of arrays, one per decision, each of shape (n_actions,): probabilities summing to one, or
    their logarithms with ``log=True``.
    """
    _check_data(data, "gibbs_policy")
    if not isinstance(log, (bool, np.bool_)):
        raise InvalidParameterError(f"log must be True or False; got {log!r}.")
    wv, wc = data.split_weights(w)
    energies = data.energies(data.evaluate(wc, trees=False), wv)
    lse, p = segment_log_partition(energies, data.offsets)
    if log:
        return data.split(-energies - np.repeat(lse, np.diff(data.offsets)))
    return data.split(p)


def gibbs_nll(data: DecisionSet, w: Any, l2: float = 0.0) -> tuple[float, np.ndarray]:
    """Negative log-likelihood of Eq. 3 (summed over decisions) and its (sub)gradient.

    ``l(w) = sum_t E~(o_t, a_t) + log sum_a exp(-E~(o_t, a)) + l2 / 2 ||w||^2`` with gradient
    ``sum_t G(o_t, a_t) - E_p[G(o_t, a)] + l2 w``, ``G = (f_v; F*)`` (Sec. 2.3). Where shortest
    paths tie, the tree's path gives a valid subgradient.

    Parameters
    ----------
    data : DecisionSet
    w : array, shape (k + d,)
    l2 : float
        Regularisation ``lambda >= 0``.

    Returns
    -------
    loss : float
    grad : array, shape (k + d,)
    """
    _check_data(data, "gibbs_nll")
    l2 = float(check_param("gibbs_nll", "l2", l2, float, 0.0, None, closed="left"))
    wv, wc = data.split_weights(w)
    w = np.concatenate([wv, wc])
    ev = data.evaluate(wc)
    energies = data.energies(ev, wv)
    lse, p = segment_log_partition(energies, data.offsets)
    loss = float(np.sum(energies[data.chosen] + lse)) + 0.5 * l2 * float(w @ w)
    beta = -p
    beta[data.chosen] += 1.0  # 1[a = a_t] - p(a | o_t)
    grad_v = data.value_matrix.T @ beta
    grad_c = data.cost_gradient(ev, beta, beta)
    return loss, np.concatenate([grad_v, grad_c]) + l2 * w


def _check_data(data: Any, owner: str) -> None:
    if not isinstance(data, DecisionSet):
        raise InvalidParameterError(
            f"{owner} takes a hioc.DecisionSet (DecisionSet(trajectories, value_features)); got "
            f"{type(data).__name__}."
        )


def _chain_start(data: Any, w: Any, owner: str, objective: str) -> tuple[np.ndarray, Any]:
    """The checks and the first steps of a Sec. 4 surrogate: ``(w_v, evaluation)``.

    ``data`` must be a DecisionSet of chains of decisions (``objective`` names the loss in the
    error); the evaluation holds the action costs and cost-to-go under the cost weights.
    """
    _check_data(data, owner)
    data.require_chains(objective)
    wv, wc = data.split_weights(w)
    return wv, data.evaluate(wc)


def _chain_gradient(data: DecisionSet, ev: Any, coef: np.ndarray, c_phi: np.ndarray) -> np.ndarray:
    """``(grad_v; grad_c)`` of a surrogate whose energies enter with weights ``coef``.

    The value weights' gradient is ``value_matrix.T @ coef``; the cost weights' is the cost
    gradient with ``c_phi`` on the actions' own features and ``coef`` on the cost-to-go of every
    action but the chosen one (whose energy holds no tree term).
    """
    c_tree = coef.copy()
    c_tree[data.chosen] = 0.0
    return np.concatenate([data.value_matrix.T @ coef, data.cost_gradient(ev, c_phi, c_tree)])


def perceptron_loss(data: DecisionSet, w: Any) -> tuple[float, np.ndarray]:
    """Perceptron objective ``h(w) = sum_i C(xi_i) - min_xi C(xi)`` (Eq. 6), a convex lower bound.

    ``C(xi_i)`` is the cost of the demonstrated trajectory (its actions' paths) and the minimum is
    ``J(s_1)``, the cost-to-go of its first node. Value weights do not enter (their gradient is 0).
    Degenerate as an objective: ``w_c = 0`` minimises it (the paper's footnote 2).

    Returns
    -------
    loss : float
    grad : array, shape (k + d,)
    """
    wv, ev = _chain_start(data, w, "perceptron_loss", "the perceptron objective (Eq. 6)")
    first = data.is_first
    loss = float(np.sum(ev.action_cost[data.chosen]) - np.sum(ev.node_value[first]))
    c_phi = np.zeros(data.n_actions_total)
    c_phi[data.chosen] = 1.0
    node_mass = np.where(first, -1.0, 0.0)
    grad_c = data.cost_gradient(ev, c_phi, np.zeros(data.n_actions_total), node_mass)
    return loss, np.concatenate([np.zeros(wv.size), grad_c])


def expert_augmentation_loss(data: DecisionSet, w: Any) -> tuple[float, np.ndarray]:
    """Expert-augmentation objective (Sec. 4.2), a convex upper bound of the NLL.

    The energy of the expert's action at step ``t`` becomes the cost of the rest of the expert's own
    trajectory, ``w_v . f_v(o_t, a_t) + sum_{tau >= t} C(o_tau, a_tau)`` (linear in ``w``),
    instead of ``w_v . f_v + C(o_t, a_t) + J(s_{t+1})``; the other actions keep their Eq. 2
    energies. Since ``J(s_{t+1})`` is at most the cost of the expert's remaining path, the
    expert's action loses probability and the NLL of this policy bounds ``l``
    from above. It is convex: linear minus a soft-min of concave functions.

    Returns
    -------
    loss : float
    grad : array, shape (k + d,)
    """
    wv, ev = _chain_start(
        data, w, "expert_augmentation_loss", "the expert-augmentation objective (Sec. 4.2)"
    )
    energies = data.energies(ev, wv)
    chosen_cost = ev.action_cost[data.chosen]
    # Suffix sums along every trajectory: sum_{tau >= t} C(o_tau, a_tau).
    suffix = data.suffix_sum(chosen_cost)
    value = data.value_matrix[data.chosen] @ wv if wv.size else 0.0
    energies[data.chosen] = value + suffix
    lse, p = segment_log_partition(energies, data.offsets)
    loss = float(np.sum(energies[data.chosen] + lse))
    beta = -p
    beta[data.chosen] += 1.0
    # The chosen energy at t holds C(a_tau) for all tau >= t: a_tau's phi gets sum_{t <= tau}
    # beta_t.
    c_phi = beta.copy()
    c_phi[data.chosen] = data.prefix_sum(beta[data.chosen])
    return loss, _chain_gradient(data, ev, beta, c_phi)


def soft_backup_loss(data: DecisionSet, w: Any) -> tuple[float, np.ndarray]:
    """Soft-backup objective ``l~(w)`` of Algorithm 2 and Theorem 4.1 (convex), with value features.

    Backward along every trajectory (Algorithm 2), with ``J~ = 0`` at the goal,

        J~(o_t) = -log( sum_{a != a_t} exp(-E~(o_t, a))
                        + exp(-w_v . f_v(o_t, a_t) - C(o_t, a_t) - J~(o_{t+1})) ),            (7)

    and ``l~(w) = sum_t [w_v . f_v(o_t, a_t) + C(o_t, a_t)] - J~(o_1)`` (Theorem 4.1). With complete
    action sets and ``w_v = 0``: ``h(w) <= l~(w) <= l(w) <= h(w) + |xi| log |A|`` (the paper's Eq. 9
    puts ``l~`` above ``l``; see the module docstring).

    Returns
    -------
    loss : float
    grad : array, shape (k + d,)
    """
    wv, ev = _chain_start(data, w, "soft_backup_loss", "the soft-backup objective (Algorithm 2)")
    energies = data.energies(ev, wv)
    n_dec = data.n_decisions
    sizes = np.diff(data.offsets)
    # log alpha_t = log sum_{a != a_t} exp(-E~) (line 5), by masking the chosen action out.
    masked = energies.copy()
    masked[data.chosen] = np.inf
    m = np.minimum.reduceat(masked, data.offsets[:-1])
    safe_m = np.where(np.isfinite(m), m, 0.0)
    z = np.exp(-(masked - np.repeat(safe_m, sizes)))
    s = np.add.reduceat(z, data.offsets[:-1])
    with np.errstate(divide="ignore"):
        log_alpha = np.where(s > 0, -safe_m + np.log(s), -np.inf)
    value = data.value_matrix[data.chosen] @ wv if wv.size else np.zeros(n_dec)
    c_chosen = value + ev.action_cost[data.chosen]  # E + C of the expert's action (line 6)
    j_soft = np.zeros(n_dec)
    log_p_chosen = np.zeros(n_dec)
    nxt = np.arange(n_dec) + 1
    for lvl in range(int(data.steps_to_end.max()) + 1):
        idx = np.flatnonzero(data.steps_to_end == lvl)
        j_next = np.zeros(idx.size) if lvl == 0 else j_soft[nxt[idx]]
        a2 = -(c_chosen[idx] + j_next)
        j_soft[idx] = -np.logaddexp(log_alpha[idx], a2)  # line 7
        log_p_chosen[idx] = a2 + j_soft[idx]
    first = data.is_first
    loss = float(np.sum(c_chosen) - np.sum(j_soft[first]))
    # Gradient: grad J~(o_1) = sum_t pi_t [sum_{a != a_t} p~_ta G_a + p~_t,chosen g_t] with
    # pi_t = prod_{tau < t} p~_tau,chosen (exclusive cumulative product along the trajectory).
    log_pi = data.prefix_sum(log_p_chosen) - log_p_chosen
    pi = np.exp(log_pi)
    p_tilde = np.exp(-energies + np.repeat(j_soft, sizes))  # for a != a_t
    coef = -np.repeat(pi, sizes) * p_tilde
    coef[data.chosen] = 1.0 - np.exp(log_pi + log_p_chosen)  # 1 - pi_{t+1}, on (f_v; phi) only
    return loss, _chain_gradient(data, ev, coef, coef)


#: The surrogates by the names GibbsIOC's ``surrogate_init`` takes.
SURROGATES = {
    "perceptron": perceptron_loss,
    "expert_augmentation": expert_augmentation_loss,
    "soft_backup": soft_backup_loss,
}
