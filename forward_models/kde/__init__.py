"""Kernel density forward models of Kopicki et al.: ``KDE`` (joint) and ``KDEF`` (factorised).

Layout (one concern per module):

- :mod:`.density`: kernel sets, Silverman bandwidths, KD-tree top-r, the numba log-density
  of a population against each factor's top kernels;
- :mod:`.optimise`: differential evolution vectorised over the whole batch of queries
  (and the SciPy per-query variant it was measured against);
- :mod:`.step`: one step as arrays (the factors' top kernels per query), its objective,
  the factors' draws and the importance-weighted mean;
- :mod:`.model`: the shared predictor machinery (fitting the kernel sets, the batched
  step, the log density);
- :mod:`.predictors`: ``KDEF`` and ``KDE``, their 18 registered names (``KDE-Ge`` ...
  ``KDEF-GAEv``) and :func:`select_bandwidth_scale`;
- :mod:`.bench`: :func:`bench_kdef`, the speed figures.
"""

from forward_models.kde.bench import bench_kdef
from forward_models.kde.predictors import KDE, KDEF, select_bandwidth_scale

__all__ = ["KDE", "KDEF", "bench_kdef", "select_bandwidth_scale"]
