"""Tabular stochastic MDPs and maximum causal entropy inference.

* :class:`TabularMDP`: sparse transitions (CSR over state-action pairs), features, initial
  distribution, terminal states, discount and horizon; built from dense arrays, a hioc ``Graph`` or a
  seals / gymnasium tabular environment.
* :func:`mce_values`, :func:`mce_occupancy`: the soft Bellman backup over expectations (Ziebart 2010)
  and the forward pass, finite or infinite horizon, compiled with numba.
* :class:`MDPTrajectory`, :func:`mce_log_likelihood`, :func:`mce_gradient`: demonstrations, their causal
  log-likelihood and its exact gradient with respect to any per-state or per-state-action reward.

The MCE IOC estimator built on these lives in :mod:`hioc.estimators.mce`. See docs/mdp.md.
"""

from hioc.mdp.inference import (
    Occupancy,
    SoftValues,
    check_reward,
    mce_gradient,
    mce_log_likelihood,
    mce_occupancy,
    mce_values,
)
from hioc.mdp.record import TabularMDP
from hioc.mdp.sampling import sample_trajectories, slippery_grid
from hioc.mdp.trajectory import MDPTrajectory

__all__ = [
    "MDPTrajectory",
    "Occupancy",
    "SoftValues",
    "TabularMDP",
    "check_reward",
    "mce_gradient",
    "mce_log_likelihood",
    "mce_occupancy",
    "mce_values",
    "sample_trajectories",
    "slippery_grid",
]
