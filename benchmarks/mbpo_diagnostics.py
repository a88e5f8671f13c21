"""MBPO diagnostics: is the model good where SAC trains, and are SAC's values sane?

Trains a SACWithModel from the CPU zoo entry (or loads a saved one with ``--model``) and measures, at the end:

1. **Model R² by observation group** over the run (from every model update's ``last_model_stats``).
2. **Open-loop rollout error vs horizon**: on fresh episodes of the current (stochastic) policy, the model is
   rolled out from real states with the real action sequence for ``h = 1..H`` steps (ensemble mean, original
   units); error ``MSE(pred_h, s_h) / MSE(s_0, s_h)`` (1 = no better than "nothing changes").
3. **Q-value scale**: the critics' ``min(Q1, Q2)(s_t, a_t)`` on those episodes against the discounted Monte
   Carlo return from ``t`` (first half of each episode, so the truncation at 1000 steps costs < 0.7 %).
4. **Synthetic data out of range**: fraction of synthetic rows with a next-observation dimension outside the
   real buffer's ``[min, max]`` widened by 10 % of the range; synthetic vs real reward mean and std.

Writes ``<out>/diagnostics_<loss>_<steps>.json``.

    python benchmarks/mbpo_diagnostics.py --loss nll --steps 6000
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import torch as th
from rich.console import Console
from sample_efficiency import ModelStatsCallback  # benchmarks/ is the script's folder

from sb3_uduc import tune_malloc
from sb3_uduc.envs import make_env
from sb3_uduc.sac_with_model import SACWithModel
from sb3_uduc.train.settings import resolve_hyperparams


def episodes(model: SACWithModel, env_id: str, n: int, seed: int) -> list[dict[str, np.ndarray]]:
    """Fresh episodes of the current stochastic policy.

    :param model: the learner
    :param env_id: env ID
    :param n: episodes
    :param seed: first reset seed
    :return: per episode ``obs [T+1, d]``, ``actions [T, a]`` (SB3's scaled units), ``rewards [T]``
    """
    env = make_env(env_id)
    out = []
    for i in range(n):
        obs, _ = env.reset(seed=seed + i)
        states, acts, rews = [obs], [], []
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=False)
            obs, reward, terminated, truncated, _ = env.step(action)
            states.append(obs)
            acts.append(model.policy.scale_action(action))
            rews.append(reward)
            done = terminated or truncated
        out.append({"obs": np.array(states), "actions": np.array(acts), "rewards": np.array(rews)})
    return out


@th.no_grad()
def rollout_error(model: SACWithModel, eps: list[dict[str, np.ndarray]], horizon: int) -> list[float]:
    """Open-loop error of the ensemble mean vs horizon, relative to "nothing changes".

    :param model: the learner (its ensemble)
    :param eps: episodes from :func:`episodes`
    :param horizon: H
    :return: ``[H]`` relative errors
    """
    ens = model.ensemble
    num = np.zeros(horizon)
    den = np.zeros(horizon)
    for ep in eps:
        starts = np.arange(0, len(ep["actions"]) - horizon, 25)
        state = th.as_tensor(ep["obs"][starts], dtype=th.float32)
        s0 = state.clone()
        for h in range(horizon):
            act = th.as_tensor(ep["actions"][starts + h], dtype=th.float32)
            mean, _ = ens.members_distribution(state, act)
            step = mean.mean(dim=0)[:, : ens.obs_dim]
            state = state + step if ens.target == "delta" else step
            truth = th.as_tensor(ep["obs"][starts + h + 1], dtype=th.float32)
            num[h] += float((state - truth).square().sum())
            den[h] += float((s0 - truth).square().sum())
    return (num / np.maximum(den, 1e-12)).round(4).tolist()


@th.no_grad()
def q_scale(model: SACWithModel, eps: list[dict[str, np.ndarray]]) -> dict[str, float]:
    """Critic values against discounted Monte Carlo returns on the first half of each episode.

    :param model: the learner
    :param eps: episodes
    :return: means and the correlation
    """
    qs, mcs = [], []
    gamma = float(model.gamma)
    for ep in eps:
        rew = ep["rewards"]
        mc = np.zeros(len(rew))
        acc = 0.0
        for t in range(len(rew) - 1, -1, -1):
            acc = rew[t] + gamma * acc
            mc[t] = acc
        half = len(rew) // 2
        obs = th.as_tensor(ep["obs"][:half], dtype=th.float32)
        act = th.as_tensor(ep["actions"][:half], dtype=th.float32)
        q = th.min(th.cat(model.critic(obs, act), dim=1), dim=1).values.numpy()
        qs.append(q)
        mcs.append(mc[:half])
    q_all, mc_all = np.concatenate(qs), np.concatenate(mcs)
    return {
        "q_mean": round(float(q_all.mean()), 2),
        "mc_return_mean": round(float(mc_all.mean()), 2),
        "q_over_mc": round(float(q_all.mean() / max(abs(mc_all.mean()), 1e-9)), 3),
        "corr": round(float(np.corrcoef(q_all, mc_all)[0, 1]), 3),
    }


@th.no_grad()
def buffer_one_step_error(model: SACWithModel, n: int = 4000) -> float:
    """One-step error of the ensemble mean on real-buffer transitions, relative to "nothing changes".

    The in-distribution counterpart of :func:`rollout_error` at ``h = 1`` (rows the model mostly trained on).

    :param model: the learner
    :param n: rows
    :return: relative error
    """
    real = model.replay_buffer
    assert real is not None
    size = real.buffer_size if real.full else real.pos
    idx = np.random.default_rng(0).integers(0, size, min(n, size))
    obs = th.as_tensor(real.observations[idx, 0])
    act = th.as_tensor(real.actions[idx, 0])
    nxt = th.as_tensor(real.next_observations[idx, 0])
    mean, _ = model.ensemble.members_distribution(obs, act)
    step = mean.mean(dim=0)[:, : model.ensemble.obs_dim]
    pred = obs + step if model.ensemble.target == "delta" else step
    return round(float((pred - nxt).square().sum() / (obs - nxt).square().sum()), 4)


def synthetic_range(model: SACWithModel) -> dict[str, float]:
    """Out-of-range fraction of the synthetic buffer's next observations; reward statistics.

    :param model: the learner
    :return: statistics
    """
    real, syn = model.replay_buffer, model.synthetic_buffer
    assert real is not None and syn is not None
    n_real = real.buffer_size if real.full else real.pos
    r_next = real.next_observations[:n_real, 0]
    lo, hi = r_next.min(0), r_next.max(0)
    margin = 0.1 * (hi - lo)
    n_syn = syn.size()
    s_next = syn.next_observations[:n_syn, 0]
    outside = ((s_next < lo - margin) | (s_next > hi + margin)).any(axis=1)
    return {
        "synthetic_rows": int(n_syn),
        "out_of_range_fraction": round(float(outside.mean()), 4),
        "real_reward_mean_std": [
            round(float(real.rewards[:n_real].mean()), 4),
            round(float(real.rewards[:n_real].std()), 4),
        ],
        "synthetic_reward_mean_std": [
            round(float(syn.rewards[:n_syn].mean()), 4),
            round(float(syn.rewards[:n_syn].std()), 4),
        ],
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="UDUC/WalkerStand-v0")
    p.add_argument("--variant", default="cpu")
    p.add_argument("--loss", default="nll")
    p.add_argument("--steps", type=int, default=6000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--horizon", type=int, default=10)
    p.add_argument("--set", nargs="*", default=[], help="extra key=value hyperparameters (YAML values)")
    p.add_argument("--out", default="benchmarks/results/diagnostics")
    args = p.parse_args()
    th.set_num_threads(1)
    tune_malloc()
    import yaml

    extra = {k: yaml.safe_load(v) for k, v in (item.split("=", 1) for item in args.set)}
    kwargs, _ = resolve_hyperparams(
        args.env, None, args.variant, "sac_with_model", {"model_loss": args.loss, **extra}
    )
    policy = kwargs.pop("policy")
    model = SACWithModel(policy, make_env(args.env), seed=args.seed, device="cpu", zoo_variant=None, **kwargs)
    stats = ModelStatsCallback()
    t0 = time.perf_counter()
    model.learn(args.steps, callback=stats)
    wall = time.perf_counter() - t0
    eps = episodes(model, args.env, args.episodes, 20_000)
    result: dict[str, Any] = {
        "settings": vars(args),
        "wall_s": round(wall, 1),
        "timings": model.timings,
        "episode_returns": [round(float(e["rewards"].sum()), 1) for e in eps],
        "rollout_error_vs_horizon": rollout_error(model, eps, args.horizon),
        "buffer_one_step_error": buffer_one_step_error(model),
        "q_scale": q_scale(model, eps),
        "synthetic": synthetic_range(model),
        "model_updates": [
            {
                k: round(float(v), 4)
                for k, v in u.items()
                if k.startswith("holdout_r2") or k == "num_timesteps"
            }
            for u in stats.updates
        ],
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"diagnostics_{args.loss}_{args.steps}{'_' + '_'.join(args.set) if args.set else ''}.json"
    path.write_text(json.dumps(result, indent=1))
    Console().print_json(json.dumps({k: v for k, v in result.items() if k != "model_updates"}))


if __name__ == "__main__":
    main()
