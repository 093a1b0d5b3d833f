"""LWPR: Locally Weighted Projection Regression (Vijayakumar, D'Souza & Schaal 2005).

Layout (one concern per module):

- :mod:`.core`: ``LWPR(n_in, n_out)``, the incremental regression core (``update``,
  ``predict``, ``predict_conf``, ``save`` / ``load``, ``to_arrays`` / ``from_arrays``, no
  pickle);
- :mod:`.receptive_field`: one receptive field's PLS regression and distance metric;
- :mod:`._jit`: the numba kernels of the hot loops (the numpy code in ``receptive_field``
  is their reference twin);
- :mod:`.model`: :class:`LWPRModel`, the forward models ``LWPR-G`` / ``-GA`` / ``-GAE``;
- :mod:`.bench`: the speed figures.
"""

from __future__ import annotations

from forward_models.lwpr.core import LWPR
from forward_models.lwpr.model import LWPRModel

__all__ = ["LWPR", "LWPRModel"]
