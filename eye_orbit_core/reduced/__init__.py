"""A hyper-reduced model of an FE problem: tissue displacement u_rest + V q on a POD basis,
rigid bodies exact, internal forces from ECSW-sampled units, mass projected once
(docs/rom.md)."""
from .basis import pod
from .integrator import DenseSymmetricSolver, ReducedGeneralizedAlpha, SecantSolver
from .nnls import NNLSResult, nnls
from .reduced_model import ModelMismatchError, ReducedModel
from .reduced_problem import ReducedProblem, ReducedState, Sampling
from .train import train

__all__ = ["pod", "nnls", "NNLSResult", "ReducedProblem", "ReducedState", "Sampling", "ReducedGeneralizedAlpha",
           "DenseSymmetricSolver", "SecantSolver", "ReducedModel", "ModelMismatchError", "train"]
