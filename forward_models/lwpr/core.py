"""Locally Weighted Projection Regression (Vijayakumar, D'Souza & Schaal 2005).

A clean reimplementation written from the published algorithm, with the defaults of the
reference library (Klanke, Vijayakumar & Schaal 2008).  Each output
dimension has its own set of receptive fields (RFs); each RF is a locally weighted
partial-least-squares regression with a Gaussian (or bisquare) activation whose distance
metric ``D = M^T M`` is learnt by gradient descent on a leave-one-out cost.

The RFs of all outputs are rows of one table (see :mod:`.receptive_field`).  Two
implementations of the hot paths work on it: compiled numba kernels (:mod:`._jit`, the
default; numba is a required dependency) and a numpy one vectorised over the active RFs
(:func:`.receptive_field.update_rfs`), the reference twin the tests hold the kernels to,
selectable with ``LWPR(backend="numpy")``.  The kernels are several times faster
(docs/design-notes.md, "LWPR compiled kernels"; ``python -m forward_models bench lwpr``).

Serialisation (:meth:`LWPR.to_arrays`, :meth:`LWPR.save`) uses plain numeric arrays and a
JSON string; nothing is pickled.
"""

from __future__ import annotations

import json
import os
import zipfile
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from push_envs.validation import check_scalar

from .receptive_field import (
    FIELD_NAMES,
    W_UPDATE_MIN,
    LocalParams,
    RFLayout,
    activation_q,
    far_distance,
    init_rf_rows,
    kernel_weights,
    project,
    update_rfs,
)

try:  # numba is a required dependency; the fallback only keeps a broken install importable
    from . import _jit
except ImportError:  # pragma: no cover - exercised only without numba
    _jit = None  # type: ignore[assignment]

__all__ = ["FORMAT", "LWPR"]

#: Format tag written into :meth:`LWPR.to_arrays` output.
FORMAT = "lwpr-arrays-v1"
_KERNELS = ("gaussian", "bisquare")
_NEAR_DIMS = 16
"""Inputs whose partial distance screens out far RFs in an update (``LWPR._near``)."""
#: Confidence reported where no RF is active (the reference library's value).
NO_CONFIDENCE = 1e20
#: Elements of the largest temporary array of one predict chunk.
_PREDICT_BUDGET = 1 << 20


class LWPR:
    """Incremental LWPR regressor with ``n_in`` inputs and ``n_out`` outputs.

    Unlike a scikit-learn estimator, the model is incremental and its shape is fixed at
    construction, so the arguments are validated here (to fail early).

    Args:
        n_in: input dimension (a positive int).
        n_out: output dimension (a positive int).
        init_D: distance metric of a new RF: a scalar (times the identity), a diagonal
            ``(n_in,)``, or a symmetric positive-definite matrix ``(n_in, n_in)``, in
            normalised input units.  Default ``25 * I``.
        init_alpha: learning rates of the metric's Cholesky factor (one per element), a
            float or an ``(n_in, n_in)`` array.  Default 50.
        w_gen: a new RF is added where no RF of an output is activated more than this
            (default 0.1).
        w_prune: of two RFs both activated more than this, the narrower one (larger
            ``trace(D)``) is pruned.  With the default 1.0 this never happens
            (activations are <= 1).
        diag_only: learn only a diagonal distance metric (default ``True``).
        update_D: learn the distance metric at all (default ``True``).
        meta: meta-learn the learning rates (incremental delta-bar-delta; default
            ``False``).
        meta_rate: meta learning rate (default 250).
        penalty: weight ``gamma`` of the smoothness penalty ``gamma / n_in * sum(D_ij^2)``
            (default 1e-6).
        init_lambda: initial forgetting factor of the schedule
            ``lambda <- tau * lambda + final * (1 - tau)`` (default 0.999).
        final_lambda: its final value ``final`` (default 0.99999).
        tau_lambda: its rate ``tau`` (default 0.9999).
        norm_in: input scales, a float or an ``(n_in,)`` array in input units; the model
            works on ``x / norm_in``.  Default 1.
        norm_out: output scales, a float or an ``(n_out,)`` array in output units; the
            model works on ``y / norm_out``.  Default 1.
        kernel: activation profile, ``"gaussian"`` (default) or ``"bisquare"``.
        add_threshold: a PLS direction is added when the last one has cut the
            leave-one-out error to below this fraction of the previous one (the library's
            ``add_threshold``; default 0.5).
        backend: implementation of the hot loops, ``"auto"`` (default) or ``"numba"``:
            the compiled numba kernels (numba is a required dependency); ``"numpy"``: the
            vectorised numpy reference twin the tests hold the kernels to.  Both compute
            the same algorithm; results agree to rounding.  Not part of the saved model.

    Raises:
        ValueError: naming the argument, for wrong shapes, a non-positive-definite
            ``init_D``, a non-diagonal ``init_D`` with ``diag_only``, non-positive norms,
            an unknown kernel.

    Examples:
        >>> import numpy as np
        >>> model = LWPR(1, 1, init_D=20.0, init_alpha=40.0, penalty=1e-4)
        >>> for x in np.linspace(0, 1, 50):
        ...     _ = model.update([x], [np.sin(3 * x)])
        >>> model.predict([0.5]).shape
        (1,)
    """

    def __init__(
        self,
        n_in: int,
        n_out: int,
        *,
        init_D: ArrayLike | None = None,
        init_alpha: ArrayLike = 50.0,
        w_gen: float = 0.1,
        w_prune: float = 1.0,
        diag_only: bool = True,
        update_D: bool = True,
        meta: bool = False,
        meta_rate: float = 250.0,
        penalty: float = 1e-6,
        init_lambda: float = 0.999,
        final_lambda: float = 0.99999,
        tau_lambda: float = 0.9999,
        norm_in: ArrayLike | None = None,
        norm_out: ArrayLike | None = None,
        kernel: str = "gaussian",
        add_threshold: float = 0.5,
        backend: str = "auto",
    ) -> None:
        check_scalar(n_in, "n_in", int, min_val=1)
        check_scalar(n_out, "n_out", int, min_val=1)
        if kernel not in _KERNELS:
            raise ValueError(f"kernel must be one of {_KERNELS}, got {kernel!r}")
        if backend not in ("auto", "numba", "numpy"):
            raise ValueError(f"backend must be 'auto', 'numba' or 'numpy', got {backend!r}")
        if backend == "numba" and _jit is None:
            raise ValueError("backend='numba' needs the numba package")
        self.backend = backend
        self._jit = None if backend == "numpy" else _jit
        self.n_in = n = int(n_in)
        self.n_out = int(n_out)
        self.init_D = _as_metric_matrix(25.0 if init_D is None else init_D, n, "init_D")
        off_diag = self.init_D - np.diag(np.diag(self.init_D))
        if diag_only and np.any(off_diag != 0.0):
            raise ValueError("init_D must be diagonal when diag_only=True")
        self.init_alpha = _as_alpha(init_alpha, n)
        self.w_gen = float(w_gen)
        self.w_prune = float(w_prune)
        self.diag_only = bool(diag_only)
        self.update_D = bool(update_D)
        self.meta = bool(meta)
        self.meta_rate = float(meta_rate)
        self.penalty = float(penalty)
        self.init_lambda = float(init_lambda)
        self.final_lambda = float(final_lambda)
        self.tau_lambda = float(tau_lambda)
        self.norm_in = _as_scale(norm_in, n, "norm_in")
        self.norm_out = _as_scale(norm_out, self.n_out, "norm_out")
        self.kernel = kernel
        self.add_threshold = float(add_threshold)

        init_M = np.linalg.cholesky(self.init_D).T  # upper triangular, D = M^T M
        if self.diag_only:
            self._init_M = np.diag(init_M).copy()
            self._init_Dm = np.diag(self.init_D).copy()
            self._init_alpham = np.diag(self.init_alpha).copy()
        else:
            self._init_M = init_M
            self._init_Dm = self.init_D.copy()
            self._init_alpham = np.triu(self.init_alpha)
        self._local = LocalParams(
            n_in=n,
            diag_only=self.diag_only,
            update_D=self.update_D,
            meta=self.meta,
            meta_rate=self.meta_rate,
            penalty=self.penalty,
            init_lambda=self.init_lambda,
            final_lambda=self.final_lambda,
            tau_lambda=self.tau_lambda,
            add_threshold=self.add_threshold,
            kernel=self.kernel,
        )
        # one PLS column more than the initial R = 2, so a direction can always be added
        self._layout = RFLayout(n, min(n, 3), self.diag_only)
        self._table = np.zeros((self.n_out, 8, self._layout.width))
        self._scan = np.zeros((self.n_out, 8, n + self._init_Dm.size))
        self._near = np.zeros((self.n_out, 8, 2 * self._near_dims))
        self._near_inputs = np.arange(self._near_dims, dtype=np.int64)
        self._count = np.zeros(self.n_out, dtype=np.intp)
        self._n_data = 0
        self._mean_x = np.zeros(n)
        self._m2_x = np.zeros(n)
        self._cache: _PredictCache | None = None

    # ------------------------------------------------------------------ properties
    @property
    def num_rfs(self) -> NDArray[np.intp]:
        """Number of receptive fields of each output, shape (n_out,)."""
        return self._count.copy()

    @property
    def n_data(self) -> int:
        """Number of training points seen by :meth:`update`."""
        return self._n_data

    @property
    def mean_x(self) -> NDArray[np.float64]:
        """Mean of the training inputs seen, shape (n_in,) (for inspection only)."""
        return self._mean_x.copy()

    @property
    def var_x(self) -> NDArray[np.float64]:
        """Variance of the training inputs seen, shape (n_in,) (for inspection only)."""
        return self._m2_x / max(self._n_data, 1)

    def rf_params(self, output: int) -> dict[str, NDArray[np.float64]]:
        """Copies of the parameters of the RFs of one output.

        Args:
            output: output dimension, ``0 <= output < n_out``.

        Returns:
            Field name (see :mod:`.receptive_field`) to an array of shape
            ``(num_rfs[output], *field_shape)``, in normalised units.
        """
        if not 0 <= output < self.n_out:
            raise ValueError(f"output must be in [0, {self.n_out}), got {output}")
        rows = self._table[output, : self._count[output]]
        return {name: self._layout.view(rows, name).copy() for name in FIELD_NAMES}

    def __repr__(self) -> str:
        return (
            f"LWPR(n_in={self.n_in}, n_out={self.n_out}, n_data={self._n_data}, "
            f"num_rfs={self._count.tolist()})"
        )

    # ------------------------------------------------------------------ training
    def update(self, x: ArrayLike, y: ArrayLike) -> NDArray[np.float64]:
        """Train on one sample.

        Args:
            x: ``(n_in,)`` input, in input units.
            y: ``(n_out,)`` target, in output units.

        Returns:
            ``y_pred`` ``(n_out,)``: the model's prediction at ``x`` from the trustworthy
            RFs active there, each taken after its regression update on ``(x, y)`` (as the
            reference library returns it); 0 for an output without such an RF.

        Raises:
            ValueError: if ``x`` or ``y`` has the wrong shape or a non-finite entry; the
                model is then unchanged.
        """
        x = _check_vector(x, self.n_in, "x")
        y = _check_vector(y, self.n_out, "y")
        xn = x / self.norm_in
        yn = y / self.norm_out
        self._cache = None
        if self._jit is not None:
            y_pred, w_top, i_top, r_max = self._update_jit(xn, yn)
        else:
            y_pred, w_top, i_top, r_max = self._update_numpy(xn, yn)
        self._finish_update(x, xn, yn, w_top, i_top, r_max)
        return y_pred * self.norm_out

    def update_many(self, X: ArrayLike, Y: ArrayLike) -> None:
        """Train on the rows of ``X`` and ``Y`` in turn: :meth:`update` on each pair.

        The model learnt is bitwise the one of the loop ``for x, y in zip(X, Y):
        model.update(x, y)``; with the compiled backend, the samples that leave the
        model's structure as it is (nearly all, once RFs cover the data) are learnt
        without a return to Python.

        Args:
            X: ``(T, n_in)`` inputs, in input units.
            Y: ``(T, n_out)`` targets, in output units.

        Raises:
            ValueError: if ``X`` or ``Y`` has the wrong shape, a non-finite entry, or
                they differ in length; the model is then unchanged.
        """
        X = _check_rows(X, self.n_in, "X")
        Y = _check_rows(Y, self.n_out, "Y")
        if len(X) != len(Y):
            raise ValueError(f"X has {len(X)} rows but Y has {len(Y)}")
        if self._jit is None:
            for x, y in zip(X, Y, strict=True):
                self.update(x, y)
            return
        self._cache = None
        Xn = X / self.norm_in
        Yn = Y / self.norm_out
        y_pred = np.zeros(self.n_out)
        w_top = np.zeros((self.n_out, 2))
        i_top = np.full((self.n_out, 2), -1, dtype=np.intp)
        t = 0
        while t < len(X):
            start = t
            t, r_max = self._update_sequence(Xn, Yn, start, y_pred, w_top, i_top)
            # in numpy, as update() and the numpy backend count them: compiled inside the
            # fast-math kernel (whose flags numba gives its callees) they would round otherwise
            for x in X[start:t]:
                self._track_input_moments(x)
            if t < len(X):  # row t's RFs are updated; its structure change is left here
                self._finish_update(X[t], Xn[t], Yn[t], w_top, i_top, r_max)
                t += 1

    def _finish_update(
        self,
        x: NDArray[np.float64],
        xn: NDArray[np.float64],
        yn: NDArray[np.float64],
        w_top: NDArray[np.float64],
        i_top: NDArray[np.intp],
        r_max: int,
    ) -> None:
        """What follows the RF updates of a sample: structure changes, input moments.

        Args:
            x: ``(n_in,)`` the input, in input units.
            xn: ``(n_in,)`` the input normalised.
            yn: ``(n_out,)`` the target normalised.
            w_top: ``(n_out, 2)`` the two largest activations of each output before the
                update.
            i_top: ``(n_out, 2)`` their RF indices (-1 where absent).
            r_max: the largest R of the updated RFs.
        """
        self._keep_free_column(r_max)

        # structure: add an RF where none is active enough, or prune one of two overlapping
        for k in range(self.n_out):
            if w_top[k, 0] <= self.w_gen:
                self._add_rf(k, xn, yn[k], int(i_top[k, 0]), float(w_top[k, 0]))
            elif w_top[k, 1] > self.w_prune:
                self._prune_one(k, int(i_top[k, 0]), int(i_top[k, 1]))

        self._track_input_moments(x)

    def _track_input_moments(self, x: NDArray[np.float64]) -> None:
        """Count ``x`` (``(n_in,)``, input units) into the running mean and variance."""
        self._n_data += 1
        delta = x - self._mean_x
        self._mean_x += delta / self._n_data
        self._m2_x += delta * (x - self._mean_x)

    def _update_numpy(self, xn: NDArray, yn: NDArray) -> tuple[NDArray, NDArray, NDArray, int]:
        """Update all active RFs with numpy; the reference for :meth:`_update_jit`.

        Args:
            xn: ``(n_in,)`` normalised input.
            yn: ``(n_out,)`` normalised target.

        Returns:
            ``(y_pred, w_top, i_top, r_max)``: the ``(n_out,)`` prediction in normalised
            units; the ``(n_out, 2)`` two largest activations of each output (before the
            update) and their RF indices (-1 where absent); the largest number of
            projections among the updated RFs.
        """
        lay = self._layout
        n_out = self.n_out
        kmax = int(self._count.max())
        w_top = np.zeros((n_out, 2))
        i_top = np.full((n_out, 2), -1, dtype=np.intp)
        y_pred = np.zeros(n_out)
        if kmax == 0:
            return y_pred, w_top, i_top, 0
        sub = self._table[:, :kmax]
        q = activation_q(xn - lay.view(sub, "c"), self._metric(sub), self.diag_only)
        w_all, dwdq, d2wdq2 = kernel_weights(q, self.kernel)
        # a far RF plays no part (far_distance); the kernel does not sum its whole distance
        far = q >= far_distance(self.kernel, self.w_gen, self.w_prune)
        w_all[(np.arange(kmax) >= self._count[:, None]) | far] = 0.0
        order = np.argsort(-w_all, axis=1, kind="stable")[:, :2]
        n_top = min(2, kmax)
        i_top[:, :n_top] = order
        w_top[:, :n_top] = np.take_along_axis(w_all, order, axis=1)
        i_top[w_top <= 0.0] = -1
        o_idx, k_idx = np.nonzero(w_all > W_UPDATE_MIN)
        if len(o_idx) == 0:
            return y_pred, w_top, i_top, 0
        G = self._table[o_idx, k_idx]
        w = w_all[o_idx, k_idx]
        with np.errstate(all="ignore"):
            y_local, trust = update_rfs(
                lay, G, xn, yn[o_idx], w, dwdq[o_idx, k_idx], d2wdq2[o_idx, k_idx], self._local
            )
        # an RF whose update is not finite keeps its previous state
        finite = np.isfinite(G).all(axis=1) & np.isfinite(y_local)
        keep = finite.nonzero()[0]
        self._table[o_idx[keep], k_idx[keep]] = G[keep]
        self._sync_scan(o_idx[keep], k_idx[keep])
        r_max = int(lay.view(G[keep], "R").max(initial=0))
        wt = w * (trust & finite)
        sw = np.bincount(o_idx, weights=wt, minlength=n_out)
        swy = np.bincount(o_idx, weights=wt * np.where(finite, y_local, 0.0), minlength=n_out)
        np.divide(swy, sw, out=y_pred, where=sw > 0)
        return y_pred, w_top, i_top, r_max

    def _update_jit(self, xn: NDArray, yn: NDArray) -> tuple[NDArray, NDArray, NDArray, int]:
        """As :meth:`_update_numpy`, with the compiled kernel (a sequence of one sample)."""
        y_pred = np.zeros(self.n_out)
        w_top = np.zeros((self.n_out, 2))
        i_top = np.full((self.n_out, 2), -1, dtype=np.intp)
        _, r_max = self._update_sequence(xn[None], yn[None], 0, y_pred, w_top, i_top)
        return y_pred, w_top, i_top, r_max

    def _update_sequence(
        self,
        Xn: NDArray[np.float64],
        Yn: NDArray[np.float64],
        start: int,
        y_pred: NDArray[np.float64],
        w_top: NDArray[np.float64],
        i_top: NDArray[np.intp],
    ) -> tuple[int, int]:
        """Compiled RF updates of rows ``start, ...`` of ``Xn``, ``Yn`` (normalised).

        Up to and including the first row that needs a structure change (an RF to add or
        prune, a PLS column to widen the table by), which is left to the caller; that
        row's (or else the last row's) outputs are written to ``y_pred``, ``w_top`` and
        ``i_top``.

        Returns:
            ``(t, r_max)``: the row that needs the change (``len(Xn)`` if none) and the
            largest R of its updated RFs (0 if none).
        """
        assert self._jit is not None
        lay = self._layout
        t, r_max = self._jit.update_sequence(
            self._table, self._scan, self._near, self._near_inputs, self._count, Xn, Yn, start,
            lay.offsets_for(self._jit.FIELDS), self.n_in, lay.r_cap, self.diag_only,
            self.update_D, self.meta, self.meta_rate, self.penalty, self.init_lambda,
            self.final_lambda, self.tau_lambda, self.add_threshold,
            _KERNELS.index(self.kernel), far_distance(self.kernel, self.w_gen, self.w_prune),
            self.w_gen, self.w_prune, y_pred, w_top, i_top,
        )  # fmt: skip
        return int(t), int(r_max)

    def _metric(self, rows: NDArray[np.float64]) -> NDArray[np.float64]:
        """What :func:`activation_q` needs: diag(D) if ``diag_only`` else M."""
        return self._layout.view(rows, "D" if self.diag_only else "M")

    def _sync_scan(self, o: Any, k: Any) -> None:
        """Copy ``c`` and the metric of RFs ``table[o, k]`` into the scan table.

        ``_scan`` (n_out, k_cap, n_in + metric size) holds what the activation of every RF
        needs, contiguously; the compiled update reads it (the rows of ``_table`` are too
        far apart in memory for a fast scan) and keeps it in sync itself. ``_near``
        (n_out, k_cap, 2 m) holds ``c`` and ``diag(D)`` of the ``m = _near_dims`` inputs
        ``_near_inputs`` only: a partial distance small enough to stay in cache, from which
        the compiled update tells most far RFs without reading their whole scan row.
        """
        rows = self._table[o, k]
        n = self.n_in
        self._scan[o, k, :n] = self._layout.view(rows, "c")
        self._scan[o, k, n:] = self._metric(rows).reshape((*rows.shape[:-1], -1))
        self._fill_near(o, k)

    def _fill_near(self, o: Any, k: Any) -> None:
        """Copy ``c`` and ``diag(D)`` of the inputs ``_near_inputs`` of RFs ``table[o, k]``."""
        m = self._near_dims
        if m:
            rows = self._table[o, k]
            self._near[o, k, :m] = self._layout.view(rows, "c")[..., self._near_inputs]
            self._near[o, k, m:] = self._layout.view(rows, "D")[..., self._near_inputs]

    def _choose_near_inputs(self) -> None:
        """Screen by the inputs that tell RFs apart most; refill ``_near`` with them.

        Any ``m`` inputs give a lower bound of an RF's distance, so the choice changes no
        model, only how many RFs the update must measure in full. An input's share of the
        distance between a sample and an RF is about ``D_jj (x_j - c_j)^2``; its score is
        the RFs' mean ``D_jj`` times the variance of their centres ``c_j`` (the centres are
        samples). Inputs that never vary score 0 and come last; ties keep input order.
        """
        m = self._near_dims
        if not m:
            return
        lay = self._layout
        rows = np.concatenate([self._table[k, : self._count[k]] for k in range(self.n_out)])
        if len(rows) < 2:
            return
        score = lay.view(rows, "D").mean(axis=0) * lay.view(rows, "c").var(axis=0)
        self._near_inputs = np.sort(np.argsort(-score, kind="stable")[:m]).astype(np.int64)
        for k in range(self.n_out):  # rows past an output's count stay zero
            self._fill_near(k, slice(0, int(self._count[k])))

    @property
    def _near_dims(self) -> int:
        """Inputs of ``_near``: 16 with a diagonal metric and more inputs, else none."""
        return _NEAR_DIMS if self.diag_only and self.n_in > _NEAR_DIMS else 0

    def _keep_free_column(self, r_max: int) -> None:
        """Keep one free PLS column (``r_cap > max R`` unless ``max R = n_in``)."""
        lay = self._layout
        if r_max >= lay.r_cap and lay.r_cap < self.n_in:
            new = RFLayout(self.n_in, min(self.n_in, r_max + 1), self.diag_only)
            self._table = new.convert(self._table, lay)
            self._layout = new

    def _add_rf(self, k: int, xn: NDArray, yk: float, i_max: int, w_max: float) -> None:
        """Add an RF centred on ``xn`` to output ``k`` (template: the most active RF)."""
        lay = self._layout
        count = int(self._count[k])
        if count == self._table.shape[1]:
            self._table, self._scan, self._near = (
                _doubled(a) for a in (self._table, self._scan, self._near)
            )
            self._choose_near_inputs()  # the RFs are twice as many as at the last choice
        tab = self._table
        if i_max >= 0 and lay.view(tab[k, i_max], "trust") > 0.5 and w_max > 0.1 * self.w_gen:
            tmpl = tab[k, i_max]
            M, D, alpha = (lay.view(tmpl, f).copy() for f in ("M", "D", "alpha"))
            beta0 = float(lay.view(tmpl, "beta0"))
            n_proj = int(lay.view(tmpl, "R"))
        else:
            M, D, alpha = self._init_M, self._init_Dm, self._init_alpham
            beta0 = float(yk)
            n_proj = 2 if self.n_in > 1 else 1
        init_rf_rows(lay, tab[k, count], xn, n_proj, M, D, alpha, beta0, self.init_lambda)
        self._sync_scan(k, count)
        self._count[k] = count + 1

    def _prune_one(self, k: int, i: int, j: int) -> None:
        """Remove the narrower (larger ``trace(D)``) of RFs ``i`` and ``j`` of output ``k``.

        The reference library's C code removes the one with the smaller trace, its Matlab
        code and documentation the one with the larger; this follows the latter.
        """
        lay = self._layout
        D = lay.view(self._table[k], "D")
        tr = D.sum(axis=-1) if self.diag_only else np.trace(D, axis1=-2, axis2=-1)
        victim = i if tr[i] > tr[j] else j
        last = int(self._count[k]) - 1
        self._table[k, victim] = self._table[k, last]
        self._table[k, last] = 0.0
        self._scan[k, victim] = self._scan[k, last]
        self._scan[k, last] = 0.0
        self._near[k, victim] = self._near[k, last]
        self._near[k, last] = 0.0
        self._count[k] = last

    # ------------------------------------------------------------------ prediction
    def predict(self, X: ArrayLike, *, cutoff: float = 0.0) -> NDArray[np.float64]:
        """Predict outputs.

        Args:
            X: ``(n_in,)`` or ``(B, n_in)`` inputs, in input units.
            cutoff: only RFs activated more than this contribute.

        Returns:
            ``(n_out,)`` or ``(B, n_out)``: the weighted mean of the trustworthy RFs'
            predictions, in output units; 0 where none is active.
        """
        Xn, single = self._check_inputs(X)
        Y, _ = self._predict_normalised(Xn, cutoff, conf=False)
        Y *= self.norm_out
        return Y[0] if single else Y

    def predict_conf(
        self, X: ArrayLike, *, cutoff: float = 0.0
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Predict outputs with confidence bounds.

        Args:
            X: ``(n_in,)`` or ``(B, n_in)`` inputs, in input units.
            cutoff: only RFs activated more than this contribute.

        Returns:
            ``(y, conf)``: ``y`` ``(n_out,)`` or ``(B, n_out)`` as :meth:`predict`;
            ``conf``, of the shape of ``y``, the confidence bound (a standard deviation,
            in output units) combining each RF's leave-one-out error variance, inflated by
            its leverage at ``x``, and the spread of the RFs' predictions;
            ``1e20 * norm_out`` where no RF is active.
        """
        Xn, single = self._check_inputs(X)
        Y, C = self._predict_normalised(Xn, cutoff, conf=True)
        assert C is not None
        Y *= self.norm_out
        C *= self.norm_out
        return (Y[0], C[0]) if single else (Y, C)

    def _check_inputs(self, X: ArrayLike) -> tuple[NDArray[np.float64], bool]:
        arr = np.asarray(X, dtype=np.float64)
        single = arr.ndim == 1
        if single:
            arr = arr[None]
        if arr.ndim != 2 or arr.shape[1] != self.n_in:
            raise ValueError(
                f"X must have shape ({self.n_in},) or (B, {self.n_in}), "
                f"got {np.shape(X)} (wrong input dimension)"
            )
        if not np.all(np.isfinite(arr)):
            raise ValueError("X contains NaN or inf")
        return arr / self.norm_in, single

    def _predict_cache(self) -> _PredictCache:
        if self._cache is None:
            self._cache = _PredictCache(self)
        return self._cache

    def _predict_normalised(
        self, Xn: NDArray[np.float64], cutoff: float, conf: bool
    ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
        """Prediction (and confidence) in normalised units for inputs ``Xn`` (B, n_in).

        Each row is computed on its own (element-wise operations and reductions over the
        last axis only, or a compiled loop per row), so a row's result does not depend on
        the batch it is in.
        """
        cache = self._predict_cache()
        B = len(Xn)
        Y = np.zeros((B, self.n_out))
        C = np.full((B, self.n_out), NO_CONFIDENCE) if conf else None
        if cache.n == 0:
            return Y, C
        if self._jit is not None:
            self._jit.predict_rows(
                Xn, cache.c, cache.metric.reshape(cache.n, -1, self.n_in), cache.mean_x, cache.W, cache.beta, cache.beta0,
                cache.SSs2, cache.sigma2, cache.n_used, cache.g, cache.g0, cache.start,
                self.diag_only,
                _KERNELS.index(self.kernel), float(cutoff), conf, Y,
                C if C is not None else Y[:0],
            )  # fmt: skip
            return Y, C
        per_row = cache.n * self.n_in * max(cache.rm, 1 if self.diag_only else self.n_in)
        chunk = max(1, _PREDICT_BUDGET // per_row)
        for start in range(0, B, chunk):
            X = Xn[start : start + chunk]
            w, _, _ = kernel_weights(
                activation_q(X[:, None, :] - cache.c, cache.metric, self.diag_only), self.kernel
            )
            w = np.where(w > cutoff, w, 0.0)
            z = X[:, None, None, :] - cache.mean_x[:, None, :]  # (b, T, 1, n)
            s = np.sum(cache.W * z, axis=-1)  # (b, T, rm), zero beyond R'
            yk = cache.beta0 + np.sum(cache.beta * s, axis=-1)
            sw = cache.per_output(w)
            swy = cache.per_output(w * yk)
            has = sw > 0
            safe = np.where(has, sw, 1.0)
            Y[start : start + chunk] = np.where(has, swy / safe, 0.0)
            if C is not None:
                lev = np.sum(s * s / cache.SSs2, axis=-1)
                sig2 = cache.sigma2 * (1.0 + w * lev)
                swy2 = cache.per_output(w * yk * yk)
                sws = cache.per_output(w * sig2)
                var = np.abs(sws + swy2 - swy * swy / safe)
                C[start : start + chunk] = np.where(has, np.sqrt(var) / safe, NO_CONFIDENCE)
        return Y, C

    # ------------------------------------------------------------------ persistence
    def get_params(self) -> dict[str, Any]:
        """Constructor arguments (JSON-serialisable) that rebuild an untrained twin."""
        return {
            "n_in": self.n_in,
            "n_out": self.n_out,
            "init_D": self.init_D.tolist(),
            "init_alpha": self.init_alpha.tolist(),
            "w_gen": self.w_gen,
            "w_prune": self.w_prune,
            "diag_only": self.diag_only,
            "update_D": self.update_D,
            "meta": self.meta,
            "meta_rate": self.meta_rate,
            "penalty": self.penalty,
            "init_lambda": self.init_lambda,
            "final_lambda": self.final_lambda,
            "tau_lambda": self.tau_lambda,
            "norm_in": self.norm_in.tolist(),
            "norm_out": self.norm_out.tolist(),
            "kernel": self.kernel,
            "add_threshold": self.add_threshold,
        }

    def to_arrays(self, prefix: str = "lwpr.") -> dict[str, NDArray]:
        """The whole model as a flat dict of numpy arrays (no object arrays).

        Args:
            prefix: prepended to every key, so that the dict can be merged into a larger
                file.

        Returns:
            A dict of str to ndarray; with ``p = prefix``:

            - ``p + "params"``: 0-d unicode array, JSON of :meth:`get_params` plus
              ``"format"`` (:data:`FORMAT`) and ``"r_cap"`` (stored PLS columns);
            - ``p + "n_data"``: 0-d int64; ``p + "mean_x"``: (n_in,) the training inputs'
              mean; ``p + "m2_x"``: (n_in,) their sum of squared deviations;
            - ``p + "rf_count"``: (n_out,) int64, the RFs of each output;
            - ``p + "rf." + field`` for every field of :mod:`.receptive_field`: float64
              of shape ``(sum(rf_count), *field_shape)``, the RFs of output 0 first.
        """
        lay = self._layout
        params = {"format": FORMAT, "r_cap": lay.r_cap, **self.get_params()}
        out: dict[str, NDArray] = {
            prefix + "params": np.array(json.dumps(params, sort_keys=True)),
            prefix + "n_data": np.array(self._n_data, dtype=np.int64),
            prefix + "mean_x": self._mean_x.copy(),
            prefix + "m2_x": self._m2_x.copy(),
            prefix + "rf_count": self._count.astype(np.int64),
        }
        rows = np.concatenate([self._table[k, : self._count[k]] for k in range(self.n_out)])
        for name in FIELD_NAMES:
            out[prefix + "rf." + name] = np.ascontiguousarray(lay.view(rows, name))
        return out

    @classmethod
    def from_arrays(
        cls, arrays: Mapping[str, NDArray], prefix: str = "lwpr.", *, backend: str = "auto"
    ) -> LWPR:
        """Rebuild a model written by :meth:`to_arrays` (same ``prefix``).

        ``backend`` is chosen anew (see :class:`LWPR`); it is not part of the saved state.

        Raises:
            ValueError: naming the key, if a key is missing or an array is malformed.
        """

        def get(key: str) -> NDArray:
            if prefix + key not in arrays:
                raise ValueError(f"missing array {prefix + key!r}")
            return np.asarray(arrays[prefix + key])

        raw = get("params")
        if raw.dtype.kind != "U" or raw.ndim != 0:
            raise ValueError(f"{prefix}params must be a 0-d unicode array")
        try:
            params = json.loads(str(raw))
        except json.JSONDecodeError as exc:
            raise ValueError(f"{prefix}params is not valid JSON: {exc}") from None
        if not isinstance(params, dict) or params.pop("format", None) != FORMAT:
            raise ValueError(f"{prefix}params is not in format {FORMAT!r}")
        r_cap = params.pop("r_cap", None)
        try:
            model = cls(**params, backend=backend)
        except TypeError as exc:
            raise ValueError(f"{prefix}params: {exc}") from None
        n = model.n_in
        if not isinstance(r_cap, int) or not 1 <= r_cap <= n:
            raise ValueError(f"{prefix}params: r_cap must be an integer in [1, {n}]")
        lay = RFLayout(n, r_cap, model.diag_only)
        count = get("rf_count")
        if count.shape != (model.n_out,) or count.dtype.kind not in "iu" or np.any(count < 0):
            raise ValueError(f"{prefix}rf_count must be {model.n_out} non-negative integers")
        total = int(count.sum())
        rows = np.zeros((total, lay.width))
        for name in FIELD_NAMES:
            arr = get("rf." + name)
            if arr.shape != (total, *lay.shapes[name]) or arr.dtype.kind != "f":
                raise ValueError(
                    f"{prefix}rf.{name} must be float of shape {(total, *lay.shapes[name])}, "
                    f"got {arr.dtype} {arr.shape}"
                )
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{prefix}rf.{name} contains NaN or inf")
            lay.view(rows, name)[...] = arr
        R = lay.view(rows, "R")
        if np.any((R != np.round(R)) | (R < 1) | (R > r_cap)):
            raise ValueError(f"{prefix}rf.R must hold integers in [1, {r_cap}]")
        n_data = get("n_data")
        mean_x, m2_x = get("mean_x"), get("m2_x")
        if n_data.shape != () or n_data.dtype.kind not in "iu" or n_data < 0:
            raise ValueError(f"{prefix}n_data must be a non-negative 0-d integer")
        for key, arr in (("mean_x", mean_x), ("m2_x", m2_x)):
            if arr.shape != (n,) or not np.all(np.isfinite(arr)):
                raise ValueError(f"{prefix}{key} must be {n} finite numbers")
        model._layout = lay
        model._table = np.zeros((model.n_out, max(8, int(count.max(initial=0))), lay.width))
        start = 0
        for k, c in enumerate(count.tolist()):
            model._table[k, :c] = rows[start : start + c]
            start += c
        model._count = count.astype(np.intp)
        model._scan = np.zeros((*model._table.shape[:2], n + model._init_Dm.size))
        model._near = np.zeros((*model._table.shape[:2], 2 * model._near_dims))
        model._near_inputs = np.arange(model._near_dims, dtype=np.int64)
        model._sync_scan(slice(None), slice(None))
        model._choose_near_inputs()
        model._n_data = int(n_data)
        model._mean_x = mean_x.astype(np.float64)
        model._m2_x = m2_x.astype(np.float64)
        return model

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the model to ``path`` as an ``.npz`` archive (see :meth:`to_arrays`)."""
        entries: dict[str, Any] = self.to_arrays()
        with open(path, "wb") as f:
            np.savez(f, **entries)

    @classmethod
    def load(cls, path: str | os.PathLike[str], *, backend: str = "auto") -> LWPR:
        """Read a model written by :meth:`save` (``backend`` as in :meth:`from_arrays`).

        Raises:
            ValueError: naming the file, if it is missing, not an ``.npz`` archive, or
                malformed.
        """
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {key: data[key] for key in data.files}
            return cls.from_arrays(arrays, backend=backend)
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
            raise ValueError(f"cannot load an LWPR model from {os.fspath(path)!r}: {exc}") from exc


class _PredictCache:
    """Trustworthy RFs of all outputs, compacted for prediction (rebuilt after updates).

    With ``T`` trustworthy RFs (those of output 0 first) and ``rm`` the largest R:

    - ``c``, ``mean_x``: (T, n_in); ``metric``: diag(D) (T, n_in) or M (T, n_in, n_in);
    - ``W``: (T, rm, n_in), effective projection directions, ``s_j = W_j . (x - mean_x)``
      equals the PLS recursion ``s_j = U_j . x_j, x_{j+1} = x_j - P_j s_j``; rows
      ``j >= R'`` (directions not yet trusted) are zero;
    - ``beta``: (T, rm), zero beyond R'; ``SSs2``: (T, rm), one beyond R'; ``n_used``: (T,)
      R'; ``beta0``: (T,); ``sigma2``: (T,) the leave-one-out error variance;
    - ``g``: (T, n_in), ``g0``: (T,), each local model as one linear map ``g0 + g . x``;
    - ``start``: (n_out + 1,) first RF of each output; ``pos``: (T,) column of each RF in
      an (n_out, width) zero-padded layout used by :meth:`per_output`.
    """

    def __init__(self, model: LWPR) -> None:
        lay = model._layout
        n = model.n_in
        trust = lay.view(model._table, "trust") > 0.5
        trust &= np.arange(model._table.shape[1]) < model._count[:, None]
        o_idx, k_idx = np.nonzero(trust)
        rows = model._table[o_idx, k_idx]
        self.n = len(rows)
        self.n_out = model.n_out
        R = lay.view(rows, "R").astype(np.intp)
        ar = np.arange(self.n)
        n_data = lay.view(rows, "n_data")
        n_used = np.maximum(np.where(n_data[ar, R - 1] > 2 * n, R, R - 1), 1)
        self.n_used = n_used.astype(np.int64)
        self.rm = rm = int(n_used.max(initial=1))
        used = np.arange(rm) < n_used[:, None]
        self.c = lay.view(rows, "c").copy()
        self.mean_x = lay.view(rows, "mean_x").copy()
        self.metric = np.ascontiguousarray(model._metric(rows))
        # the projections are linear in x - mean_x: project the unit vectors once
        s, _ = project(np.eye(n)[:, None, :], lay.view(rows, "U"), lay.view(rows, "P"), rm)
        self.W = np.ascontiguousarray(np.moveaxis(s, 0, -1) * used[:, :, None])
        self.beta = np.where(used, lay.view(rows, "beta")[:, :rm], 0.0)
        self.SSs2 = np.where(used, lay.view(rows, "SSs2")[:, :rm], 1.0)
        self.beta0 = lay.view(rows, "beta0").copy()
        # the whole local model as one linear map: y = g0 + g . x
        self.g = np.ascontiguousarray(np.sum(self.beta[:, :, None] * self.W, axis=1))
        self.g0 = self.beta0 - np.sum(self.g * self.mean_x, axis=1)
        i = n_used - 1
        denom = lay.view(rows, "sum_w")[ar, i] - lay.view(rows, "SSp")
        denom = np.where(np.abs(denom) > 1e-10, denom, 1e-10)
        self.sigma2 = lay.view(rows, "sum_e_cv2")[ar, i] / denom
        per = np.bincount(o_idx, minlength=self.n_out)
        self.start = np.concatenate([[0], np.cumsum(per)]).astype(np.int64)
        # column of each RF when its output's RFs are padded to the same width
        self.width = int(per.max(initial=0))
        self.pos = o_idx * self.width + (ar - self.start[o_idx])

    def per_output(self, values: NDArray[np.float64]) -> NDArray[np.float64]:
        """Sum ``values`` (b, T) over the RFs of each output -> (b, n_out)."""
        padded = np.zeros((len(values), self.n_out * self.width))
        padded[:, self.pos] = values
        return padded.reshape(len(values), self.n_out, self.width).sum(axis=-1)


# ---------------------------------------------------------------------- validation
def _doubled(table: NDArray[np.float64]) -> NDArray[np.float64]:
    """``table`` ``(n_out, k_cap, ...)`` with room for ``2 k_cap`` RFs (the new ones zero)."""
    grown = np.zeros((table.shape[0], 2 * table.shape[1], *table.shape[2:]))
    grown[:, : table.shape[1]] = table
    return grown


def _check_vector(v: ArrayLike, n: int, name: str) -> NDArray[np.float64]:
    arr = np.array(v, dtype=np.float64)  # a copy: the caller may change v later
    if arr.shape != (n,):
        dim = "input" if name == "x" else "output"
        raise ValueError(f"{name} must have shape ({n},), got {arr.shape} (wrong {dim} dimension)")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} contains NaN or inf")
    return arr


def _check_rows(v: ArrayLike, n: int, name: str) -> NDArray[np.float64]:
    """``v`` as a C-contiguous ``(T, n)`` float array, checked like :func:`_check_vector`."""
    arr = np.array(v, dtype=np.float64, order="C")  # a copy: the caller may change v later
    if arr.ndim != 2 or arr.shape[1] != n:
        dim = "input" if name == "X" else "output"
        raise ValueError(
            f"{name} must have shape (T, {n}), got {arr.shape} (wrong {dim} dimension)"
        )
    if not np.isfinite(arr).all():
        bad = int(np.flatnonzero(~np.isfinite(arr).all(axis=1))[0])
        raise ValueError(f"{name} contains NaN or inf (first in row {bad})")
    return arr


def _as_scale(value: ArrayLike | None, n: int, name: str) -> NDArray[np.float64]:
    arr = np.ones(n) if value is None else np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"{name} must be a scalar or have shape ({n},), got {arr.shape}")
    if not np.all(np.isfinite(arr) & (arr > 0)):
        raise ValueError(f"{name} must be positive and finite")
    return arr


def _as_metric_matrix(value: ArrayLike, n: int, name: str) -> NDArray[np.float64]:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = float(arr) * np.eye(n)
    elif arr.shape == (n,):
        arr = np.diag(arr)
    if arr.shape != (n, n):
        raise ValueError(f"{name} must be a scalar, shape ({n},) or ({n}, {n}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf")
    if not np.allclose(arr, arr.T, rtol=1e-10, atol=0.0):
        raise ValueError(f"{name} must be symmetric")
    try:
        np.linalg.cholesky(arr)
    except np.linalg.LinAlgError:
        raise ValueError(f"{name} must be positive definite") from None
    return arr


def _as_alpha(value: ArrayLike, n: int) -> NDArray[np.float64]:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full((n, n), float(arr))
    if arr.shape != (n, n):
        raise ValueError(f"init_alpha must be a scalar or have shape ({n}, {n}), got {arr.shape}")
    if not np.all(np.isfinite(arr) & (arr > 0)):
        raise ValueError("init_alpha must be positive and finite")
    return arr
