"""The paper's cart-pole balance task (Section 4.3): classic cart-pole with a continuous force.

The equations are those of gymnasium's ``CartPole`` (Barto, Sutton & Anderson 1983, explicit Euler,
``dt = 0.02``, cart mass 1.0, gravity 9.8), with three changes that the paper asks for:

* the action is a **continuous** force: ``action in [-1, 1]`` times ``force_mag = 10`` N (the actuator limit:
  values outside [-1, 1] are clipped, as dm_control clamps ``ctrl`` to ``ctrlrange``);
* a **fixed Gaussian process noise** is added to the next state: i.i.d. ``N(0, noise_std**2)`` on each of the
  four state components (default ``noise_std = 0.01``: 1 cm, 0.01 m/s, 0.01 rad (0.57 deg), 0.01 rad/s);
* the reward is **1 when the next state is upright** (``|x| <= 2.4`` and ``|theta| <= 12 deg``, gymnasium's
  limits) **and 0 otherwise**; episodes last at most ``MAX_EPISODE_STEPS = 100`` steps, so the maximum
  episode reward is 100.

Lengths: ``pole_length`` is the **full** pole length ``l`` (the paper's l, nominal 1.0). gymnasium's
``length = 0.5`` is the *half* length, so the nominal task (m = 0.1, l = 1.0) has exactly gymnasium's
default physics. Inside the equations ``half = pole_length / 2`` is used wherever gymnasium uses ``length``.
At ``theta_dot = 0`` the length only rescales the pole's angular acceleration (``1 / half``); the force that
holds the pole, ``(cart_mass + m) g tan(theta)``, does not depend on it. That is why a controller with the
nominal length balances every length in [0.3, 3] (docs/cartpole_length.md; tests/test_cartpole_dynamics.py).

Termination (a choice; the paper only says "reward is 1 for an upright state otherwise 0"): by default the
episode *terminates* when the state leaves the upright limits (the step that leaves them earns 0), so the
episode reward is the number of steps spent upright. ``terminate_on_fall=False`` instead continues the episode
to 100 steps with reward 0 while outside the limits (the pole may be swung back).

The single step function :func:`cartpole_step` is written with plain arithmetic plus ``sin``/``cos`` chosen by
the input type, so the very same code runs the gymnasium env (numpy, float64) and the torch physics-parameter
ensemble (batched, differentiable in ``pole_mass``/``pole_length``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, SupportsFloat, TypeVar

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from sb3_uduc.envs.specs.errors import require_real
from sb3_uduc.envs.specs.tasks import TASKS

__all__ = [
    "CART_MASS",
    "DT",
    "FORCE_MAG",
    "GRAVITY",
    "MAX_EPISODE_STEPS",
    "NOISE_STD",
    "NOMINAL_POLE_LENGTH",
    "NOMINAL_POLE_MASS",
    "THETA_THRESHOLD",
    "X_THRESHOLD",
    "CartpoleBalanceEnv",
    "cartpole_accelerations",
    "cartpole_reward",
    "cartpole_step",
    "cartpole_terminated",
    "validate_cartpole_params",
]

#: Training (nominal) parameters of the paper: pole mass (kg) and FULL pole length (m).
NOMINAL_POLE_MASS = 0.1
NOMINAL_POLE_LENGTH = 1.0
CART_MASS = 1.0
GRAVITY = 9.8
FORCE_MAG = 10.0
DT = 0.02
#: Default std of the fixed Gaussian process noise added to each next-state component.
NOISE_STD = 0.01
#: Upright limits (gymnasium's): cart position and pole angle (12 degrees).
X_THRESHOLD = 2.4
THETA_THRESHOLD = 12 * 2 * math.pi / 360
MAX_EPISODE_STEPS = 100

ArrayT = TypeVar("ArrayT", np.ndarray, torch.Tensor)


def validate_cartpole_params(pole_mass: Any, pole_length: Any) -> None:
    """Raise one clear :class:`ValueError` when a pole mass or length is not a finite positive number.

    :param pole_mass: pole mass (scalar or array), must be > 0
    :param pole_length: full pole length (scalar or array), must be > 0
    """
    for name, value in (("pole_mass", pole_mass), ("pole_length", pole_length)):
        arr = (
            value.detach().cpu().numpy()
            if isinstance(value, torch.Tensor)
            else np.asarray(value, dtype=float)
        )
        if not np.all(np.isfinite(arr)) or not np.all(arr > 0):
            raise ValueError(
                f"{name} must be a finite number > 0 (non-physical value {value!r}); "
                "the paper's test ranges are pole_mass in [0.05, 10] and pole_length in [0.3, 3]"
            )


def cartpole_accelerations(
    sintheta: ArrayT,
    costheta: ArrayT,
    theta_dot: ArrayT,
    force: ArrayT,
    pole_mass: ArrayT | float,
    half_length: ArrayT | float,
    total_mass: ArrayT | float,
    polemass_length: ArrayT | float,
    gravity: float = GRAVITY,
) -> tuple[ArrayT, ArrayT]:
    """The cart's and the pole's accelerations (gymnasium's CartPole equations), shared by every rollout.

    :param sintheta: ``sin(theta)``
    :param costheta: ``cos(theta)``
    :param theta_dot: pole angular velocity
    :param force: force on the cart (N)
    :param pole_mass: pole mass m
    :param half_length: half the full pole length
    :param total_mass: cart mass + m
    :param polemass_length: ``m * half_length``
    :param gravity: gravitational acceleration (m/s^2)
    :return: ``(x_acc, theta_acc)``
    """
    temp = (force + polemass_length * theta_dot * theta_dot * sintheta) / total_mass
    thetaacc = (gravity * sintheta - costheta * temp) / (
        half_length * (4.0 / 3.0 - pole_mass * costheta * costheta / total_mass)
    )
    xacc = temp - polemass_length * thetaacc * costheta / total_mass
    return xacc, thetaacc  # type: ignore[return-value]


def cartpole_step(
    state: ArrayT,
    action: ArrayT,
    pole_mass: ArrayT | float,
    pole_length: ArrayT | float,
    noise: ArrayT | None = None,
    *,
    cart_mass: float = CART_MASS,
    gravity: float = GRAVITY,
    force_mag: float = FORCE_MAG,
    dt: float = DT,
) -> ArrayT:
    """One explicit-Euler step of the cart-pole (gymnasium's equations, continuous force).

    Works on numpy arrays and torch tensors alike and broadcasts over leading dimensions, including
    per-member parameters (e.g. ``state[P, B, 4]`` with ``pole_mass[B]`` broadcast as ``[1, B]``: the
    parameters must broadcast against ``state[..., 0]``). Differentiable in the parameters for torch.

    :param state: ``[..., 4]`` states ``[x, x_dot, theta, theta_dot]``
    :param action: ``[..., 1]`` actions in [-1, 1] (clipped to it: the actuator limit), times ``force_mag``
    :param pole_mass: pole mass m (> 0), broadcastable against ``state[..., 0]``
    :param pole_length: FULL pole length l (> 0; gymnasium's ``length`` is ``l / 2``), same broadcasting
    :param noise: optional ``[..., 4]`` additive process noise (already scaled by its std), e.g.
        ``noise_std * rng.standard_normal(4)``; ``None`` gives the deterministic (mean) next state
    :param cart_mass: cart mass (kg)
    :param gravity: gravitational acceleration (m/s^2)
    :param force_mag: force (N) of a unit action
    :param dt: integration time step (s)
    :return: ``[..., 4]`` next states, same type (and dtype) as ``state``
    """
    if isinstance(state, torch.Tensor):
        sin, cos, stack, clip, moveaxis = torch.sin, torch.cos, torch.stack, torch.clamp, torch.movedim
        broadcast = torch.broadcast_tensors
    else:
        sin, cos, stack, clip, moveaxis = np.sin, np.cos, np.stack, np.clip, np.moveaxis  # type: ignore[assignment]
        broadcast = np.broadcast_arrays  # type: ignore[assignment]
    x, x_dot, theta, theta_dot = state[..., 0], state[..., 1], state[..., 2], state[..., 3]
    force = force_mag * clip(action[..., 0], -1.0, 1.0)
    half_length = pole_length * 0.5
    total_mass = cart_mass + pole_mass
    polemass_length = pole_mass * half_length
    xacc, thetaacc = cartpole_accelerations(
        sin(theta), cos(theta), theta_dot, force, pole_mass, half_length, total_mass, polemass_length, gravity
    )
    # Stacked on a new FIRST axis and moved last: the result is [..., 4] but each component is contiguous in
    # memory, which makes the component-wise arithmetic of the next step ~2x faster on large batches.
    components = broadcast(
        x + dt * x_dot, x_dot + dt * xacc, theta + dt * theta_dot, theta_dot + dt * thetaacc
    )
    next_state = moveaxis(stack(components, 0), 0, -1)
    if noise is not None:
        next_state = next_state + noise
    return next_state  # type: ignore[return-value]


def cartpole_terminated(obs: ArrayT) -> ArrayT:
    """Whether states are outside the upright limits (``|x| > 2.4`` or ``|theta| > 12 deg``).

    :param obs: ``[..., 4]`` states (numpy or torch)
    :return: ``[...]`` boolean array of the same library
    """
    return (abs(obs[..., 0]) > X_THRESHOLD) | (abs(obs[..., 2]) > THETA_THRESHOLD)  # type: ignore[return-value]


def cartpole_reward(obs: ArrayT) -> ArrayT:
    """Reward of reaching ``obs``: 1.0 while upright (inside the limits), else 0.0.

    :param obs: ``[..., 4]`` (next) states (numpy or torch)
    :return: ``[...]`` float rewards (float32 for numpy, the state's dtype for torch)
    """
    upright = ~cartpole_terminated(obs)
    if isinstance(upright, torch.Tensor):
        return upright.to(obs.dtype if obs.is_floating_point() else torch.float32)  # type: ignore[union-attr,return-value]
    return upright.astype(np.float32)  # type: ignore[return-value]


class CartpoleBalanceEnv(gym.Env[np.ndarray, np.ndarray]):
    """Cart-pole balance with a continuous force, pole mass ``m`` and FULL pole length ``l`` (paper Sec. 4.3).

    Observation: float32 ``[x, x_dot, theta, theta_dot]`` (m, m/s, rad, rad/s; theta = 0 is upright).
    Action: ``Box(-1, 1, (1,))``, the horizontal force on the cart in units of ``force_mag`` N.
    Reward: 1 when the next state is upright (``|x| <= 2.4``, ``|theta| <= 12 deg``), else 0.
    Reset: every state component uniform in (-0.05, 0.05) (as gymnasium's CartPole).
    The 100-step limit is a :class:`gymnasium.wrappers.TimeLimit` (added by the registration, or use
    :meth:`make`); without it the env never truncates.

    :param pole_mass: pole mass m in kg (> 0; nominal 0.1, paper test range [0.05, 10])
    :param pole_length: FULL pole length l in m (> 0; nominal 1.0, test range [0.3, 3]); gymnasium's
        ``length`` attribute is the half length ``l / 2``
    :param render_mode: ``None`` or ``"rgb_array"`` (a simple numpy drawing, 400 x 600)
    :param noise_std: std of the fixed Gaussian process noise on each next-state component (>= 0)
    :param terminate_on_fall: terminate when leaving the upright limits (default) or continue with reward 0
    :param cart_mass: cart mass (kg)
    :param force_mag: force (N) of a unit action
    :param id_params: the parameters written in the env ID (full name -> value), passed by the registration
        of a perturbed ID; ``pole_mass``/``pole_length`` keywords that contradict them raise
        :class:`~sb3_uduc.envs.specs.EnvSpecError` (the same value is fine). Every number above must be a real
        number (``int``/``float``, not ``str`` or ``bool``: :class:`~sb3_uduc.envs.specs.EnvSpecTypeError`)
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        pole_mass: float = NOMINAL_POLE_MASS,
        pole_length: float = NOMINAL_POLE_LENGTH,
        render_mode: str | None = None,
        noise_std: float = NOISE_STD,
        terminate_on_fall: bool = True,
        cart_mass: float = CART_MASS,
        force_mag: float = FORCE_MAG,
        id_params: Mapping[str, float] | None = None,
    ) -> None:
        super().__init__()
        spec = TASKS["CartpoleBalance"]
        for name, value in (("noise_std", noise_std), ("cart_mass", cart_mass), ("force_mag", force_mag)):
            require_real(value, f"CartpoleBalance.{name}")
        if not isinstance(terminate_on_fall, (bool, np.bool_)):
            raise ValueError(f"terminate_on_fall must be True or False, got {terminate_on_fall!r}")
        for name, value in (("pole_mass", pole_mass), ("pole_length", pole_length)):
            require_real(value, f"CartpoleBalance.{name}", spec.params[name].valid_text())
        # warns (once) for a keyword value outside the test range; an ID's own values warned at registration
        params = spec.merge_id_params({"pole_mass": pole_mass, "pole_length": pole_length}, id_params)
        pole_mass, pole_length = params["pole_mass"], params["pole_length"]
        validate_cartpole_params(pole_mass, pole_length)
        if not (math.isfinite(noise_std) and noise_std >= 0):
            raise ValueError(f"noise_std must be a finite number >= 0, got {noise_std!r}")
        if not (math.isfinite(cart_mass) and cart_mass > 0 and math.isfinite(force_mag) and force_mag > 0):
            raise ValueError(f"cart_mass and force_mag must be > 0, got {cart_mass!r}, {force_mag!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"unsupported render_mode {render_mode!r}; valid choices: None, "
                + ", ".join(repr(m) for m in self.metadata["render_modes"])
            )
        self.pole_mass = float(pole_mass)
        self.pole_length = float(pole_length)
        self.noise_std = float(noise_std)
        self.terminate_on_fall = bool(terminate_on_fall)
        self.cart_mass = float(cart_mass)
        self.force_mag = float(force_mag)
        self.render_mode = render_mode
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        high = np.full(4, np.inf, dtype=np.float32)
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        self.state: np.ndarray | None = None

    @property
    def params(self) -> dict[str, float]:
        """The perturbable physical parameters (full names, as in the task suite)."""
        return {"pole_mass": self.pole_mass, "pole_length": self.pole_length}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Apply the force for one step of ``dt = 0.02`` s.

        :param action: ``[1]`` force in [-1, 1] (clipped to it)
        :return: ``(obs, reward, terminated, truncated, info)``; ``info["upright"]`` is the reward as a bool
        """
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        act = np.asarray(action, dtype=np.float64).reshape(1)
        noise = self.noise_std * self.np_random.standard_normal(4) if self.noise_std > 0 else None
        self.state = cartpole_step(
            self.state,
            act,
            self.pole_mass,
            self.pole_length,
            noise,
            cart_mass=self.cart_mass,
            force_mag=self.force_mag,
        )
        upright = not bool(cartpole_terminated(self.state))
        terminated = self.terminate_on_fall and not upright
        return self.state.astype(np.float32), float(upright), terminated, False, {"upright": upright}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict]:
        """Start upright: each state component uniform in (-0.05, 0.05).

        :param seed: seeds ``self.np_random`` (initial state and process noise)
        :param options: unused
        :return: ``(obs, info)``
        """
        super().reset(seed=seed)
        self.state = self.np_random.uniform(-0.05, 0.05, size=4)
        return self.state.astype(np.float32), {}

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        """Draw the cart (black box) and the pole (brown line, to scale) into a ``[400, 600, 3]`` uint8 image."""
        if self.render_mode is None:
            gym.logger.warn(
                "render() called without render_mode; create the env with render_mode='rgb_array'"
            )
            return None
        height, width = 400, 600
        img = np.full((height, width, 3), 255, dtype=np.uint8)
        state = self.state if self.state is not None else np.zeros(4)
        world_width = 2 * X_THRESHOLD * 1.25
        scale = width / world_width
        track_y = 300
        img[track_y, :] = 0
        cart_x = round(width / 2 + float(state[0]) * scale)
        x0, x1 = max(cart_x - 25, 0), min(cart_x + 25, width)
        if x0 < x1:
            img[track_y - 15 : track_y + 15, x0:x1] = 0
        pole = np.linspace(0.0, self.pole_length * scale, 400)
        px = np.round(cart_x + pole * np.sin(state[2])).astype(int)
        py = np.round(track_y - 15 - pole * np.cos(state[2])).astype(int)
        for dx in (-2, -1, 0, 1, 2):
            ok = (px + dx >= 0) & (px + dx < width) & (py >= 0) & (py < height)
            img[py[ok], px[ok] + dx] = (202, 152, 101)
        return img

    @classmethod
    def make(cls, max_episode_steps: int = MAX_EPISODE_STEPS, **kwargs: Any) -> gym.Env:
        """The env with its 100-step :class:`~gymnasium.wrappers.TimeLimit` (without the registry).

        :param max_episode_steps: episode length
        :param kwargs: constructor keyword arguments
        :return: the wrapped env
        """
        return gym.wrappers.TimeLimit(cls(**kwargs), max_episode_steps=max_episode_steps)
