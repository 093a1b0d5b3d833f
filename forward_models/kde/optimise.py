"""Differential evolution over a whole batch of queries (Storn & Price 1997; paper §8.3).

:func:`batch_differential_evolution` maximises ``n`` independent objectives at once: the
population is one array ``(n, S, D)``, each generation makes one vectorised call of the
objective for every still-running query, and a query stops when its population has
converged (the spread of its fitness falls below ``atol``, SciPy's criterion with an
absolute tolerance: the objective is a log density, whose offset is arbitrary). The
strategy is SciPy's default ``best1bin`` with dithered mutation in ``[0.5, 1)`` and a
greedy selection; crossover probability ``alpha`` as in the paper.

:func:`numba_differential_evolution` is the same strategy compiled, one call for the whole
batch with the objective inlined; it is the one KDEF runs, being the fastest of the three
(docs/design-notes.md, "KDEF optimiser: compiled batch DE"). The numpy batch and
:func:`scipy_differential_evolution` (one :func:`scipy.optimize.differential_evolution` per
query, initial population given, vectorised objective) are kept as the alternatives it is
measured against by :func:`forward_models.kde.bench.bench_kdef`
(``python -m forward_models bench kdef``).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numba
import numpy as np
from numpy.typing import NDArray

from forward_models.kde.density import log_product_one

__all__ = [
    "batch_differential_evolution",
    "numba_differential_evolution",
    "scipy_differential_evolution",
]

Objective = Callable[[NDArray[np.int64], NDArray[np.float64]], NDArray[np.float64]]
"""``objective(query_indices (k,), population (k, S, D)) -> fitness (k, S)`` (maximised)."""


def batch_differential_evolution(
    objective: Objective,
    population: NDArray[np.float64],
    rng: np.random.Generator,
    *,
    generations: int,
    crossover: float,
    atol: float = 0.05,
    project: Callable[[NDArray[np.float64]], NDArray[np.float64]] | None = None,
    fitness: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], int]:
    """Maximise ``n`` objectives with one population each.

    Args:
        objective: vectorised fitness, see :data:`Objective`.
        population: ``(n, S, D)`` initial candidates (``S >= 3``).
        rng: the random generator.
        generations: the most generations to run.
        crossover: binomial crossover probability ``alpha``.
        atol: a query stops when ``std(fitness) <= atol``.
        project: maps trial candidates ``(k, S, D)`` back to the valid set (e.g.
            renormalising quaternions).
        fitness: ``(n, S)`` fitness of ``population`` if already known.

    Returns:
        ``(population, fitness, generations_run)``: the final ``(n, S, D)`` population, its
        ``(n, S)`` fitness and the number of generations the slowest query ran.
    """
    pop = np.array(population, dtype=np.float64)
    n, s, dim = pop.shape
    all_idx = np.arange(n)
    fit = objective(all_idx, pop) if fitness is None else np.array(fitness, dtype=np.float64)
    active = all_idx[~_converged(fit, atol)]
    ran = 0
    if s < 3:
        return pop, fit, ran
    rows = np.arange(s)
    for _ in range(generations):
        if active.size == 0:
            break
        ran += 1
        k = active.size
        p, fa = pop[active], fit[active]
        best = p[np.arange(k), np.argmax(fa, axis=1)]  # (k, D)
        # two distinct partners, both different from the member itself
        r1 = (rows + rng.integers(1, s, size=(k, s))) % s
        step = rng.integers(1, s - 1, size=(k, s))
        r2 = (r1 + step) % s
        r2 = np.where(r2 == rows, (r2 + 1) % s, r2)
        r2 = np.where(r2 == r1, (r2 + 1) % s, r2)
        r2 = np.where(r2 == rows, (r2 + 1) % s, r2)
        kk = np.arange(k)[:, None]
        scale = rng.uniform(0.5, 1.0)
        mutant = best[:, None, :] + scale * (p[kk, r1] - p[kk, r2])
        cross = rng.random((k, s, dim)) < crossover
        cross[kk, rows[None, :], rng.integers(0, dim, size=(k, s))] = True
        trial = np.where(cross, mutant, p)
        if project is not None:
            trial = project(trial)
        ft = objective(active, trial)
        better = ft >= fa
        p = np.where(better[..., None], trial, p)
        fa = np.where(better, ft, fa)
        pop[active] = p
        fit[active] = fa
        active = active[~_converged(fa, atol)]
    return pop, fit, ran


def _converged(fit: NDArray[np.float64], atol: float) -> NDArray[np.bool_]:
    finite = np.where(np.isfinite(fit), fit, np.nan)
    with np.errstate(invalid="ignore"):
        spread = np.nanstd(finite, axis=1) if finite.shape[1] else np.zeros(len(fit))
    all_bad = ~np.isfinite(fit).any(axis=1)
    return all_bad | (np.nan_to_num(spread, nan=np.inf) <= atol)


def scipy_differential_evolution(
    objective: Objective,
    population: NDArray[np.float64],
    rng: np.random.Generator,
    *,
    generations: int,
    crossover: float,
    atol: float = 0.05,
    project: Callable[[NDArray[np.float64]], NDArray[np.float64]] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], int]:
    """The same maximisation with one :func:`scipy.optimize.differential_evolution` per query.

    Bounds (required by SciPy) are the box of the initial population widened by its own
    size on each side. Arguments as :func:`batch_differential_evolution`.

    Returns:
        ``(best, fitness, generations_run)``: the best candidate of each query as a
        population of one ``(n, 1, D)``, its ``(n, 1)`` fitness and the most iterations
        any query ran.
    """
    from scipy.optimize import differential_evolution

    n, _, dim = population.shape
    best = np.empty((n, 1, dim))
    best_fit = np.empty((n, 1))
    most = 0
    for i in range(n):
        init = population[i]
        lo, hi = init.min(axis=0), init.max(axis=0)
        width = np.maximum(hi - lo, 1e-9)
        bounds = list(zip(lo - width, hi + width, strict=True))
        idx = np.array([i])

        def negative(x: NDArray[np.float64], idx: NDArray[np.int64] = idx) -> NDArray[np.float64]:
            cand = x.T[None]  # SciPy passes (D, S)
            if project is not None:
                cand = project(cand)
            return -objective(idx, cand)[0]

        res = differential_evolution(
            negative,
            bounds,
            init=np.clip(init, lo - width, hi + width),
            maxiter=generations,
            recombination=crossover,
            tol=0.0,
            atol=atol,
            polish=False,
            vectorized=True,
            updating="deferred",
            seed=rng,
        )
        x = res.x[None, None]
        best[i] = project(x)[0] if project is not None else x[0]
        best_fit[i] = -res.fun
        most = max(most, res.nit)
    return best, best_fit, most


@numba.njit(cache=True)
def _de_numba(
    pop, fit, frames, counts, yhat, logw, hinv, tau, kind, generations, crossover, atol, seeds
):
    """In-place best1bin DE of every query (one compiled call for the batch).

    Each query reseeds numba's generator with ``seeds[i]`` before it starts, so a query's
    result depends only on its own seed (and the loop could run in parallel threads).
    """
    n, s, dim = pop.shape
    runs = np.zeros(n, dtype=np.int64)
    for i in numba.prange(n):
        np.random.seed(seeds[i])  # noqa: NPY002 (numba: legacy API only)
        pose = np.empty(7)
        enc = np.empty((frames.shape[2], dim))
        trial = np.empty(dim)
        ran = 0
        for _ in range(generations):
            # convergence: spread of the population's log densities
            mean = 0.0
            for c in range(s):
                mean += fit[i, c]
            mean /= s
            var = 0.0
            for c in range(s):
                var += (fit[i, c] - mean) ** 2
            if not math.isfinite(mean) or math.sqrt(var / s) <= atol:
                break
            ran += 1
            best = 0
            for c in range(1, s):
                if fit[i, c] > fit[i, best]:
                    best = c
            scale = 0.5 + 0.5 * np.random.random()  # noqa: NPY002 (numba: legacy API only)
            for c in range(s):
                r1 = np.random.randint(0, s - 1)  # noqa: NPY002 (numba: legacy API only)
                if r1 >= c:
                    r1 += 1
                r2 = np.random.randint(0, s - 2)  # noqa: NPY002 (numba: legacy API only)
                lo, hi = min(c, r1), max(c, r1)
                if r2 >= lo:
                    r2 += 1
                if r2 >= hi:
                    r2 += 1
                jrand = np.random.randint(0, dim)  # noqa: NPY002 (numba: legacy API only)
                for e in range(dim):
                    if e == jrand or np.random.random() < crossover:  # noqa: NPY002 (numba: legacy API only)
                        trial[e] = pop[i, best, e] + scale * (pop[i, r1, e] - pop[i, r2, e])
                    else:
                        trial[e] = pop[i, c, e]
                if kind != 0:  # quaternion candidates: unit norm, qw >= 0
                    nrm = math.sqrt(trial[3] ** 2 + trial[4] ** 2 + trial[5] ** 2 + trial[6] ** 2)
                    sgn = -1.0 if trial[6] < 0 else 1.0
                    for e in range(3, 7):
                        trial[e] = sgn * trial[e] / nrm
                f_new = log_product_one(
                    trial, i, frames, counts, yhat, logw, hinv, tau, kind, pose, enc, fit[i, c]
                )
                if f_new >= fit[i, c]:
                    fit[i, c] = f_new
                    for e in range(dim):
                        pop[i, c, e] = trial[e]
        runs[i] = ran
    return runs


def numba_differential_evolution(
    population: NDArray[np.float64],
    fitness: NDArray[np.float64],
    problem: tuple,
    kind: int,
    rng: np.random.Generator,
    *,
    generations: int,
    crossover: float,
    atol: float = 0.05,
) -> tuple[NDArray[np.float64], NDArray[np.float64], int]:
    """The DE of :func:`batch_differential_evolution`, compiled: one call for all queries.

    Same strategy (best1bin, dither in ``[0.5, 1)``, binomial crossover, greedy
    selection, stop at ``std(fitness) <= atol``) but with SciPy's *immediate* updating (a
    better trial replaces its parent at once) and the objective inlined
    (:func:`forward_models.kde.density.log_product_one`). Quaternion trials are
    renormalised. numba's generator is seeded from ``rng``, so results are reproducible.

    Args:
        population: ``(n, S, D)`` initial candidates.
        fitness: ``(n, S)`` their log densities.
        problem: ``(frames, counts, yhat, logw, hinv, tau)``, the arrays taken by
            :func:`forward_models.kde.density.log_product`.
        kind: parameterisation code (:func:`forward_models.kde.density.kind_of`).
        rng: the random generator.
        generations: the most generations to run.
        crossover: binomial crossover probability ``alpha``.
        atol: a query stops when ``std(fitness) <= atol``.

    Returns:
        ``(population, fitness, generations_run)`` as :func:`batch_differential_evolution`.
    """
    pop = np.array(population, dtype=np.float64)
    fit = np.array(fitness, dtype=np.float64)
    frames, counts, yhat, logw, hinv, tau = (np.ascontiguousarray(a) for a in problem)
    seeds = rng.integers(0, 2**31 - 1, size=len(pop))
    runs = _de_numba(
        pop, fit, frames, counts, yhat, logw, hinv, tau, kind, generations, crossover, atol, seeds
    )
    return pop, fit, int(runs.max()) if len(runs) else 0
