"""ctxfilter — context sets from dynamic control models.

The dynamics an agent's own controllers elicit identify its situation: a bank of
stochastic, locally linear phase-space models (each with a domain and bounded noise)
and a jitted filter that keeps the *context set* — the models that can still explain
every observation — and a Bayesian belief over them.  After Coelho & Grupen, *Dynamic
Control Models as State Abstractions* (1998).
"""

from .bank import ModelBank
from .domains import Box, Domain, Ellipsoid, Polytope
from .errors import (CtxfilterError, EmptyContextError, FileFormatError, ParameterTypeError,
                     ValidationError)
from .filter import ContextFilter, ContextRegistry, FilterResult, Prediction, filter_batch
from .graph import ContextGraph
from .models import LinearPhaseModel, MarkovModel
from .noise import BoxTruncatedGaussian, Noise, TruncatedGaussian, UniformNoise
from .effective import effective_bank
from .fitting import DegenerateTrialError, FitReport, equivalence_pvalue, fit_bank, fit_model, holdout_coverage
from .phase import PhaseEstimator
from .sampling import Coverage, SamplingReport, explained_fraction, sample_behavior, sample_until, trial_seed
from .trials import Trial, TrialSet

__version__ = "0.1.0"

__all__ = [
    "Box", "BoxTruncatedGaussian", "ContextFilter", "ContextGraph", "ContextRegistry", "CtxfilterError", "Domain",
    "Ellipsoid", "EmptyContextError", "FileFormatError", "FilterResult", "LinearPhaseModel", "MarkovModel",
    "ModelBank", "Noise", "ParameterTypeError", "Polytope", "Prediction", "Trial", "TruncatedGaussian",
    "UniformNoise", "ValidationError", "filter_batch", "__version__",
    "TrialSet", "DegenerateTrialError", "equivalence_pvalue", "fit_bank", "fit_model", "PhaseEstimator", "Coverage",
    "SamplingReport", "explained_fraction", "sample_behavior", "sample_until", "trial_seed",
    "effective_bank", "FitReport", "holdout_coverage",
]
