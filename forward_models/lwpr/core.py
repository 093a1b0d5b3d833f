"""Locally Weighted Projection Regression (Vijayakumar, D'Souza & Schaal 2005).

A clean reimplementation written from the published algorithm, with the defaults of the
reference library (Klanke, Vijayakumar & Schaal 2008).  Each output
dimension has its own set of receptive fields (RFs); each RF is a locally weighted
partial-least-squares regression with a Gaussian (or bisquare) activation whose distance
metric ``D = M^T M`` is learnt by gradient descent on a leave-one-out cost.

:class:`LWPR` is the facade: it checks arguments, normalises samples, counts the input
moments and persists the model. The RFs of all outputs and their screening caches are an
:class:`.rf_table.RFTable`; the hot loops are a backend (:mod:`.backend`): compiled numba
kernels (the default) or their numpy reference twin, ``LWPR(backend="numpy")``.

Serialisation (:meth:`LWPR.to_arrays`, :meth:`LWPR.save`) uses plain numeric arrays and a
JSON string; nothing is pickled. :meth:`LWPR.save` writes the package's one model-file
container (:func:`forward_models.io.write_archive`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from forward_models import io
from push_envs.validation import check_scalar

from .backend import (
    BACKENDS,
    KERNELS,
    NO_CONFIDENCE,
    UpdateOutcome,
    UpdateParams,
    make_backend,
)
from .predict_cache import PredictCache
from .receptive_field import FIELD_NAMES, LocalParams
from .rf_table import NewRFParams, RFTable
from .saved_state import FORMAT, read_params, read_state
from .validation import (
    as_alpha,
    as_metric_matrix,
    as_scale,
    check_inputs,
    check_rows,
    check_vector,
)

__all__ = ["FILE_FORMAT", "FORMAT", "LWPR", "NO_CONFIDENCE"]

#: Format tag of the metadata of a file written by :meth:`LWPR.save`.
FILE_FORMAT = "forward_models.lwpr"
FILE_VERSION = 1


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
        backend: implementation of the hot loops (:mod:`.backend`), ``"auto"`` (default)
            or ``"numba"``: the compiled numba kernels; ``"numpy"``: the vectorised numpy
            reference twin the tests hold the kernels to.  Both compute the same
            algorithm; results agree to rounding.  Not part of the saved model.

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
        if kernel not in KERNELS:
            raise ValueError(f"kernel must be one of {KERNELS}, got {kernel!r}")
        if backend not in BACKENDS:
            raise ValueError(f"backend must be 'auto', 'numba' or 'numpy', got {backend!r}")
        self.backend = backend
        self.n_in = n = int(n_in)
        self.n_out = int(n_out)
        self.init_D = as_metric_matrix(25.0 if init_D is None else init_D, n, "init_D")
        off_diag = self.init_D - np.diag(np.diag(self.init_D))
        if diag_only and np.any(off_diag != 0.0):
            raise ValueError("init_D must be diagonal when diag_only=True")
        self.init_alpha = as_alpha(init_alpha, n)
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
        self.norm_in = as_scale(norm_in, n, "norm_in")
        self.norm_out = as_scale(norm_out, self.n_out, "norm_out")
        self.kernel = kernel
        self.add_threshold = float(add_threshold)

        local = LocalParams(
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
        self._backend = make_backend(backend, UpdateParams(local, self.w_gen, self.w_prune))
        init_M = np.linalg.cholesky(self.init_D).T.astype(np.float64)  # upper, D = M^T M
        if self.diag_only:
            new_rf = NewRFParams(
                self.w_gen,
                self.w_prune,
                np.diag(init_M).copy(),
                np.diag(self.init_D).copy(),
                np.diag(self.init_alpha).copy(),
                self.init_lambda,
            )
        else:
            new_rf = NewRFParams(
                self.w_gen,
                self.w_prune,
                init_M,
                self.init_D.copy(),
                np.triu(self.init_alpha),
                self.init_lambda,
            )
        self._rfs = RFTable(n, self.n_out, self.diag_only, new_rf)
        self._n_data = 0
        self._mean_x = np.zeros(n)
        self._m2_x = np.zeros(n)
        self._cache: PredictCache | None = None

    # ------------------------------------------------------------------ properties
    @property
    def num_rfs(self) -> NDArray[np.intp]:
        """Number of receptive fields of each output, shape (n_out,)."""
        return self._rfs.count.copy()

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

    @property
    def backend_name(self) -> str:
        """The implementation of the hot loops in use: ``"numba"`` or ``"numpy"``."""
        return self._backend.name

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
        rows = self._rfs.table[output, : self._rfs.count[output]]
        return {name: self._rfs.layout.view(rows, name).copy() for name in FIELD_NAMES}

    def __repr__(self) -> str:
        return (
            f"LWPR(n_in={self.n_in}, n_out={self.n_out}, n_data={self._n_data}, "
            f"num_rfs={self._rfs.count.tolist()})"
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
        x = check_vector(x, self.n_in, "x")
        y = check_vector(y, self.n_out, "y")
        xn = x / self.norm_in
        yn = y / self.norm_out
        y_pred = self._learn(x[None], xn[None], yn[None])
        return y_pred * self.norm_out

    def update_many(self, X: ArrayLike, Y: ArrayLike) -> None:
        """Train on the rows of ``X`` and ``Y`` in turn: :meth:`update` on each pair.

        The model learnt is bitwise the one of the loop ``for x, y in zip(X, Y):
        model.update(x, y)``; the samples that leave the model's structure as it is
        (nearly all, once RFs cover the data) are learnt in one backend call (with the
        compiled backend, without a return to Python).

        Args:
            X: ``(T, n_in)`` inputs, in input units.
            Y: ``(T, n_out)`` targets, in output units.

        Raises:
            ValueError: if ``X`` or ``Y`` has the wrong shape, a non-finite entry, or
                they differ in length; the model is then unchanged.
        """
        X = check_rows(X, self.n_in, "X")
        Y = check_rows(Y, self.n_out, "Y")
        if len(X) != len(Y):
            raise ValueError(f"X has {len(X)} rows but Y has {len(Y)}")
        self._learn(X, X / self.norm_in, Y / self.norm_out)

    def _learn(
        self, X: NDArray[np.float64], Xn: NDArray[np.float64], Yn: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Learn the rows of ``X`` ``(T, n_in)``; ``Xn``, ``Yn`` are them normalised.

        Returns:
            The ``(n_out,)`` prediction (normalised units) of the last row's update.
        """
        self._cache = None
        out = UpdateOutcome.empty(self.n_out)
        t = 0
        while t < len(X):
            start = t
            t, r_max = self._backend.update_sequence(self._rfs, Xn, Yn, start, out)
            # in numpy, for both backends: compiled inside the fast-math kernel (whose
            # flags numba gives its callees) they would round otherwise
            for x in X[start:t]:
                self._track_input_moments(x)
            if t < len(X):  # row t's RFs are updated; its structure change is left here
                self._rfs.change_structure(Xn[t], Yn[t], out.w_top, out.i_top, r_max)
                self._track_input_moments(X[t])
                t += 1
        return out.y_pred

    def _track_input_moments(self, x: NDArray[np.float64]) -> None:
        """Count ``x`` (``(n_in,)``, input units) into the running mean and variance."""
        self._n_data += 1
        delta = x - self._mean_x
        self._mean_x += delta / self._n_data
        self._m2_x += delta * (x - self._mean_x)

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
        X, single = check_inputs(X, self.n_in)
        Y, _ = self._backend.predict(self._predict_cache(), X / self.norm_in, cutoff, False)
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
        X, single = check_inputs(X, self.n_in)
        Y, C = self._backend.predict(self._predict_cache(), X / self.norm_in, cutoff, True)
        assert C is not None
        Y *= self.norm_out
        C *= self.norm_out
        return (Y[0], C[0]) if single else (Y, C)

    def _predict_cache(self) -> PredictCache:
        """The trustworthy RFs compacted for prediction (rebuilt after an update)."""
        if self._cache is None:
            self._cache = PredictCache(self._rfs)
        return self._cache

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
        lay = self._rfs.layout
        params = {"format": FORMAT, "r_cap": lay.r_cap, **self.get_params()}
        out: dict[str, NDArray] = {
            prefix + "params": np.array(json.dumps(params, sort_keys=True)),
            prefix + "n_data": np.array(self._n_data, dtype=np.int64),
            prefix + "mean_x": self._mean_x.copy(),
            prefix + "m2_x": self._m2_x.copy(),
            prefix + "rf_count": self._rfs.count.astype(np.int64),
        }
        rows = self._rfs.rows()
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
        params, r_cap = read_params(arrays, prefix)
        try:
            model = cls(**params, backend=backend)
        except TypeError as exc:
            raise ValueError(f"{prefix}params: {exc}") from None
        state = read_state(arrays, prefix, model.n_in, model.n_out, model.diag_only, r_cap)
        model._rfs.load_rows(state.layout, state.rf_count, state.rows)
        model._n_data = state.n_data
        model._mean_x = state.mean_x
        model._m2_x = state.m2_x
        return model

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the model to ``path`` as an ``.npz`` archive, atomically.

        The package's model-file container (:func:`forward_models.io.write_archive`):
        metadata ``{"format": FILE_FORMAT, "version": FILE_VERSION}`` and the arrays of
        :meth:`to_arrays`.
        """
        meta = {"format": FILE_FORMAT, "version": FILE_VERSION, "class": type(self).__name__}
        io.write_archive(path, meta, self.to_arrays())

    @classmethod
    def load(cls, path: str | os.PathLike[str], *, backend: str = "auto") -> LWPR:
        """Read a model written by :meth:`save` (``backend`` as in :meth:`from_arrays`).

        A file that :meth:`save` wrote before the metadata header (the bare arrays of
        :meth:`to_arrays`, format ``"lwpr-arrays-v1"``) loads as well.

        Raises:
            ValueError: naming the file, if it is missing, not an ``.npz`` archive, of
                another kind (a forward model: use ``forward_models.load``) or malformed.
        """
        source = repr(os.fspath(path))
        meta, arrays = io.read_archive(path)
        if meta is not None:
            kind = meta.get("format")
            if kind == io.FORMAT:
                raise ValueError(
                    f"{source} holds a forward model ({meta.get('class')}), not an LWPR "
                    "regressor: load it with forward_models.load"
                )
            if kind != FILE_FORMAT:
                raise ValueError(f"{source} is not an LWPR model file (format {kind!r})")
            if meta.get("version") != FILE_VERSION:
                raise ValueError(
                    f"{source}: LWPR file version {meta.get('version')} is not {FILE_VERSION}"
                )
        try:
            return cls.from_arrays(arrays, backend=backend)
        except ValueError as exc:
            raise ValueError(f"cannot load an LWPR model from {source}: {exc}") from exc
