"""KDE and KDEF: densities against brute force, the optimiser, the predictors."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import forward_models
from forward_models import BaseForwardModel, KeptStillWarning, StepResult
from forward_models.contacts import factor_outputs
from forward_models.kde import KDE, KDEF, select_bandwidth_scale
from forward_models.kde.density import (
    KIND_EULER,
    KIND_QUAT,
    KIND_VMF,
    KernelSet,
    inverse_variances,
    log_product,
    map_to_object,
)
from forward_models.kde.model import BANDWIDTH_CANDIDATES
from forward_models.kde.optimise import (
    batch_differential_evolution,
    numba_differential_evolution,
    scipy_differential_evolution,
)
from forward_models.parameterisation import EULER, QUAT, VMF, get_parameterisation
from push_envs import objects
from push_envs.data import PushContext, PushDataset, PushEpisode
from push_envs.poses import compose, inverse

ROTATIONS = ("euler", "quat", "vmf")


def _random_poses(rng, n, scale=0.05, angle=0.3):
    pos = rng.normal(scale=scale, size=(n, 3))
    quat = Rotation.from_rotvec(rng.normal(scale=angle, size=(n, 3))).as_quat()
    return np.concatenate([pos, quat], axis=1)


# ------------------------------------------------------------------------ registry
def test_all_eighteen_names_registered_with_flags():
    names = [
        f"{alg}-{info}{r}" for alg in ("KDE", "KDEF") for info in ("G", "GA", "GAE") for r in "eqv"
    ]
    assert set(names) <= set(forward_models.available())
    for name in names:
        model = forward_models.make(name)
        assert model.name == name
        assert model.is_density
        pools = name.startswith("KDEF-GA")
        assert model.accepts_several_objects is pools, name
    assert isinstance(forward_models.make("KDEF-GAEv"), KDEF)
    assert isinstance(forward_models.make("KDE-Ge"), KDE)


def test_bad_hyperparameters_raise_on_fit(box_pushes):
    for bad in ({"info": "GE"}, {"rotation": "axis"}, {"population": 2}, {"crossover": 2.0}):
        with pytest.raises(ValueError):
            KDEF(**bad).fit(box_pushes)


# ------------------------------------------------------------------------ distances
@pytest.mark.parametrize("rotation", ROTATIONS)
def test_kernel_distances_match_eqs_17_to_19_by_hand(rotation):
    rng = np.random.default_rng(0)
    param = get_parameterisation(rotation)
    y, yhat = _random_poses(rng, 2, angle=0.2)
    enc, enc_hat = param.encode(y), param.encode(yhat)
    if rotation == "vmf":
        h = np.array([2e-4, 3e-4, 5e-4, 40.0])
        dot = abs(float(np.dot(enc[3:], enc_hat[3:])))
        by_hand = np.sum((enc[:3] - enc_hat[:3]) ** 2 / h[:3]) + 2 * h[3] * (1 - dot)  # eq. 18-19
    else:
        h = rng.uniform(1e-4, 1e-2, size=param.dim)
        by_hand = np.sum((enc - enc_hat) ** 2 / h)  # eq. 17
    assert param.distance(enc, enc_hat, h) == pytest.approx(by_hand)
    # the compiled kernel: one factor, one kernel of weight 1, identity frame -> -d/2
    kind = {"euler": KIND_EULER, "quat": KIND_QUAT, "vmf": KIND_VMF}[rotation]
    value = log_product(
        enc[None, None],
        np.array([0, 0, 0, 0, 0, 0, 1.0]).reshape(1, 1, 1, 7),
        np.ones((1, 1), dtype=np.int64),
        enc_hat.reshape(1, 1, 1, -1),
        np.zeros((1, 1, 1)),
        inverse_variances(param, h[None])[None],
        np.ones((1, 1)),
        kind,
    )
    assert value[0, 0] == pytest.approx(-0.5 * by_hand, rel=1e-9)


@pytest.mark.parametrize("rotation", ROTATIONS)
def test_compiled_frame_maps_match_pose_algebra(rotation):
    rng = np.random.default_rng(1)
    param = get_parameterisation(rotation)
    motion = _random_poses(rng, 5, scale=0.01, angle=0.1)
    frames = _random_poses(rng, 5, scale=0.05, angle=1.0)
    kind = {"euler": KIND_EULER, "quat": KIND_QUAT, "vmf": KIND_VMF}[rotation]
    # F y F^{-1} (factor sample -> object motion)
    mapped = map_to_object(param.encode(motion)[None], frames[None], kind)[0]
    expected = compose(frames, compose(motion, inverse(frames)))
    np.testing.assert_allclose(param.decode(mapped), expected, atol=1e-12)
    # F^{-1} y F inside log_product: the density of a kernel at factor_outputs is maximal
    y_f = factor_outputs(motion, frames[:, None])[:, 0]
    h = np.full((1, param.bandwidth_dim), 1e-4)
    if rotation == "vmf":
        h[0, 3] = 100.0
    value = log_product(
        param.encode(motion)[:, None],
        frames.reshape(5, 1, 1, 7),
        np.ones((5, 1), dtype=np.int64),
        param.encode(y_f).reshape(5, 1, 1, -1),
        np.zeros((5, 1, 1)),
        inverse_variances(param, h)[None],
        np.ones((5, 1)),
        kind,
    )
    np.testing.assert_allclose(value, 0.0, atol=1e-9)


# ------------------------------------------------------------------------ density vs brute force
def _brute_force_log_density(model, obj, b, a, a1, motion):
    """Slow twin of ``log_density``: every kernel of every factor, eq. 9/15 written out.

    Each factor's log density is weighted by its support weight, from the nearest of all
    its kernels: ``(radius^2 - delta) / (radius^2 - radius^2 / 4)`` clipped to ``[0, 1]``,
    ``delta`` the squared distance per input dimension; contact experts' weights are
    multiplied by ``1 - tau_G`` under ``contact_weighting="complement"``.
    """
    from forward_models.contacts import step_information

    param = model.param_
    si = step_information(
        obj, b, a, a1, info=model.info, config=model._config(), points=model._points(obj)
    )
    out = np.zeros(motion.shape[:2])
    tau_global = np.ones(len(b))
    used = np.zeros(len(b), dtype=bool)
    for f, fac in enumerate(model._factors(si, len(b))):
        ks = fac.kernels
        px = ks.hx.shape[0]
        for i in range(len(b)):
            if not fac.on[i]:
                continue
            xq = param.encode(fac.x[i]).reshape(-1)
            dx = sum(
                param.distance(
                    xq[p * param.dim : (p + 1) * param.dim],
                    ks.x[:, p * param.dim : (p + 1) * param.dim],
                    ks.hx[p],
                )
                for p in range(px)
            )
            r = model.support_radius
            delta = dx.min() * model.bandwidth_scale**2 / len(xq)  # theta = 1 bandwidths
            tau = 1.0 if r is None else float(np.clip((r**2 - delta) / (0.75 * r**2), 0, 1))
            if f == 0:
                tau_global[i] = tau
            elif model.contact_weighting == "complement":
                tau *= 1.0 - tau_global[i]
            used[i] |= tau > 0
            logw = -0.5 * dx
            logw -= np.logaddexp.reduce(logw)
            hy = ks.hy.copy()  # components the factor ignores: infinite bandwidth
            if param.name == "vmf":
                hy[:, :3] = np.where(ks.y_mask[:, :3] > 0, hy[:, :3], np.inf)
                hy[:, 3] = np.where(ks.y_mask[:, 3] > 0, hy[:, 3], 0.0)
            else:
                hy = np.where(ks.y_mask > 0, hy, np.inf)
            for c in range(motion.shape[1]):
                y_f = factor_outputs(motion[i, c], fac.frames[i])  # (P, 7)
                dy = sum(
                    param.distance(
                        param.encode(y_f[p]),
                        ks.y[:, p * param.dim : (p + 1) * param.dim],
                        hy[p],
                    )
                    for p in range(len(y_f))
                )
                out[i, c] += tau * np.logaddexp.reduce(logw - 0.5 * dy)
    out[~used] = -np.inf  # no factor trusted: no density (the object would keep still)
    return out


@pytest.mark.parametrize(
    ("name", "weighting", "theta"),
    [
        ("KDEF-GAEq", "complement", 1.0),
        ("KDEF-GAEq", "complement", 0.5),
        ("KDEF-GAEq", "product", 1.0),
        ("KDEF-GAEv", "product", 1.0),
        ("KDEF-GAe", "product", 1.0),
        ("KDE-GAEq", "complement", 1.0),
    ],
)
def test_tiny_model_density_equals_brute_force_sum(name, weighting, theta, box_pushes):
    tiny = PushDataset(box_pushes.episodes[:1])
    # a small support radius: some factors of these queries are partly or not trusted
    model = forward_models.make(
        name,
        n_kernels=100_000,
        support_radius=0.6,
        contact_weighting=weighting,
        bandwidth_scale=theta,
        global_frame="heading",
    ).fit(tiny)
    model.set_params(kernel_weight_floor=0.0)  # keep every kernel: the exact sum
    ep = tiny[0]
    t = np.arange(ep.first_contact + 2, ep.n_steps, 25)
    b, a, a1 = ep.object_poses[t], ep.finger_poses[t].copy(), ep.finger_poses[t + 1].copy()
    # KDEF: the finger 5 mm aside, where the global expert is only partly trusted (KDE's
    # one joint factor, of 91 dimensions, would trust nothing there)
    shift = 0.005 if name.startswith("KDEF") else 0.0
    a[:, 1] += shift
    a1[:, 1] += shift
    rng = np.random.default_rng(2)
    from push_envs.motions import body_motion

    true = body_motion(b, ep.object_poses[t + 1])
    motion = np.stack([true, compose(true, _random_poses(rng, len(t), 0.002, 0.01))], axis=1)
    fast = model.log_density(b, a, a1, motion)
    slow = _brute_force_log_density(model, ep.obj, b, a, a1, motion)
    np.testing.assert_allclose(fast, slow, rtol=1e-7, atol=1e-7)
    assert np.isfinite(fast).any()
    if name.startswith("KDEF") and theta == 1.0:  # the case exercises partial weights
        from forward_models.contacts import step_information

        si = step_information(
            ep.obj, b, a, a1, info=model.info, config=model._config(), points=model._points(ep.obj)
        )
        tau = model._problem(model._factors(si, len(b)), len(b)).tau
        assert np.any((tau > 0.05) & (tau < 0.95)), tau


# ------------------------------------------------------------------------ optimiser
def _two_mixture_problem(n=3):
    """Product of two 1-D Gaussian mixtures on the x coordinate (euler vectors)."""
    dim = 6
    frames = np.broadcast_to(np.array([0, 0, 0, 0, 0, 0, 1.0]), (n, 2, 1, 7)).copy()
    counts = np.full((n, 2), 2, dtype=np.int64)
    yhat = np.zeros((n, 2, 2, dim))
    yhat[:, 0, 0, 0], yhat[:, 0, 1, 0] = 0.0, 1.0  # factor 1: kernels at 0 and 1 (x, metres)
    yhat[:, 1, 0, 0], yhat[:, 1, 1, 0] = 0.4, 3.0  # factor 2: kernels at 0.4 and 3
    logw = np.log(np.full((n, 2, 2), 0.5))
    hinv = np.full((2, 1, dim), 1.0 / 0.01)  # variance 0.01 everywhere
    tau = np.ones((n, 2))
    # the product is dominated by N(0;.)N(0.4;.): mode at x = 0.2, all else 0
    return frames, counts, yhat, logw, hinv, tau


@pytest.mark.parametrize("optimiser", ["numba", "numpy", "scipy"])
def test_differential_evolution_finds_mode_of_product_of_mixtures(optimiser):
    prob = _two_mixture_problem()
    rng = np.random.default_rng(0)
    # the initial population of Fig. 8: kernel centres of either factor plus kernel noise
    centres = rng.choice(np.array([0.0, 1.0, 0.4, 3.0]), size=(3, 20))
    pop = rng.normal(scale=0.1, size=(3, 20, 6))
    pop[:, :, 0] += centres

    def objective(idx, cand):
        hinv, tau = prob[4], prob[5]
        return log_product(
            np.ascontiguousarray(cand), *(a[idx] for a in prob[:4]), hinv, tau[idx], KIND_EULER
        )

    options = {"generations": 300, "crossover": 0.9, "atol": 1e-6}
    if optimiser == "numba":
        fit = objective(np.arange(3), pop)
        out, fit, ran = numba_differential_evolution(pop, fit, prob, KIND_EULER, rng, **options)
    elif optimiser == "numpy":
        out, fit, ran = batch_differential_evolution(objective, pop, rng, **options)
    else:
        out, fit, ran = scipy_differential_evolution(objective, pop, rng, **options)
    best = out[np.arange(3), np.argmax(fit, axis=1)]
    expected = np.zeros(6)
    expected[0] = 0.2
    np.testing.assert_allclose(best, np.broadcast_to(expected, best.shape), atol=2e-3)
    assert 0 < ran <= 300


def test_differential_evolution_stops_early_when_converged():
    prob = _two_mixture_problem(1)
    rng = np.random.default_rng(1)
    pop = rng.normal(scale=0.3, size=(1, 16, 6))
    fit = log_product(pop, *prob, KIND_EULER)
    _, _, ran = numba_differential_evolution(
        pop, fit, prob, KIND_EULER, rng, generations=500, crossover=0.9, atol=0.05
    )
    assert ran < 200


@pytest.mark.filterwarnings("error::RuntimeWarning")  # a row of -inf weights is no NaN
def test_mean_point_estimate_is_the_mean_of_the_product(monkeypatch):
    """The importance-weighted mean of the draws against the product's mean by hand.

    The product of the two mixtures of :func:`_two_mixture_problem` (variance s^2 = 0.01)
    is a mixture of Gaussians N((a + b) / 2, s^2 / 2) over pairs of centres (a, b), with
    weights proportional to w_a w_b N(a - b; 0, 2 s^2); every other coordinate has mean 0.
    """
    from forward_models.kde import step as kde_step

    frames, counts, yhat, logw, hinv, tau = _two_mixture_problem(2)
    std = np.full((2, 6), 0.1)
    prob = kde_step.StepProblem(frames, counts, yhat, logw, tau, hinv, std)
    model = KDEF(rotation="euler", population=12)
    # the draws from factor 1 that land near the product are few (an effective sample of
    # about 3% of them): 480k draws give a standard error of about 6e-4
    monkeypatch.setattr(kde_step, "SAMPLE_POOL", 40_000)
    objective = kde_step.step_objective(model.param_, prob)
    pool, logr = kde_step.importance_pool(
        model.param_, model.population, prob, objective, np.random.default_rng(0)
    )
    estimate = kde_step.mean_motion(
        model.param_, pool, logr
    )  # (2, 7) poses, what point_estimate="mean" applies
    pairs = [(a, b) for a in (0.0, 1.0) for b in (0.4, 3.0)]
    pair_weights = np.array([np.exp(-((a - b) ** 2) / (2 * 0.02)) for a, b in pairs])
    expected = pair_weights @ [(a + b) / 2 for a, b in pairs] / pair_weights.sum()
    assert expected == pytest.approx(0.2033, abs=1e-4)  # mostly the pair (0, 0.4)
    np.testing.assert_allclose(estimate[:, 0], expected, atol=3e-3)
    np.testing.assert_allclose(estimate[:, 1:3], 0.0, atol=3e-3)
    angles = Rotation.from_quat(estimate[:, 3:]).magnitude()
    np.testing.assert_allclose(angles, 0.0, atol=3e-3)  # the angles have mean 0 too
    # a row whose draws the product all rules out: the plain mean of the proposal draws
    logr[1] = -np.inf
    fallback = kde_step.mean_motion(model.param_, pool, logr)
    np.testing.assert_allclose(fallback[1, :3], pool[1, :, :3].mean(axis=0), atol=1e-12)
    np.testing.assert_array_equal(fallback[0], estimate[0])


# kept still on purpose: six training pushes: some steps have no kernel
@pytest.mark.filterwarnings("ignore::forward_models.KeptStillWarning")
def test_point_estimate_mean_rollouts_are_seeded_and_validated(box_pushes):
    model = forward_models.make("KDEF-GAq", point_estimate="mean").fit(box_pushes)
    pose0, finger = _query(box_pushes)
    a = model.predict_rollout(pose0, finger, random_state=3)
    np.testing.assert_array_equal(a, model.predict_rollout(pose0, finger, random_state=3))
    mode = model.set_params(point_estimate="mode").predict_rollout(pose0, finger, random_state=3)
    assert not np.array_equal(a, mode)
    with pytest.raises(ValueError, match="point_estimate"):
        KDEF(point_estimate="median").fit(box_pushes)


# ------------------------------------------------------------------------ synthetic straight push
def _straight_pushes(n_pushes=5, steps=60, contact=10, speed=0.002):
    """A box that slides straight along +x at ``speed`` per step once the finger touches it."""
    box = objects.get("box")
    hx, hz = box.half_extents[0], box.half_extents[2]
    context = PushContext(obj=box)
    episodes = []
    for k in range(n_pushes):
        t = np.arange(steps + 1)
        moved = np.clip(t - contact, 0, None) * speed
        obj_poses = np.zeros((steps + 1, 7))
        obj_poses[:, 0] = moved
        obj_poses[:, 2] = hz
        obj_poses[:, 6] = 1.0
        finger = np.zeros((steps + 1, 7))
        finger[:, 0] = -hx - 0.015 - (contact - t) * speed
        finger[:, 0] = np.where(t >= contact, moved - hx - 0.015, finger[:, 0])
        finger[:, 1] = -0.02 + 0.01 * k
        finger[:, 2] = hz
        finger[:, 6] = 1.0
        episodes.append(
            PushEpisode(
                finger_poses=finger,
                object_poses=obj_poses,
                object_poses_true=obj_poses,
                contacts=t >= contact,
                context=context,
            )
        )
    return PushDataset(tuple(episodes))


@pytest.mark.parametrize("point_estimate", ["mode", "mean"])
@pytest.mark.parametrize("name", ["KDEF-GAq", "KDEF-GAEe", "KDE-Gv"])
def test_straight_sliding_box_is_reproduced(name, point_estimate):
    data = _straight_pushes()
    model = forward_models.make(name, point_estimate=point_estimate).fit(data)
    ep = _straight_pushes(3)[2]  # the middle push, finger y = 0
    out = model.predict_rollout(ep.object_poses[0], ep.finger_poses, random_state=0)
    np.testing.assert_allclose(out[:, :3], ep.object_poses[:, :3], atol=2e-3)
    step = np.diff(out[15:, 0])
    assert np.all(np.abs(step - 0.002) < 2e-4)


def _moved_scene(episode, yaw_deg=90.0, shift=(0.5, 0.3)):
    """The push's object and finger poses turned about the vertical and shifted (world)."""
    turn = np.array([*shift, 0.0, *Rotation.from_euler("z", yaw_deg, degrees=True).as_quat()])
    return tuple(
        compose(np.broadcast_to(turn, p.shape), p)
        for p in (episode.object_poses, episode.finger_poses)
    )


def test_contact_experts_carry_a_push_the_global_factor_never_saw():
    """The miniature of P2: the same push elsewhere on the table and turned 90 degrees.

    With the literal eq. 3 input (``global_frame="world"``) the global factor's inputs
    (the finger's motion in world axes, the object's place on the table) are far from its
    data: its support weight is 0, so KDEF-G keeps the box still (and warns), while the
    agent expert, whose frame moves with the box, carries it along the push as in
    training. In the heading frame (the default on flat ground) the moved push is the
    training push, and KDEF-G carries it too.
    """
    data = _straight_pushes()
    ep = _straight_pushes(3)[2]
    obj_poses, finger = _moved_scene(ep)
    expected = obj_poses
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        still = (
            # no finger separation: it would move the still box out of the finger's way
            forward_models.make("KDEF-Gq", global_frame="world", separate_finger=False)
            .fit(data)
            .predict_rollout(obj_poses[0], finger, random_state=0)
        )
    assert any("no training kernel" in str(w.message) for w in caught)
    np.testing.assert_allclose(still, np.broadcast_to(obj_poses[0], still.shape), atol=1e-12)
    heading = (
        forward_models.make("KDEF-Gq", global_frame="heading")
        .fit(data)
        .predict_rollout(obj_poses[0], finger)
    )
    np.testing.assert_allclose(heading[:, :3], expected[:, :3], atol=3e-3)
    model = forward_models.make("KDEF-GAq", global_frame="world").fit(data)
    out = model.predict_rollout(obj_poses[0], finger, random_state=0)
    np.testing.assert_allclose(out[:, :3], expected[:, :3], atol=3e-3)
    travel = np.linalg.norm(expected[-1, :3] - expected[0, :3])
    # sampling works where only the contact expert is on (its own proposal)
    samples = model.predict_rollout(obj_poses[0], finger, n_samples=3, random_state=0)
    assert samples.shape == (3, *finger.shape) and np.all(np.isfinite(samples))
    moved = np.linalg.norm(samples[:, -1, :2] - obj_poses[0, :2], axis=1)
    assert np.median(moved) > 0.5 * travel  # kept still (G off) would give 0


def test_contact_experts_stay_out_where_the_global_expert_has_data(box_pushes):
    """``contact_weighting="complement"``: inside G's support, KDEF-GA is KDEF-G.

    Along this training push the global expert is fully trusted (``tau_G = 1``) until the
    last steps, where its support dips (0.997) and the agent expert gets a share.
    """
    data = _straight_pushes()
    ep = _straight_pushes(3)[2]
    args = (ep.object_poses[0], ep.finger_poses)
    alone = forward_models.make("KDEF-Gq").fit(data).predict_rollout(*args, random_state=3)

    def first_difference(weighting):
        model = forward_models.make("KDEF-GAq", contact_weighting=weighting).fit(data)
        gap = np.abs(model.predict_rollout(*args, random_state=3) - alone).max(axis=1)
        return int(np.argmax(gap > 0)) if gap.max() > 0 else len(gap), gap.max()

    step, worst = first_difference("complement")
    assert step > 40 and worst < 5e-4  # identical through contact and most of the push
    step, _ = first_difference("product")
    assert step <= ep.first_contact + 2  # the paper's product: the agent expert joins in
    with pytest.raises(ValueError, match="contact_weighting"):
        forward_models.make("KDEF-GAq", contact_weighting="sum").fit(box_pushes)


def test_support_weights_fall_from_one_to_zero():
    from forward_models.kde.density import support_weights

    x_dim = 10
    per_dim = np.array([0.0, 1.0, 2.5, 4.0, 9.0])  # squared bandwidths per dimension
    tau = support_weights(per_dim * x_dim, x_dim, radius=2.0)
    np.testing.assert_allclose(tau, [1.0, 1.0, 0.5, 0.0, 0.0])
    np.testing.assert_array_equal(support_weights(np.array([3.0, np.inf]), 5, None), [1.0, 0.0])


def test_log_product_tempers_each_factor_by_its_support_weight():
    frames, counts, yhat, logw, hinv, _ = _two_mixture_problem(1)
    cand = np.zeros((1, 1, 6))
    cand[0, 0, 0] = 0.5

    def value(tau):
        return log_product(cand, frames, counts, yhat, logw, hinv, np.array([tau]), KIND_EULER)

    one = value([1.0, 0.0])[0, 0]
    two = value([0.0, 1.0])[0, 0]
    np.testing.assert_allclose(value([1.0, 1.0]), one + two, rtol=1e-12)
    np.testing.assert_allclose(value([0.5, 0.25]), 0.5 * one + 0.25 * two, rtol=1e-12)
    assert value([0.0, 0.0])[0, 0] == 0.0


# ------------------------------------------------------------------------ rollouts
def _query(dataset, n=2):
    eps = dataset[:n]
    return np.stack([e.object_poses[0] for e in eps]), np.stack([e.finger_poses for e in eps])


@pytest.mark.parametrize("name", ["KDEF-GAq", "KDEF-GAEq"])
def test_transfer_to_another_object_runs_and_is_deterministic(name, box_pushes):
    model = forward_models.make(name, random_state=4).fit(box_pushes)
    cylinder = objects.get("cylinder")
    pose0, finger = _query(box_pushes)
    pose0 = pose0.copy()
    pose0[:, 2] = cylinder.half_extents[2]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", KeptStillWarning)
        a = model.predict_rollout(pose0, finger, obj=cylinder)
        b = model.predict_rollout(pose0, finger, obj=cylinder)
    assert a.shape == finger.shape and np.all(np.isfinite(a))
    np.testing.assert_array_equal(a, b)


def test_models_without_contact_information_transfer_on_global_information(box_pushes):
    model = forward_models.make("KDE-Gq").fit(box_pushes)
    pose0, finger = _query(box_pushes, 1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", KeptStillWarning)
        out = model.predict_rollout(pose0, finger, obj=objects.get("cylinder"), random_state=0)
    assert np.all(np.isfinite(out))


def test_far_query_keeps_still_and_warns_with_the_count(box_pushes):
    # global information only, literal eq. 3 input: ten metres away nothing is near
    # (contact experts would still apply there, see
    # test_contact_experts_carry_a_push_the_global_factor_never_saw)
    model = forward_models.make(
        "KDEF-Gq",
        global_frame="world",
        separate_finger=False,  # the box must stay still
    ).fit(box_pushes)
    pose0, finger = _query(box_pushes, 1)
    far0 = pose0[0].copy()
    far_finger = finger[0].copy()
    far0[:2] += 10.0  # ten metres away from every training push, finger in the same place
    far_finger[:, :2] += 10.0
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = model.predict_rollout(far0, far_finger, random_state=0)
    messages = [str(w.message) for w in caught]
    assert len(messages) == 1 and "no training kernel" in messages[0]
    assert caught[0].category is KeptStillWarning
    assert int(messages[0].split(": ")[1].split()[0]) > 0
    assert caught[0].filename == __file__  # it points at the caller's line
    assert np.all(np.isfinite(out))
    np.testing.assert_allclose(out, np.broadcast_to(far0, out.shape), atol=1e-9)
    t = box_pushes[0].first_contact + 2
    with pytest.warns(KeptStillWarning, match="1 predicted step.* predict_step") as step_warning:
        model.predict_step(far0, far_finger[t], far_finger[t + 1])
    assert step_warning[0].filename == __file__

    # per rollout: the far push's count is the first warning's, the near one's smaller;
    # every call warns with its own count (the model keeps no record of having warned)
    counted = int(messages[0].split(": ")[1].split()[0])
    with pytest.warns(KeptStillWarning) as again:
        _, info = model.predict_rollout(
            np.stack([far0, pose0[0]]),
            np.stack([far_finger, finger[0]]),
            random_state=0,
            return_info=True,
        )
    assert info.unsupported_steps[0] == counted
    assert info.unsupported_steps[1] < counted
    total = int(info.unsupported_steps.sum())
    assert [str(w.message).split(": ")[1].split()[0] for w in again] == [str(total)]
    # the default filter shows a text once per calling line: a loop warns once
    with warnings.catch_warnings(record=True) as looped:
        warnings.simplefilter("default")
        for _ in range(3):
            model.predict_rollout(far0, far_finger, random_state=0)
    assert len(looped) == 1


def test_a_modular_predictor_warns_at_the_callers_line_in_its_parts_name(box_pushes):
    model = forward_models.ModularPredictor(
        base="KDEF-Gq", base_params={"global_frame": "world", "bandwidth_scale": 1.0}
    ).fit(box_pushes)
    pose0, finger = _query(box_pushes, 1)
    far0, far_finger = pose0[0].copy(), finger[0].copy()
    far0[:2] += 10.0  # ten metres from every training push
    far_finger[:, :2] += 10.0
    with pytest.warns(KeptStillWarning, match=r"^KDEF-Gq: \d+ predicted step") as got:
        model.predict_rollout(far0, far_finger)
    assert [w.filename for w in got] == [__file__]


def test_hold_out_scoring_inside_fit_does_not_warn(box_pushes, monkeypatch):
    """The selection inside fit rolls out hold-out pushes: kept-still steps are scored, not warned."""
    step = KDEF._step

    def every_row_still(self, *args):  # the prediction, but every row counted as kept still
        return StepResult(step(self, *args).poses, np.ones(len(args[0]), dtype=bool))

    monkeypatch.setattr(KDEF, "_step", every_row_still)
    counted = []
    predict = BaseForwardModel._predict

    def counting(self, *args, **kwargs):
        prediction = predict(self, *args, **kwargs)
        counted.append(int(prediction.unsupported_steps.sum()))
        return prediction

    monkeypatch.setattr(BaseForwardModel, "_predict", counting)
    model = forward_models.make("KDEF-Gq")
    with warnings.catch_warnings():
        warnings.simplefilter("error", KeptStillWarning)
        model.fit(box_pushes)  # bandwidth_scale="select": three candidates scored
    assert len(counted) == len(BANDWIDTH_CANDIDATES) and min(counted) > 0
    pose0, finger = _query(box_pushes, 1)
    with pytest.warns(KeptStillWarning):  # the user's own call does warn
        model.predict_rollout(pose0, finger)


def test_n_samples_shape_and_spread_grows_with_bandwidth(box_pushes):
    pose0, finger = _query(box_pushes, 1)
    spreads = []
    for theta in (0.5, 3.0):
        model = forward_models.make("KDEF-Gq", bandwidth_scale=theta).fit(box_pushes)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", KeptStillWarning)
            out = model.predict_rollout(pose0, finger, n_samples=8, random_state=0)
        assert out.shape == (1, 8, *finger.shape[1:])
        np.testing.assert_array_equal(out[0, :, 0], np.broadcast_to(pose0[0], (8, 7)))
        spreads.append(out[0, :, -1, :2].std(axis=0).sum())
    assert spreads[1] > spreads[0]


# kept still on purpose: six training pushes: some steps have no kernel
@pytest.mark.filterwarnings("ignore::forward_models.KeptStillWarning")
@pytest.mark.parametrize("name", ["KDEF-GAEv", "KDE-GAe"])
def test_save_load_identical_and_trees_rebuilt(name, box_pushes, tmp_path):
    model = forward_models.make(name).fit(box_pushes)
    model.save(tmp_path / "m.npz")
    loaded = forward_models.load(tmp_path / "m.npz")
    for key, ks in model._kernel_sets().items():
        other = loaded._kernel_sets()[key]
        assert isinstance(other, KernelSet) and other.tree.n == ks.tree.n
        np.testing.assert_array_equal(other.x, ks.x)
        np.testing.assert_array_equal(other.hy, ks.hy)
    pose0, finger = _query(box_pushes)
    np.testing.assert_array_equal(
        loaded.predict_rollout(pose0, finger, random_state=2),
        model.predict_rollout(pose0, finger, random_state=2),
    )


def test_bandwidths_follow_silverman_and_scale(box_pushes):
    from forward_models.kde.density import silverman_factor

    a = forward_models.make("KDEF-Gq", bandwidth_scale=1.0).fit(box_pushes)
    b = forward_models.make("KDEF-Gq", bandwidth_scale=2.0).fit(box_pushes)
    np.testing.assert_allclose(b.global_.hx, 4.0 * a.global_.hx)  # variances scale by θ²
    y = a.global_.y
    factor = silverman_factor(4 * 7, len(y))
    q25, q75 = np.percentile(y, [25, 75], axis=0)
    robust = np.minimum(y.std(axis=0), (q75 - q25) / 1.349)  # Silverman's min(σ, IQR/1.349)
    expected = np.maximum(robust, [1e-4] * 3 + [5e-4] * 4) * factor
    np.testing.assert_allclose(a.global_.hy[0], expected**2)


def test_select_bandwidth_scale_picks_the_best_holdout_score(box_pushes):
    train, holdout = box_pushes.split(4)
    result = select_bandwidth_scale(
        train, PushDataset(holdout.episodes[:1]), (0.5, 1.0, 2.0), model="KDEF-Gq"
    )
    assert set(result.scores) == {0.5, 1.0, 2.0}
    assert result.scores[result.best] == min(result.scores.values())
    assert result.model.bandwidth_scale == result.best and result.model.is_fitted


def test_params_round_trip_and_predict_before_fit():
    model = KDEF(info="GAE", rotation="vmf", n_kernels=7)
    assert model.get_params()["n_kernels"] == 7
    with pytest.raises(forward_models.NotFittedError):
        model.predict_rollout(
            np.array([0, 0, 0, 0, 0, 0, 1.0]), np.tile([0, 0, 0, 0, 0, 0, 1.0], (3, 1))
        )


def test_parameterisations_shared_instances():
    assert get_parameterisation("e") is EULER and get_parameterisation("q") is QUAT
    assert get_parameterisation("vmf") is VMF


# ------------------------------------------------------------------------ paper-scale figures
def _score(model, test):
    from forward_models.metrics import normalised_error

    pose0 = np.stack([e.object_poses[0] for e in test])
    finger = np.stack([e.finger_poses for e in test])
    truth = np.stack([e.object_poses_true for e in test])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", KeptStillWarning)
        pred = model.predict_rollout(pose0, finger, obj=test.obj, random_state=0)
    return normalised_error(truth, pred, obj=test.obj, finger_poses=finger)


@pytest.fixture(scope="module")
def p1_scores(tmp_path_factory):
    """P1: 400 training and 50 test pushes of the realistic box (paper: 0.057 on the real box)."""
    from push_envs.data import collect

    path = tmp_path_factory.mktemp("p1") / "box.h5"
    data = collect(
        "PushBox-v0", 450, 101, workers=2, progress=False, path=path, reality="realistic"
    )
    train, test = data.split(400)
    names = ("KDEF-GAq", "Stationary")
    return {n: _score(forward_models.make(n).fit(train), test).norm for n in names}


@pytest.mark.slow
def test_p1_box_realistic_kdef_ga_halves_stationary_error(p1_scores):
    assert p1_scores["KDEF-GAq"] < p1_scores["Stationary"] / 2, p1_scores  # measured 0.232


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="a target of 0.10 is below what the world's own physics scores from a predictor's "
    "information on such sets (evaluation.oracle: 0.095-0.163 over three seeds)",
)
def test_p1_box_realistic_kdef_ga_reaches_0_10(p1_scores):
    assert p1_scores["KDEF-GAq"] <= 0.10, p1_scores


@pytest.mark.slow
def test_p2_lflap_action_transfer_ordering(tmp_path_factory):
    """P2: 300 pushes from the base side for training, 50 from the other side for testing.

    The paper's direction (§6, Fig. 6): in training the flap "could rotate on its corner"
    (``push_side="back"``: from +x, over its base, onto the inner face of the upright flap); the test
    pushes the outer face, where the base on the table constrains the motion.
    """
    from push_envs.data import collect

    root = tmp_path_factory.mktemp("p2")
    train = collect(
        "PushLFlap-v0", 300, 202, workers=2, progress=False, path=root / "b.h5", push_side="back"
    )
    test = collect(
        "PushLFlap-v0", 50, 303, workers=2, progress=False, path=root / "f.h5", push_side="front"
    )
    scores = {
        n: _score(forward_models.make(n).fit(train), test)
        for n in ("KDEF-Gq", "KDEF-GAq", "KDEF-GAEq")
    }
    norms = {n: r.norm for n, r in scores.items()}
    assert all(np.isfinite(v) for v in norms.values())
    # the paper's H2 finding (measured 0.689 < 0.716 < 1.002)
    assert norms["KDEF-GAEq"] < norms["KDEF-GAq"] < norms["KDEF-Gq"], norms
    assert scores["KDEF-GAEq"].penetration_fraction <= 0.05, scores["KDEF-GAEq"]
    # without the environment experts the flap goes into the table (paper Fig. 15)
    assert scores["KDEF-GAq"].table_penetration_fraction > 0.05, scores["KDEF-GAq"]


# kept still on purpose: six training pushes: some steps have no kernel
@pytest.mark.filterwarnings("ignore::forward_models.KeptStillWarning")
@pytest.mark.parametrize("name", ["KDEF-GAq", "KDE-Gq"])
def test_the_same_push_anywhere_on_the_table_is_predicted_the_same(name, box_pushes):
    """Heading-frame input: a moved push is predicted moved.

    A push turned and shifted on the table is predicted turned and shifted, the motion in
    the object's frame unchanged.
    """
    model = forward_models.make(name, global_frame="heading").fit(box_pushes[:5])
    ep = box_pushes[5]
    move = np.r_[0.4, -0.3, 0.0, Rotation.from_euler("z", 123, degrees=True).as_quat()]
    finger = compose(move, ep.finger_poses)
    finger[:, 3:] = ep.finger_poses[:, 3:]  # fingers are recorded world-aligned
    here = model.predict_rollout(ep.object_poses[0], ep.finger_poses)
    there = model.predict_rollout(compose(move, ep.object_poses[0]), finger)
    np.testing.assert_allclose(there[:, :3], compose(move, here)[:, :3], rtol=0, atol=1e-9)
    np.testing.assert_allclose(
        np.abs(np.sum(there[:, 3:] * compose(move, here)[:, 3:], axis=1)), 1.0, atol=1e-9
    )


def test_threads_predicting_with_one_model_get_their_own_counts(box_pushes):
    """Nothing of a call is parked on the model, so concurrent calls cannot mix."""
    from concurrent.futures import ThreadPoolExecutor

    model = forward_models.make("KDEF-Gq", global_frame="world", bandwidth_scale=1.0)
    model.fit(box_pushes)
    pose0, finger = _query(box_pushes, 2)
    far0, far_finger = pose0.copy(), finger.copy()
    far0[:, :2] += 10.0  # ten metres from every training push: every step kept still
    far_finger[..., :2] += 10.0
    queries = [(pose0, finger), (far0, far_finger)] * 3

    def predict(query):
        return model.predict_rollout(*query, random_state=0, return_info=True)

    with warnings.catch_warnings():  # set once, here: the filters are process-wide
        warnings.simplefilter("ignore", KeptStillWarning)
        alone = [predict(q) for q in queries[:2]]
        with ThreadPoolExecutor(2) as pool:
            together = list(pool.map(predict, queries))
    for i, (poses, info) in enumerate(together):
        np.testing.assert_array_equal(poses, alone[i % 2][0])
        np.testing.assert_array_equal(info.unsupported_steps, alone[i % 2][1].unsupported_steps)
    assert alone[1][1].unsupported_steps.min() > alone[0][1].unsupported_steps.max()
