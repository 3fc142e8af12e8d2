"""The MiFRENN on its own: memberships, firing, fitting, the learning-rate bound, the box, persistence."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hs

from softtip_pin import ParameterError
from softtip_pin.control.mifrenn import MiFRENN


def _net(**kw):
    return MiFRENN([np.linspace(-1, 1, 5), np.linspace(-2, 2, 4)], **kw)


@settings(max_examples=100, deadline=None)
@given(x=hs.floats(-5, 5), y=hs.floats(-5, 5))
def test_normalised_firing_sums_to_one(x, y):
    phi = _net().firing([x, y])
    assert phi.shape == (20,) and np.all(phi >= 0) and phi.sum() == pytest.approx(1.0, abs=1e-12)


def test_memberships_gaussian_inside_sigmoid_at_ends():
    net = MiFRENN([np.linspace(-1, 1, 5)])
    mu = net.memberships([0.0])[0]
    assert mu[2] == 1.0  # at a centre, its own set is fully true
    sigma = net.widths[0]
    assert mu[3] == pytest.approx(np.exp(-0.5 * (0.5 / sigma) ** 2), rel=1e-12)  # Gaussian inside
    # the end sets saturate at one beyond their centres ("negative/positive big")
    assert net.memberships([-7.0])[0][0] == 1.0 and net.memberships([7.0])[0][-1] == 1.0
    assert net.memberships([-1.0])[0][0] == 1.0
    # and fall off monotonically inwards
    m = [net.memberships([x])[0][0] for x in np.linspace(-1, 1, 21)]
    assert np.all(np.diff(m) <= 1e-15)


def test_unnormalised_firing_is_product_of_memberships():
    net = _net(normalize=False)
    mus = net.memberships([0.3, -0.7])
    phi = net.firing([0.3, -0.7])
    k = np.ravel_multi_index((2, 1), net.sizes)
    assert phi[k] == pytest.approx(mus[0][2] * mus[1][1])


def test_fits_smooth_1d_function():
    net = MiFRENN([np.linspace(-np.pi, np.pi, 13)], beta_bounds=(-5, 5))
    X = np.linspace(-np.pi, np.pi, 400)[:, None]
    rms = net.fit(X, np.sin(X[:, 0]))
    Xt = np.random.default_rng(0).uniform(-np.pi, np.pi, (200, 1))
    err = np.abs(np.array([net(x)[0] for x in Xt]) - np.sin(Xt[:, 0])).max()
    assert rms < 2e-3 and err < 1e-2  # stated accuracy (docs/mifrenn.md): RMS 1.5e-3, max 6.4e-3


def test_fits_smooth_2d_function():
    net = MiFRENN([np.linspace(-1, 1, 9), np.linspace(-1, 1, 9)], beta_bounds=(-5, 5))
    rng = np.random.default_rng(1)
    X = rng.uniform(-1, 1, (1500, 2))

    def f(x):
        return np.sin(2 * x[..., 0]) * np.cos(1.5 * x[..., 1]) + 0.3 * x[..., 1]

    net.fit(X, f(X))
    Xt = rng.uniform(-0.9, 0.9, (300, 2))
    err = np.abs(np.array([net(x)[0] for x in Xt]) - f(Xt)).max()
    assert err < 3e-2


def test_knowledge_from_function_and_rules():
    net = MiFRENN([np.linspace(-1, 1, 3)], labels=[["N", "Z", "P"]])
    net.init_from_function(lambda c: [2 * c[0]])
    np.testing.assert_allclose(net.beta, [[-2, 0, 2]])
    net.init_from_rules({("N",): -1.0, ("P",): 1.0})
    np.testing.assert_allclose(net.beta, [[-1, 0, 1]])
    for x in (-1.0, -0.3, 0.4, 1.0):  # y = sum beta_k mu_k / sum mu_k, from the memberships
        mu = net.memberships([x])[0]
        assert net([x])[0] == pytest.approx((mu @ [-1.0, 0.0, 1.0]) / mu.sum(), rel=1e-12)
    with pytest.raises(ParameterError, match="labels"):
        net.init_from_rules({("X",): 1.0})


def test_one_update_inside_bound_lowers_error_and_the_bound_is_exact():
    rng = np.random.default_rng(2)
    for _ in range(50):
        net = _net(rate_safety=0.999999)
        net.beta = rng.uniform(-1, 1, net.beta.shape)
        x = rng.uniform(-2, 2, 2)
        target = rng.uniform(-1, 1)
        bound = net.rate_bound(x)
        e0 = target - net(x)[0]
        trial = net.copy()
        trial.update(x, e0, 0.5 * bound)
        assert abs(target - trial(x)[0]) < abs(e0)
        # exactly at the bound the error flips sign with the same size: no decrease
        at = net.copy()
        at.rate_safety = 0.9999999999
        at.update(x, e0, 10 * bound)  # clipped to just under the bound
        assert abs(target - at(x)[0]) == pytest.approx(abs(e0), rel=1e-6)
        # above the bound the error grows: lift the safety factor past 1 so update() uses 1.5x the bound
        over = net.copy()
        over.rate_safety = 1.5
        used = over.update(x, e0, 1.5 * bound)
        assert used == pytest.approx(1.5 * bound)
        assert abs(target - over(x)[0]) > abs(e0)


def test_update_clips_rate_to_safety_times_bound():
    net = _net(rate_safety=0.5)
    x = [0.1, 0.2]
    used = net.update(x, 1.0, 1e9)
    assert used == pytest.approx(0.5 * net.rate_bound(x))


def test_descent_bound_is_exact_for_a_linear_residual():
    # eps(y) = s . y - c is linear in the outputs, so one step multiplies it by (1 - eta |s|^2 |phi|^2)
    rng = np.random.default_rng(5)
    for _ in range(30):
        net = MiFRENN([np.linspace(-1, 1, 5), np.linspace(-2, 2, 4)], n_outputs=2, rate_safety=0.999999,
                      beta_bounds=(-100, 100))
        net.beta = rng.uniform(-1, 1, net.beta.shape)
        x, s, c = rng.uniform(-2, 2, 2), rng.uniform(-1, 1, 2), rng.uniform(-1, 1)
        eps = float(s @ net(x)) - c
        bound = net.descent_bound(x, s)
        phi = net.firing(x)
        assert bound == pytest.approx(2.0 / ((s @ s) * (phi @ phi)))
        quarter, half = net.copy(), net.copy()
        quarter.descend(x, eps, s, 0.25 * bound)
        assert float(s @ quarter(x)) - c == pytest.approx(0.5 * eps, rel=1e-9, abs=1e-12)
        half.descend(x, eps, s, 0.5 * bound)  # half the bound: the residual's one-step solution
        assert abs(float(s @ half(x)) - c) < 1e-9 * max(1.0, abs(eps))
        over = net.copy()
        over.descend(x, eps, s, 1.5 * bound, clip=False)
        assert abs(float(s @ over(x)) - c) > abs(eps)
        clipped = net.copy()
        assert clipped.descend(x, eps, s, 1.5 * bound) == pytest.approx(0.999999 * bound)


@settings(max_examples=60, deadline=None)
@given(errs=hs.lists(hs.floats(-1e6, 1e6), min_size=1, max_size=30))
def test_beta_never_leaves_box(errs):
    net = _net(beta_bounds=(-0.7, 0.3))
    rng = np.random.default_rng(3)
    for e in errs:
        net.update(rng.uniform(-2, 2, 2), e, 10.0)
        assert net.beta.min() >= -0.7 and net.beta.max() <= 0.3


def test_save_load_round_trip(tmp_path):
    net = _net()
    net.beta = np.random.default_rng(4).uniform(-1, 1, net.beta.shape)
    back = MiFRENN.load(net.save(tmp_path / "net.npz"))
    np.testing.assert_array_equal(back.beta, net.beta)
    assert back([0.3, -0.4])[0] == net([0.3, -0.4])[0]


def test_bad_construction():
    with pytest.raises(ParameterError, match="increasing"):
        MiFRENN([[0.0, 0.0, 1.0]])
    with pytest.raises(ParameterError, match="widths"):
        MiFRENN([[0.0, 1.0]], widths=[-1.0])
    with pytest.raises(ParameterError, match="rate"):
        _net().update([0, 0], 1.0, -1.0)


def _tied(rng, ignores):
    """A two-output network whose output 0 ignores ``ignores``, its consequents tied along them."""
    net = MiFRENN([np.linspace(-1, 1, 5), np.linspace(-2, 2, 4)], n_outputs=2, rate_safety=0.999999,
                  beta_bounds=(-100, 100), ignores=[ignores, []])
    b0 = rng.uniform(-1, 1, (5, 4))
    if 1 in ignores:
        b0[:] = b0[:, :1]
    if 0 in ignores:
        b0[:] = b0[:1, :]
    net.beta = np.stack([b0.reshape(-1), rng.uniform(-1, 1, 20)])
    return net


@pytest.mark.parametrize("ignores", [[1], [0], [0, 1]])
def test_an_output_that_ignores_inputs_stays_independent_and_its_bound_is_exact(ignores):
    # with normalised firing a consequent row tied along input i makes the output independent of it;
    # eps = s . y - c is linear in beta, so one step multiplies it by 1 - eta sum_j s_j^2 (g_j . phi), g_0
    # the firing summed over the ignored inputs' sets: derived here from the memberships, not the network
    rng = np.random.default_rng(11)
    for _ in range(20):
        net = _tied(rng, ignores)
        x, s, c = rng.uniform(-2, 2, 2), rng.uniform(-1, 1, 2), rng.uniform(-1, 1)
        mu = [m / m.sum() for m in net.memberships(x)]
        kept = [mu[i] if i not in ignores else np.array([1.0]) for i in range(2)]
        q0 = float(np.sum(np.outer(*kept) ** 2))
        phi = net.firing(x)
        bound = net.descent_bound(x, s)
        assert bound == pytest.approx(2.0 / (s[0] ** 2 * q0 + s[1] ** 2 * float(phi @ phi)), rel=1e-12)
        eps = float(s @ net(x)) - c
        half = net.copy()
        half.descend(x, eps, s, 0.5 * bound)  # half the bound removes the linear residual
        assert abs(float(s @ half(x)) - c) < 1e-9 * max(1.0, abs(eps))
        # output 0 still ignores the inputs: moving them changes nothing (to rounding)
        for xi in rng.uniform(-3, 3, (5, 2)):
            moved = x.copy()
            for i in ignores:
                moved[i] = xi[i]
            assert half(moved)[0] == pytest.approx(half(x)[0], rel=1e-12, abs=1e-12)
        rate = net.normalized_rate(x, s, 0.25)  # the NLMS step: a quarter of the residual removed
        quarter = net.copy()
        quarter.descend(x, eps, s, rate)
        assert float(s @ quarter(x)) - c == pytest.approx(0.75 * eps, rel=1e-9, abs=1e-12)


def test_ignores_round_trip_and_refusals(tmp_path):
    net = _tied(np.random.default_rng(2), [1])
    back = MiFRENN.load(net.save(tmp_path / "tied.npz"))
    assert back.ignores == ((1,), ())
    np.testing.assert_array_equal(back.groups, net.groups)
    with pytest.raises(ParameterError, match="ignores"):
        MiFRENN([np.linspace(-1, 1, 3)], n_outputs=2, ignores=[[3], []])
    with pytest.raises(ParameterError, match="normalised"):
        MiFRENN([np.linspace(-1, 1, 3), np.linspace(-1, 1, 3)], normalize=False, ignores=[[1]])
