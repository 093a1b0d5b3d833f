"""LWPR: Locally Weighted Projection Regression (Vijayakumar, D'Souza & Schaal 2005).

Layout (one concern per module):

- :mod:`.core`: ``LWPR(n_in, n_out)``, the incremental regression core, a facade
  (``update``, ``update_many``, ``predict``, ``predict_conf``, ``save`` / ``load``,
  ``to_arrays`` / ``from_arrays``, no pickle);
- :mod:`.validation`: its argument checks;
- :mod:`.rf_table`: the table of all receptive fields (growth, adding, pruning) and its
  screening caches;
- :mod:`.backend`: the hot loops behind one interface, compiled (numba) or numpy;
- :mod:`.receptive_field`: the RF row layout, activation kernels, PLS projections;
- :mod:`.rf_update`, :mod:`.metric_update`: the numpy update of RFs, step by step;
- :mod:`._jit`: the numba kernels, the same steps compiled (the numpy code is their
  reference twin);
- :mod:`.predict_cache`: the trustworthy RFs compacted for prediction;
- :mod:`.model`: :class:`LWPRModel`, the forward models ``LWPR-G`` / ``-GA`` / ``-GAE``;
- :mod:`.bench`: the speed figures.
"""

from __future__ import annotations

from forward_models.lwpr.core import LWPR
from forward_models.lwpr.model import LWPRModel

__all__ = ["LWPR", "LWPRModel"]
