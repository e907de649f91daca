"""hioc's estimators, all on one base (:class:`hioc.estimators.base.Estimator`, the contract)."""

from hioc.estimators.base import Estimator
from hioc.estimators.manipulation import MultiSceneMaxEntIOC, SceneGraph
from hioc.estimators.maxent import MaxEntIOC, maxent_objective
from hioc.estimators.mce import MCEIOC, mce_objective

__all__ = [
    "MCEIOC",
    "Estimator",
    "MaxEntIOC",
    "MultiSceneMaxEntIOC",
    "SceneGraph",
    "maxent_objective",
    "mce_objective",
]
