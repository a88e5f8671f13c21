"""The cart-pole equations pinned: hand-computed steps, gymnasium's constants and its HALF-length convention at
every length, and the structure that makes the pole length nearly irrelevant to a controller (docs/cartpole_length.md).

Reference equations (Barto, Sutton & Anderson 1983 without friction, Florian 2007; gymnasium's ``CartPoleEnv``),
with ``h = l / 2`` the half length, ``M`` the cart mass, ``m`` the pole mass, ``F = 10 * clip(a, -1, 1)``::

    temp   = (F + m h theta_dot^2 sin(theta)) / (M + m)
    th_acc = (g sin(theta) - cos(theta) temp) / (h (4/3 - m cos(theta)^2 / (M + m)))
    x_acc  = temp - m h th_acc cos(theta) / (M + m)

then one explicit-Euler step of ``dt = 0.02`` s (positions with the old velocities).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from gymnasium.envs.classic_control.cartpole import CartPoleEnv

from sb3_uduc.envs.cartpole import (
    CART_MASS,
    DT,
    FORCE_MAG,
    GRAVITY,
    NOMINAL_POLE_LENGTH,
    NOMINAL_POLE_MASS,
    THETA_THRESHOLD,
    X_THRESHOLD,
    cartpole_step,
)

#: ``(state, action, pole_mass, FULL pole_length, next state)``; the next states were computed by hand from the
#: Lagrangian of a uniform rod on a cart (the 2 x 2 mass-matrix system below), in 40-digit arithmetic (mpmath).
HAND_CASES = [
    (
        (0.1, -0.2, 0.05, 0.3), 0.5, 0.1, 1.0,
        (0.096, -0.10316821299732541, 0.056, 0.16962771704043266),
    ),
    (
        (-1.0, 0.5, -0.15, 1.2), -1.0, 0.1, 0.3,
        (-0.99, 0.30724912307708618, -0.126, 2.0064830919168073),
    ),
    (
        (0.4, 1.5, 0.2, -2.0), 0.25, 0.1, 3.0,
        (0.43, 1.5481748286952673, 0.16, -2.0041376753308133),
    ),
    (  # action 2 is clipped to 1 (10 N); a heavy pole
        (0.0, 0.0, 0.1, 0.0), 2.0, 5.0, 1.0,
        (0.0, 0.055517355784044436, 0.1, -0.053508975881351986),
    ),
]  # fmt: skip


@pytest.mark.parametrize(("state", "action", "mass", "length", "expected"), HAND_CASES)
def test_step_equals_hand_computed_values(state, action, mass, length, expected) -> None:
    ours = cartpole_step(np.array(state), np.array([action]), mass, length)
    np.testing.assert_allclose(ours, expected, rtol=0, atol=1e-9)
    ours_t = cartpole_step(
        torch.tensor(state, dtype=torch.float64), torch.tensor([action], dtype=torch.float64), mass, length
    )
    np.testing.assert_allclose(ours_t.numpy(), expected, rtol=0, atol=1e-9)


def _lagrangian_step(s: np.ndarray, a: float, m: float, length: float) -> np.ndarray:
    """An independent derivation: solve ``[[M+m, m h c], [m h c, 4/3 m h^2]] [x_acc, th_acc] = [F + m h w^2 s, m g h s]``."""
    x, x_dot, theta, theta_dot = s
    h, c, sn = length / 2, math.cos(theta), math.sin(theta)
    force = FORCE_MAG * min(1.0, max(-1.0, a))
    lhs = np.array([[CART_MASS + m, m * h * c], [m * h * c, 4.0 / 3.0 * m * h * h]])
    rhs = np.array([force + m * h * theta_dot**2 * sn, m * GRAVITY * h * sn])
    x_acc, th_acc = np.linalg.solve(lhs, rhs)
    return np.array([x + DT * x_dot, x_dot + DT * x_acc, theta + DT * theta_dot, theta_dot + DT * th_acc])


def test_step_equals_the_lagrangian_of_a_rod_on_a_cart_at_random_parameters() -> None:
    rng = np.random.default_rng(0)
    for _ in range(200):
        s = rng.uniform([-2.4, -2, -0.3, -3], [2.4, 2, 0.3, 3])
        a, m, length = (
            rng.uniform(-1.5, 1.5),
            math.exp(rng.uniform(-3, 2.3)),
            math.exp(rng.uniform(-1.2, 1.1)),
        )
        ours = cartpole_step(s, np.array([a]), m, length)
        np.testing.assert_allclose(ours, _lagrangian_step(s, a, m, length), rtol=0, atol=1e-9)


def test_constants_are_gymnasiums() -> None:
    gym_env = CartPoleEnv()
    assert (
        gym_env.gravity,
        gym_env.masscart,
        gym_env.force_mag,
        gym_env.tau,
    ) == (GRAVITY, CART_MASS, FORCE_MAG, DT)
    assert gym_env.kinematics_integrator == "euler"
    assert gym_env.masspole == NOMINAL_POLE_MASS
    assert gym_env.length == NOMINAL_POLE_LENGTH / 2  # gymnasium's length is the HALF length
    assert (gym_env.x_threshold, gym_env.theta_threshold_radians) == (X_THRESHOLD, THETA_THRESHOLD)


@pytest.mark.parametrize("length", [0.3, 0.7, 3.0])
@pytest.mark.parametrize("mass", [0.1, 2.0])
def test_any_length_equals_gymnasium_with_half_of_it(length: float, mass: float) -> None:
    """Our full length l is gymnasium's ``length = l / 2`` at every length, not only the nominal one."""
    rng = np.random.default_rng(1)
    gym_env = CartPoleEnv()
    gym_env.masspole, gym_env.total_mass = mass, CART_MASS + mass
    gym_env.length, gym_env.polemass_length = length / 2, mass * length / 2
    for _ in range(20):
        s = rng.uniform([-2, -1, -0.2, -1], [2, 1, 0.2, 1])
        gym_env.state = s.copy()
        gym_env.steps_beyond_terminated = None
        gym_env.step(1)
        np.testing.assert_allclose(cartpole_step(s, np.array([1.0]), mass, length), gym_env.state, atol=1e-12)
        # reading l as gymnasium's (half) length would be a different system
        assert np.max(np.abs(cartpole_step(s, np.array([1.0]), mass, 2 * length) - gym_env.state)) > 1e-4


def test_continuous_action_is_a_force_of_ten_newtons_per_unit() -> None:
    s = np.array([0.1, -0.3, 0.05, 0.2])
    gym_env = CartPoleEnv()
    gym_env.force_mag = 3.7
    gym_env.state = s.copy()
    gym_env.step(0)  # -3.7 N
    np.testing.assert_allclose(cartpole_step(s, np.array([-0.37]), 0.1, 1.0), gym_env.state, atol=1e-12)
    np.testing.assert_array_equal(
        cartpole_step(s, np.array([5.0]), 0.1, 1.0), cartpole_step(s, np.array([1.0]), 0.1, 1.0)
    )


def _accelerations(s: np.ndarray, a: np.ndarray, m: float, length: float) -> tuple[np.ndarray, np.ndarray]:
    nxt = cartpole_step(s, a, m, length)
    return (nxt[..., 1] - s[..., 1]) / DT, (nxt[..., 3] - s[..., 3]) / DT


def test_the_pole_length_only_rescales_time_while_the_pole_mass_changes_the_force_needed() -> None:
    """Why a nominal-length model controls every length (docs/cartpole_length.md).

    At ``theta_dot = 0`` the length enters only as ``th_acc = N(theta, F, m) / h``: the cart's acceleration and
    the sign of the pole's are the same for every l, and the force that holds the pole still,
    ``F = (M + m) g tan(theta)``, does not depend on l. The pole mass changes that force.
    """
    rng = np.random.default_rng(2)
    s = np.column_stack(
        [rng.uniform(-2, 2, 500), rng.uniform(-1, 1, 500), rng.uniform(-0.2, 0.2, 500), np.zeros(500)]
    )
    a = rng.uniform(-1, 1, (500, 1))
    x_acc_1, th_acc_1 = _accelerations(s, a, NOMINAL_POLE_MASS, 1.0)
    for length in (0.3, 3.0):
        x_acc, th_acc = _accelerations(s, a, NOMINAL_POLE_MASS, length)
        np.testing.assert_allclose(th_acc * length, th_acc_1 * 1.0, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(x_acc, x_acc_1, rtol=1e-9, atol=1e-9)
    theta = np.linspace(-0.09, 0.09, 9)  # |hold| <= 10 N (the force limit) even for the 10 kg pole
    still = np.column_stack([np.zeros(9), np.zeros(9), theta, np.zeros(9)])
    for mass in (0.1, 10.0):
        hold = (CART_MASS + mass) * GRAVITY * np.tan(theta)
        for length in (0.3, 1.0, 3.0):
            _, th_acc = _accelerations(still, (hold / FORCE_MAG)[:, None], mass, length)
            np.testing.assert_allclose(th_acc, 0.0, atol=1e-9)
    # the nominal model's holding force does not hold a 10 kg pole: it falls away (th_acc ~ 40 theta)
    nominal_hold = (CART_MASS + NOMINAL_POLE_MASS) * GRAVITY * np.tan(theta) / FORCE_MAG
    _, th_acc_heavy = _accelerations(still, nominal_hold[:, None], 10.0, 1.0)
    tilted = theta != 0
    assert np.all(th_acc_heavy[tilted] / theta[tilted] > 10.0)
