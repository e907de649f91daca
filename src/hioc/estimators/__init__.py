"""hioc's estimators, all on one base (:class:`hioc.estimators.base.Estimator`, the contract)."""

from hioc.estimators.base import Estimator
from hioc.estimators.maxent import MaxEntIOC, maxent_objective

__all__ = ["Estimator", "MaxEntIOC", "maxent_objective"]
