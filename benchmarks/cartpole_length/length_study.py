"""Why the pole length does not matter in the cart-pole study (issue 14, point 2), in three small experiments.

Subcommands (each writes a small CSV/JSON next to this file, or into ``--out``)::

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/cartpole_length/length_study.py equations
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/cartpole_length/length_study.py model-error
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/cartpole_length/length_study.py closed-loop --name base

* ``equations``: our :func:`~sb3_uduc.envs.cartpole.cartpole_step` against gymnasium's ``CartPoleEnv.step``
  (its attributes set to the same mass and HALF length, ``force_mag`` scaled by the continuous action) at random
  states, for several lengths and masses: the largest absolute difference (``equations.json``).
* ``model-error``: how far the NOMINAL model (m = 0.1, l = 1.0) is from the true one at each length (and, for
  contrast, at each mass): one-step and 15-step open-loop errors of the mean next state in units of the process
  noise std, whether the two agree on the sign of the angular acceleration, and the force that holds the pole
  still at 0.1 rad (``model_error.csv``).
* ``closed-loop``: episodes of a controller on the true task at each length: ``zero`` (no force), ``nominal``
  (CEM-MPC with the nominal model: the study's ``single`` baseline, no learning) and ``oracle`` (CEM with the
  true length). Evaluation-setting knobs: ``--replan`` (execute the first k actions of each plan open-loop),
  ``--episode-steps``, ``--noise-std``, ``--force-mag``, ``--dt``, ``--x-limit``, ``--theta-limit-deg`` (the
  task's limits, also used by the planner's score) (``closed_loop.csv``, rows appended).

The CEM is Table 6's (horizon 15, 5 iterations, population 500, elite ratio 0.1, 20 particles), with the
study's termination-aware score and B = 9 identical members, unless ``--population``/``--particles`` say else.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from gymnasium.envs.classic_control.cartpole import CartPoleEnv

from sb3_uduc.control.cem import CEMPlanner
from sb3_uduc.envs.cartpole import (
    CART_MASS,
    DT,
    FORCE_MAG,
    GRAVITY,
    NOISE_STD,
    NOMINAL_POLE_LENGTH,
    NOMINAL_POLE_MASS,
    THETA_THRESHOLD,
    X_THRESHOLD,
    ArrayT,
    cartpole_step,
    cartpole_terminated,
)

HERE = Path(__file__).resolve().parent


def outside(obs: ArrayT, x_limit: float = X_THRESHOLD, theta_limit: float = THETA_THRESHOLD) -> ArrayT:
    """:func:`~sb3_uduc.envs.cartpole.cartpole_terminated` with configurable limits.

    :param obs: ``[..., 4]`` states (numpy or torch)
    :param x_limit: largest allowed ``|x|``
    :param theta_limit: largest allowed ``|theta|`` (rad)
    :return: ``[...]`` booleans: outside the limits
    """
    return (abs(obs[..., 0]) > x_limit) | (abs(obs[..., 2]) > theta_limit)  # type: ignore[return-value]


LENGTHS: tuple[float, ...] = (0.05, 0.1, 0.2, 0.3, 0.5, 1.0, 2.0, 3.0, 10.0, 30.0)
MASSES: tuple[float, ...] = (0.05, 0.1, 0.3, 1.0, 3.0, 5.0, 10.0)


class FixedPhysicsModel:
    """``B`` identical cart-pole members with fixed ``(m, l)`` and a configurable force/time step.

    Implements the :class:`~sb3_uduc.control.cem.EnsembleDynamics` protocol like
    :class:`~sb3_uduc.control.physics_ensemble.CartpolePhysicsEnsemble.single`, but also for a non-default
    ``force_mag``/``dt`` (which the ensemble class does not expose).

    :param pole_mass: the model's pole mass
    :param pole_length: the model's FULL pole length
    :param noise_std: std of the Gaussian next-state noise of every member
    :param force_mag: force (N) of a unit action
    :param dt: time step (s)
    :param ensemble_size: number of (identical) members
    :param x_limit: the reward's cart-position limit
    :param theta_limit: the reward's angle limit (rad)
    """

    def __init__(
        self,
        pole_mass: float,
        pole_length: float,
        noise_std: float = NOISE_STD,
        force_mag: float = FORCE_MAG,
        dt: float = DT,
        ensemble_size: int = 9,
        x_limit: float = X_THRESHOLD,
        theta_limit: float = THETA_THRESHOLD,
    ) -> None:
        self.pole_mass = float(pole_mass)
        self.pole_length = float(pole_length)
        self.noise_std = float(noise_std)
        self.force_mag = float(force_mag)
        self.dt = float(dt)
        self._size = int(ensemble_size)
        self.x_limit = float(x_limit)
        self.theta_limit = float(theta_limit)

    @property
    def ensemble_size(self) -> int:
        """Number of members."""
        return self._size

    def predict(
        self,
        obs: torch.Tensor,
        actions: torch.Tensor,
        member_idx: torch.Tensor | None = None,
        use_target: bool = False,
        deterministic: bool = False,
        generator: torch.Generator | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Sampled next states and upright rewards (all members are the same model).

        :param obs: ``[N, 4]`` states
        :param actions: ``[N, 1]`` actions
        :param member_idx: ignored (identical members)
        :param use_target: ignored (fixed parameters)
        :param deterministic: return the mean next state
        :param generator: torch generator of the noise
        :return: ``([N, 4] next states, [N] rewards)``
        """
        noise = None
        if not deterministic and self.noise_std > 0:
            noise = self.noise_std * torch.randn(obs.shape[::-1], generator=generator, dtype=obs.dtype).T
        nxt = cartpole_step(
            obs, actions, self.pole_mass, self.pole_length, noise, force_mag=self.force_mag, dt=self.dt
        )
        return nxt, (~outside(nxt, self.x_limit, self.theta_limit)).to(nxt.dtype)


# --------------------------------------------------------------------------------------------- equations
def equations(out: Path, n_states: int = 200, seed: int = 0) -> dict[str, Any]:
    """Largest difference between our step and gymnasium's at random states, per (mass, length, action).

    :param out: folder of ``equations.json``
    :param n_states: random states per case (the upright box, |x_dot|, |theta_dot| <= 2)
    :param seed: numpy seed
    :return: the JSON content
    """
    rng = np.random.default_rng(seed)
    high = np.array([X_THRESHOLD, 2.0, THETA_THRESHOLD, 2.0])
    states = rng.uniform(-high, high, size=(n_states, 4))
    rows = []
    for mass in (0.1, 1.0, 10.0):
        for length in (0.3, 1.0, 3.0):
            for action in (-1.0, -0.37, 0.0, 0.5, 1.0):
                gym_env = CartPoleEnv()
                gym_env.masspole = mass
                gym_env.total_mass = gym_env.masscart + mass
                gym_env.length = length / 2  # gymnasium's length is the HALF length
                gym_env.polemass_length = mass * length / 2
                gym_env.force_mag = abs(action) * FORCE_MAG
                worst = 0.0
                for s in states:
                    gym_env.state = s.copy()
                    gym_env.steps_beyond_terminated = None
                    gym_env.step(1 if action >= 0 else 0)
                    ours = cartpole_step(s, np.array([action]), mass, length)
                    worst = max(worst, float(np.max(np.abs(ours - np.asarray(gym_env.state)))))
                rows.append(
                    {"pole_mass": mass, "pole_length": length, "action": action, "max_abs_diff": worst}
                )
    result = {
        "what": "max |cartpole_step - gymnasium CartPoleEnv.step| over random states (gym length = l/2, "
        "force_mag = |a| * 10)",
        "n_states": n_states,
        "overall_max_abs_diff": max(r["max_abs_diff"] for r in rows),
        "rows": rows,
    }
    (out / "equations.json").write_text(json.dumps(result, indent=1) + "\n")
    return result


# --------------------------------------------------------------------------------------------- model error
def hold_force(theta: float, pole_mass: float, pole_length: float, theta_dot: float = 0.0) -> float:
    """Force (N) for which the pole's angular acceleration is zero: ``F = M g tan(theta) - m h theta_dot^2 sin(theta)``.

    :param theta: pole angle (rad)
    :param pole_mass: pole mass m
    :param pole_length: FULL pole length (``h = l / 2``)
    :param theta_dot: angular velocity (rad/s)
    :return: the force
    """
    total = CART_MASS + pole_mass
    return total * GRAVITY * math.tan(theta) - pole_mass * pole_length / 2 * theta_dot**2 * math.sin(theta)


def model_error(out: Path, n_samples: int = 2000, horizon: int = 15, seed: int = 0) -> list[dict[str, Any]]:
    """Nominal-vs-true model differences over one step and over the planning horizon, per length and mass.

    :param out: folder of ``model_error.csv``
    :param n_samples: random ``(s, a)`` pairs (one step) and action sequences (horizon)
    :param horizon: open-loop horizon (Table 6: 15)
    :param seed: numpy seed
    :return: the rows
    """
    rng = np.random.default_rng(seed)
    box = np.array([X_THRESHOLD, 2.0, THETA_THRESHOLD, 2.0])
    s_box = rng.uniform(-box, box, size=(n_samples, 4))
    a_box = rng.uniform(-1, 1, size=(n_samples, 1))
    s0 = rng.uniform(-0.05, 0.05, size=(n_samples, 4))  # the reset distribution
    seqs = rng.uniform(-1, 1, size=(horizon, n_samples, 1))
    cases = [("pole_length", v, NOMINAL_POLE_MASS, v) for v in LENGTHS]
    cases += [("pole_mass", v, v, NOMINAL_POLE_LENGTH) for v in MASSES]
    ref1 = cartpole_step(s_box, a_box, NOMINAL_POLE_MASS, NOMINAL_POLE_LENGTH)
    rows = []
    for axis, value, mass, length in cases:
        true1 = cartpole_step(s_box, a_box, mass, length)
        d1 = np.abs(true1 - ref1) / NOISE_STD  # in noise stds
        # sign of the angular-velocity change (the direction the model says the pole is pushed)
        dthd_true, dthd_ref = true1[:, 3] - s_box[:, 3], ref1[:, 3] - s_box[:, 3]
        same_sign = float(np.mean(np.sign(dthd_true) == np.sign(dthd_ref)))
        ratio = float(np.median(dthd_true / dthd_ref))
        st, sr = s0.copy(), s0.copy()
        for t in range(horizon):
            st = cartpole_step(st, seqs[t], mass, length)
            sr = cartpole_step(sr, seqs[t], NOMINAL_POLE_MASS, NOMINAL_POLE_LENGTH)
        dh = np.abs(st - sr)
        up_t, up_r = ~cartpole_terminated(st), ~cartpole_terminated(sr)
        rows.append(
            {
                "axis": axis,
                "value": value,
                "one_step_rms_x_dot_in_sigma": float(np.sqrt(np.mean(d1[:, 1] ** 2))),
                "one_step_rms_theta_dot_in_sigma": float(np.sqrt(np.mean(d1[:, 3] ** 2))),
                "thetaacc_same_sign": same_sign,
                "thetaacc_ratio_true_over_nominal_median": ratio,
                "h15_median_abs_theta_err_rad": float(np.median(dh[:, 2])),
                "h15_median_abs_x_err_m": float(np.median(dh[:, 0])),
                "h15_upright_true": float(np.mean(up_t)),
                "h15_upright_nominal": float(np.mean(up_r)),
                "h15_upright_agree": float(np.mean(up_t == up_r)),
                "hold_force_theta0.1_N": hold_force(0.1, mass, length),
                "max_holdable_angle_deg": math.degrees(math.atan(FORCE_MAG / ((CART_MASS + mass) * GRAVITY))),
                "pole_time_constant_s": math.sqrt(length / 2 * (4 / 3 - mass / (CART_MASS + mass)) / GRAVITY),
            }
        )
    _write_csv(out / "model_error.csv", rows, append=False)
    return rows


# --------------------------------------------------------------------------------------------- closed loop
def run_episodes(
    controller: str,
    pole_length: float,
    episodes: int,
    *,
    pole_mass: float = NOMINAL_POLE_MASS,
    replan: int = 1,
    episode_steps: int = 100,
    noise_std: float = NOISE_STD,
    force_mag: float = FORCE_MAG,
    dt: float = DT,
    x_limit: float = X_THRESHOLD,
    theta_limit: float = THETA_THRESHOLD,
    population: int = 500,
    particles: int = 20,
    seed: int = 0,
) -> tuple[list[int], int]:
    """Episode rewards (steps upright before the first fall) of a controller on the task with ``pole_length``.

    All episodes run as one batch (one planner, one warm-start plan per episode).

    :param controller: ``"zero"``, ``"nominal"`` (CEM with m = 0.1, l = 1.0) or ``"oracle"`` (CEM with the true
        parameters)
    :param pole_length: the true FULL pole length
    :param episodes: episodes (batched)
    :param pole_mass: the true pole mass
    :param replan: execute the first ``replan`` actions of each optimised plan before planning again
    :param episode_steps: episode length
    :param noise_std: process noise of the task (and of the model)
    :param force_mag: force of a unit action (task and model)
    :param dt: time step (task and model)
    :param x_limit: cart-position limit of the task and of the planner's score
    :param theta_limit: angle limit (rad) of the task and of the planner's score
    :param population: CEM population
    :param particles: CEM particles
    :param seed: seed of the initial states, noise and planner
    :return: the episode rewards and how many episodes ended by the cart leaving ``|x| <= 2.4``
    """
    rng = np.random.default_rng(seed)
    state = rng.uniform(-0.05, 0.05, size=(episodes, 4))
    planner = None
    if controller != "zero":
        m, ln = (
            (NOMINAL_POLE_MASS, NOMINAL_POLE_LENGTH) if controller == "nominal" else (pole_mass, pole_length)
        )
        model = FixedPhysicsModel(
            m,
            ln,
            noise_std=max(noise_std, 1e-6),
            force_mag=force_mag,
            dt=dt,
            x_limit=x_limit,
            theta_limit=theta_limit,
        )
        planner = CEMPlanner(
            model,
            horizon=15,
            iterations=5,
            population=population,
            elite_ratio=0.1,
            particles=particles,
            termination_fn=lambda obs: outside(obs, x_limit, theta_limit),
            use_target=True,
            seed=seed,
        )
    alive = np.ones(episodes, dtype=bool)
    rewards = np.zeros(episodes, dtype=int)
    x_out = np.zeros(episodes, dtype=bool)  # the fall was the cart leaving |x| <= 2.4 (else the angle)
    queue = np.zeros((episodes, 0, 1), dtype=np.float32)  # open-loop actions still to execute
    for _ in range(episode_steps):
        idx = np.flatnonzero(alive)
        if idx.size == 0:
            break
        if planner is None:
            act = np.zeros((idx.size, 1))
        else:
            if queue.shape[1] == 0:
                first = planner.plan(state[idx].astype(np.float32), env_indices=idx)
                assert planner._plans is not None
                rest = planner._plans[torch.as_tensor(idx)][:, : replan - 1].numpy()
                queue = np.zeros((episodes, rest.shape[1] + 1, 1), dtype=np.float32)
                queue[idx] = np.concatenate([first[:, None, :], rest], axis=1)
                if replan > 1:  # the warm start continues after the executed chunk
                    plans = planner._plans[torch.as_tensor(idx)]
                    pad = torch.zeros(idx.size, replan - 1, 1)
                    planner._plans[torch.as_tensor(idx)] = torch.cat([plans[:, replan - 1 :], pad], dim=1)
            act = queue[idx, 0].astype(np.float64)
            queue = queue[:, 1:]
        noise = noise_std * rng.standard_normal((idx.size, 4)) if noise_std > 0 else None
        state[idx] = cartpole_step(state[idx], act, pole_mass, pole_length, noise, force_mag=force_mag, dt=dt)
        upright = ~outside(state[idx], x_limit, theta_limit)
        rewards[idx] += upright
        alive[idx] = upright
        x_out[idx[~upright]] = np.abs(state[idx[~upright], 0]) > x_limit
    return rewards.tolist(), int(x_out.sum())


def closed_loop(args: argparse.Namespace) -> list[dict[str, Any]]:
    """Run ``run_episodes`` over the lengths and controllers of ``args`` and append rows to the CSV.

    :param args: the parsed command line
    :return: the new rows
    """
    rows = []
    for length in args.lengths:
        for controller in args.controllers:
            start = time.perf_counter()
            rewards, x_falls = run_episodes(
                controller,
                length,
                args.episodes,
                pole_mass=args.pole_mass,
                replan=args.replan,
                episode_steps=args.episode_steps,
                noise_std=args.noise_std,
                force_mag=args.force_mag,
                dt=args.dt,
                x_limit=args.x_limit,
                theta_limit=math.radians(args.theta_limit_deg),
                population=args.population,
                particles=args.particles,
                seed=args.seed,
            )
            row = {
                "setting": args.name,
                "controller": controller,
                "pole_length": length,
                "pole_mass": args.pole_mass,
                "replan": args.replan,
                "episode_steps": args.episode_steps,
                "noise_std": args.noise_std,
                "force_mag": args.force_mag,
                "dt": args.dt,
                "x_limit": args.x_limit,
                "theta_limit_deg": args.theta_limit_deg,
                "population": args.population,
                "particles": args.particles,
                "episodes": args.episodes,
                "seed": args.seed,
                "mean_reward": float(np.mean(rewards)),
                "min_reward": int(min(rewards)),
                "rewards": " ".join(str(r) for r in rewards),
                "falls_by_x_limit": x_falls,
                "seconds": round(time.perf_counter() - start, 1),
            }
            print(row, flush=True)
            rows.append(row)
            _write_csv(args.out / "closed_loop.csv", [row], append=True)
    return rows


def _write_csv(path: Path, rows: Sequence[dict[str, Any]], append: bool) -> None:
    """Write (or append) rows; an appended row with new columns rewrites the file with the union of columns.

    :param path: the CSV file
    :param rows: the rows
    :param append: keep the rows already in the file
    """
    old: list[dict[str, Any]] = list(csv.DictReader(path.open())) if append and path.exists() else []
    fields = list(dict.fromkeys([k for r in [*old, *rows] for k in r]))
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=fields, restval="")
        writer.writeheader()
        writer.writerows([*old, *rows])


def main(argv: Sequence[str] | None = None) -> None:
    """Command line (see the module docstring).

    :param argv: arguments without the program name
    """
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    p.add_argument("command", choices=("equations", "model-error", "closed-loop"))
    p.add_argument("--out", type=Path, default=HERE)
    p.add_argument("--name", default="base", help="label of the closed-loop setting")
    p.add_argument("--lengths", type=float, nargs="+", default=list(LENGTHS))
    p.add_argument("--controllers", nargs="+", default=["zero", "nominal", "oracle"])
    p.add_argument("--episodes", type=int, default=2)
    p.add_argument("--pole-mass", type=float, default=NOMINAL_POLE_MASS)
    p.add_argument("--replan", type=int, default=1)
    p.add_argument("--episode-steps", type=int, default=100)
    p.add_argument("--noise-std", type=float, default=NOISE_STD)
    p.add_argument("--force-mag", type=float, default=FORCE_MAG)
    p.add_argument("--dt", type=float, default=DT)
    p.add_argument("--x-limit", type=float, default=X_THRESHOLD)
    p.add_argument("--theta-limit-deg", type=float, default=math.degrees(THETA_THRESHOLD))
    p.add_argument("--population", type=int, default=500)
    p.add_argument("--particles", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    args.out.mkdir(parents=True, exist_ok=True)
    if args.command == "equations":
        res = equations(args.out)
        print(json.dumps({k: v for k, v in res.items() if k != "rows"}, indent=1))
    elif args.command == "model-error":
        for row in model_error(args.out):
            print({k: round(v, 4) if isinstance(v, float) else v for k, v in row.items()})
    else:
        closed_loop(args)


if __name__ == "__main__":
    main()
