"""CEM and MPPI as optimisers of action sequences (no model), and the agent that composes them."""

from __future__ import annotations

import numpy as np
import pytest

from forward_models import Stationary
from forward_models.planning import (
    CEM,
    MAX_STEP,
    MPPI,
    CEMOptimiser,
    DecomposedCost,
    MPPIOptimiser,
    OptimiserResult,
    PushGoalCost,
    RecedingHorizonAgent,
    WarmStart,
)
from push_envs.data import PushContext, PushDataset, PushEpisode
from push_envs.objects import get as get_object

H, D = 6, 2
TARGET = np.linspace(-0.8, 0.8, H * D).reshape(H, D)  # inside the bounds (-1, 1)
OPTIMISERS = [
    lambda **kw: CEMOptimiser(bounds=(-1.0, 1.0), noise_std=0.5, **kw),
    lambda **kw: MPPIOptimiser(bounds=(-1.0, 1.0), noise_std=0.5, temperature=0.1, **kw),
]
IDS = ["CEM", "MPPI"]


class Recorder:
    """An objective that remembers every call's candidates and costs."""

    def __init__(self, fn):
        self.fn = fn
        self.candidates: list[np.ndarray] = []
        self.costs: list[np.ndarray] = []

    def __call__(self, candidates):
        costs = self.fn(candidates)
        self.candidates.append(candidates.copy())
        self.costs.append(np.asarray(costs, dtype=np.float64))
        return costs


def squared_distance(candidates):
    return np.sum((candidates - TARGET) ** 2, axis=(1, 2))


@pytest.mark.parametrize("make", OPTIMISERS, ids=IDS)
def test_minimises_a_quadratic_within_the_bounds(make):
    optimiser = make(n_candidates=200, n_iterations=8)
    start = WarmStart.zeros(H, D)
    objective = Recorder(squared_distance)
    result = optimiser.optimise(objective, start, np.random.default_rng(0))
    assert isinstance(result, OptimiserResult) and result.plan.shape == (H, D)
    assert len(objective.costs) == 8  # one call per iteration
    assert squared_distance(result.plan[None])[0] < 0.2 * squared_distance(start.mean[None])[0]
    for candidates in objective.candidates:
        assert candidates.shape == (200, H, D) and np.abs(candidates).max() <= 1.0


@pytest.mark.parametrize("make", OPTIMISERS, ids=IDS)
def test_the_same_generator_state_gives_the_same_result(make):
    optimiser = make(n_candidates=16, n_iterations=2)
    a = optimiser.optimise(squared_distance, WarmStart.zeros(H, D), np.random.default_rng(3))
    b = optimiser.optimise(squared_distance, WarmStart.zeros(H, D), np.random.default_rng(3))
    assert np.array_equal(a.plan, b.plan) and a.cost == b.cost


def test_cem_returns_the_cheapest_candidate_it_evaluated():
    objective = Recorder(squared_distance)
    result = CEMOptimiser(bounds=(-1, 1), n_candidates=20, n_iterations=3).optimise(
        objective, WarmStart.zeros(H, D), np.random.default_rng(1)
    )
    # brute force over every evaluated candidate, first occurrence on ties
    costs = np.concatenate(objective.costs)
    best = int(np.argmin(costs))
    assert result.cost == costs[best]
    assert result.found_at == divmod(best, 20)
    call, row = result.found_at
    assert np.array_equal(result.plan, objective.candidates[call][row])


def test_mppi_reports_the_best_candidate_of_its_last_iteration():
    objective = Recorder(squared_distance)
    result = MPPIOptimiser(bounds=(-1, 1), n_candidates=20, n_iterations=3).optimise(
        objective, WarmStart.zeros(H, D), np.random.default_rng(1)
    )
    last = objective.costs[-1]
    assert result.found_at == (2, int(np.argmin(last))) and result.cost == last.min()
    assert np.array_equal(result.warm_start.mean, result.plan)
    assert result.warm_start.elites.shape == (0, H, D)


def test_cem_evaluates_the_kept_elites_and_the_mean_first():
    rng = np.random.default_rng(0)
    elites = rng.uniform(-1, 1, (2, H, D))
    start = WarmStart(mean=np.full((H, D), 0.1), elites=elites)
    objective = Recorder(squared_distance)
    optimiser = CEMOptimiser(bounds=(-1, 1), n_candidates=10, n_elites=5, n_iterations=2)
    result = optimiser.optimise(objective, start, rng)
    first = objective.candidates[0]
    assert np.array_equal(first[:2], elites) and np.array_equal(first[2], start.mean)
    # the kept elites of the last iteration (round(0.3 * 5) = 2) are its cheapest candidates
    order = np.argsort(objective.costs[-1], kind="stable")
    assert np.array_equal(result.warm_start.elites, objective.candidates[-1][order[:2]])


def test_mppi_evaluates_its_mean_first():
    start = WarmStart(mean=np.full((H, D), 0.2), elites=np.zeros((0, H, D)))
    objective = Recorder(squared_distance)
    MPPIOptimiser(bounds=(-1, 1), n_candidates=8, n_iterations=1).optimise(
        objective, start, np.random.default_rng(0)
    )
    assert np.array_equal(objective.candidates[0][0], start.mean)


def test_per_dimension_bounds_are_kept():
    optimiser = MPPIOptimiser(bounds=([-0.1, -1.0], [0.1, 1.0]), noise_std=2.0, n_iterations=1)
    objective = Recorder(squared_distance)
    optimiser.optimise(objective, WarmStart.zeros(H, D), np.random.default_rng(0))
    candidates = objective.candidates[0]
    assert np.abs(candidates[..., 0]).max() == 0.1 and np.abs(candidates[..., 1]).max() == 1.0


@pytest.mark.parametrize("make", OPTIMISERS, ids=IDS)
def test_a_nan_cost_never_wins(make):
    def nan_for_most(candidates):
        costs = squared_distance(candidates)
        costs[1:] = np.nan  # only the first candidate (the mean, or a kept elite) is valid
        return costs

    result = make(n_candidates=8, n_iterations=2).optimise(
        nan_for_most, WarmStart.zeros(H, D), np.random.default_rng(0)
    )
    assert np.isfinite(result.cost) and result.found_at[1] == 0


@pytest.mark.parametrize("make", OPTIMISERS, ids=IDS)
def test_when_every_cost_is_nan_the_mean_is_kept(make):
    start = WarmStart(mean=np.full((H, D), 0.3), elites=np.zeros((0, H, D)))
    result = make(n_candidates=8, n_iterations=2).optimise(
        lambda c: np.full(len(c), np.nan), start, np.random.default_rng(0)
    )
    assert result.cost == np.inf and np.array_equal(result.plan, start.mean)


def test_cem_reports_no_candidate_when_every_cost_is_infinite():
    result = CEMOptimiser(bounds=(-1, 1), n_candidates=8).optimise(
        lambda c: np.full(len(c), np.inf), WarmStart.zeros(H, D), np.random.default_rng(0)
    )
    assert result.found_at is None


@pytest.mark.parametrize("make", OPTIMISERS, ids=IDS)
def test_an_objective_of_the_wrong_shape_is_refused(make):
    with pytest.raises(ValueError, match=r"objective returned costs of shape \(8, 1\)"):
        make(n_candidates=8).optimise(
            lambda c: np.zeros((len(c), 1)), WarmStart.zeros(H, D), np.random.default_rng(0)
        )


@pytest.mark.parametrize("cls", [CEMOptimiser, MPPIOptimiser])
@pytest.mark.parametrize("bounds", [(1.0, -1.0), (0.0, np.inf), ("a", 1.0)])
def test_bad_bounds(cls, bounds):
    with pytest.raises(ValueError, match="bounds"):
        cls(bounds=bounds)


def test_warm_start_zeros_and_shift():
    start = WarmStart.zeros(4, 2)
    assert start.mean.shape == (4, 2) and start.elites.shape == (0, 4, 2)
    mean = np.arange(8.0).reshape(4, 2)
    elites = np.arange(16.0).reshape(2, 4, 2)
    shifted = WarmStart(mean, elites).shifted(1)
    assert np.array_equal(shifted.mean, [[2, 3], [4, 5], [6, 7], [0, 0]])
    assert np.array_equal(shifted.elites[:, :3], elites[:, 1:]) and np.all(
        shifted.elites[:, 3] == 0
    )


# --------------------------------------------------------------------- the agent composes
BOX = get_object("box")


@pytest.fixture(scope="module")
def still_model() -> Stationary:
    pose = BOX.rest_pose()
    finger = np.tile([-0.07, 0.0, 0.03, 0.0, 0.0, 0.0, 1.0], (3, 1))
    objects = np.tile(pose, (3, 1))
    episode = PushEpisode(finger, objects, objects, np.zeros(3, bool), PushContext(obj=BOX))
    return Stationary().fit(PushDataset((episode,)))


class ScriptedOptimiser:
    """Returns a known plan and warm start; records the warm starts it is given."""

    n_candidates = 4
    n_iterations = 1

    def __init__(self):
        self.starts: list[WarmStart] = []

    def optimise(self, objective, warm_start, rng):
        self.starts.append(warm_start)
        h = warm_start.mean.shape[0]
        candidates = np.full((4, h, 2), 0.001) * np.arange(1, 5)[:, None, None]
        costs = objective(candidates)
        plan = candidates[2] + np.arange(h)[:, None] * 1e-4
        marker = np.full((1, h, 2), 7.0)
        return OptimiserResult(plan, float(costs[2]), (0, 2), WarmStart(plan + 1, marker))


def _obs():
    return np.concatenate([[-0.07, 0.0, 0.03, 0.0, 0.0, 0.0, 1.0], BOX.rest_pose()])


def test_the_agent_warm_starts_with_the_shifted_previous_solution(still_model):
    optimiser = ScriptedOptimiser()
    agent = RecedingHorizonAgent(still_model, optimiser, horizon=5, replan_every=2, seed=0)
    actions = [agent.act(_obs(), (0.1, 0.0, 0.0)) for _ in range(3)]
    assert len(optimiser.starts) == 2
    cold, warm = optimiser.starts
    assert np.array_equal(cold.mean, np.zeros((5, 2))) and cold.elites.shape == (0, 5, 2)
    plan = np.full((5, 2), 0.003) + np.arange(5)[:, None] * 1e-4
    assert np.array_equal(warm.mean, WarmStart(plan + 1, np.zeros((0, 5, 2))).shifted(2).mean)
    assert np.array_equal(warm.elites[0, :3], np.full((3, 2), 7.0))
    assert np.all(warm.elites[0, 3:] == 0)
    assert np.array_equal(np.array(actions)[:2, :2], plan[:2])
    assert np.array_equal(np.array(actions)[2, :2], plan[0])  # the new plan's first step
    # the recorded cost and terms are those of the candidate the optimiser pointed at
    assert agent.last_cost == pytest.approx(sum(agent.last_terms.values()))
    assert agent.stats.model_calls == 2 and agent.stats.rollouts == 8
    agent.reset()
    agent.act(_obs(), (0.1, 0.0, 0.0))
    assert np.array_equal(optimiser.starts[-1].mean, np.zeros((5, 2)))


def test_an_optimiser_plan_of_the_wrong_shape_is_refused(still_model):
    class Short(ScriptedOptimiser):
        def optimise(self, objective, warm_start, rng):
            result = super().optimise(objective, warm_start, rng)
            return result._replace(plan=result.plan[:-1])

    agent = RecedingHorizonAgent(still_model, Short(), horizon=5)
    with pytest.raises(ValueError, match=r"plan of shape \(4, 2\), expected \(5, 2\)"):
        agent.act(_obs(), (0.1, 0.0, 0.0))


def test_mppi_and_cem_build_the_agent_with_their_optimiser(still_model):
    mppi = MPPI(still_model, horizon=7, n_candidates=9, temperature=0.01, max_step=0.004)
    assert isinstance(mppi, RecedingHorizonAgent) and isinstance(mppi.optimiser, MPPIOptimiser)
    assert mppi.horizon == 7 and mppi.optimiser.n_candidates == 9
    assert mppi.optimiser.temperature == 0.01 and mppi.optimiser.bounds == (-0.004, 0.004)
    cem = CEM(still_model, n_elites=3, keep_elites_fraction=0.5, replan_every=2)
    assert isinstance(cem.optimiser, CEMOptimiser) and cem.replan_every == 2
    assert cem.optimiser.n_elites == 3 and cem.optimiser.keep_elites_fraction == 0.5
    assert cem.optimiser.bounds == (-MAX_STEP, MAX_STEP)


def test_a_cost_without_terms_is_used_as_it_is(still_model):
    assert isinstance(PushGoalCost(), DecomposedCost)

    def final_x(object_poses, finger_poses, goal, info, **context):
        return np.abs(finger_poses[:, -1, 0] - goal[0])

    assert not isinstance(final_x, DecomposedCost)
    agent = MPPI(still_model, cost=final_x, horizon=4, n_candidates=8, seed=0)
    action = agent.act(_obs(), (0.1, 0.0, 0.0))
    assert action[0] > 0 and agent.last_terms == {} and np.isfinite(agent.last_cost)

    agent = MPPI(still_model, cost=lambda *args, **kwargs: np.zeros(3), horizon=4)
    with pytest.raises(ValueError, match=r"the cost returned shape \(3,\), expected \(64,\)"):
        agent.act(_obs(), (0.1, 0.0, 0.0))
