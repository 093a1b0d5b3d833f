"""PETS-style probabilistic ensembles of Gaussian MLPs (Chua et al. 2018).

Layout (one concern per module):

- :mod:`.network`: :func:`fit_gaussian_ensemble` (torch, batched members) and
  :class:`GaussianEnsemble` (numpy weights: predicting, saving and loading need no torch),
  independent of pushing;
- :mod:`.model`: :class:`ProbabilisticEnsemble`, the forward models ``PE-G`` / ``-GA`` /
  ``-GAE`` with trajectory sampling (TS-infinity);
- :mod:`.bench`: :func:`bench_ensemble`, the speed figures.
"""

from __future__ import annotations

from forward_models.ensemble.model import ProbabilisticEnsemble
from forward_models.ensemble.network import GaussianEnsemble, fit_gaussian_ensemble

__all__ = ["GaussianEnsemble", "ProbabilisticEnsemble", "fit_gaussian_ensemble"]
