"""hioc: inverse optimal control on graphs.

Learn cost functions from demonstrated behaviour (MaxEnt IOC, Gibbs IOC, inverse optimal heuristic
control) and use them to predict and generate behaviour. See the README and ``docs/`` for a tour.
"""

from hioc.errors import (
    ConvergenceError,
    DivergenceError,
    HiocError,
    InvalidDemonstrationError,
    InvalidGraphError,
    InvalidMDPError,
    InvalidParameterError,
    NoPathError,
    NotFittedError,
)
from hioc.estimators.maxent import MaxEntIOC, maxent_objective
from hioc.estimators.mce import MCEIOC
from hioc.gibbs import (
    Decision,
    DecisionSet,
    GibbsIOC,
    decisions_from_path,
    gibbs_nll,
    gibbs_policy,
)
from hioc.graph import Demonstration, Graph
from hioc.mdp import MDPTrajectory, TabularMDP
from hioc.planning import (
    CostToGo,
    SoftCostToGo,
    cost_to_go,
    expected_edge_visits,
    most_likely_path,
    path_log_probability,
    sample_paths,
    soft_cost_to_go,
    soft_policy,
)

__version__ = "0.1.0"

__all__ = [
    "MCEIOC",
    "ConvergenceError",
    "CostToGo",
    "Decision",
    "DecisionSet",
    "Demonstration",
    "DivergenceError",
    "GibbsIOC",
    "Graph",
    "HiocError",
    "InvalidDemonstrationError",
    "InvalidGraphError",
    "InvalidMDPError",
    "InvalidParameterError",
    "MDPTrajectory",
    "MaxEntIOC",
    "NoPathError",
    "NotFittedError",
    "SoftCostToGo",
    "TabularMDP",
    "__version__",
    "cost_to_go",
    "decisions_from_path",
    "expected_edge_visits",
    "gibbs_nll",
    "gibbs_policy",
    "maxent_objective",
    "most_likely_path",
    "path_log_probability",
    "sample_paths",
    "soft_cost_to_go",
    "soft_policy",
]
