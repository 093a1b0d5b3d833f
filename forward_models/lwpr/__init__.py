"""LWPR: Locally Weighted Projection Regression (Vijayakumar, D'Souza & Schaal 2005).

``LWPR(n_in, n_out)`` is the incremental regression core: ``update(x, y)``,
``predict(X)``, ``predict_conf(X)``, ``save`` / ``load`` and ``to_arrays`` /
``from_arrays`` (no pickle).  ``forward_models.lwpr.bench.run_bench()`` prints its speed.
The optional ``numba`` package makes it about six times faster.
"""

from __future__ import annotations

from .core import LWPR

__all__ = ["LWPR"]
