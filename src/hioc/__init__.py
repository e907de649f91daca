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
    InvalidParameterError,
    NoPathError,
    NotFittedError,
)
from hioc.graph import Demonstration, Graph

__version__ = "0.1.0"

__all__ = [
    "ConvergenceError",
    "Demonstration",
    "DivergenceError",
    "Graph",
    "HiocError",
    "InvalidDemonstrationError",
    "InvalidGraphError",
    "InvalidParameterError",
    "NoPathError",
    "NotFittedError",
    "__version__",
]
