"""Why does one seed stand and another not? A sample-efficiency run with diagnostics at every evaluation.

The same runs as ``benchmarks/sample_efficiency.py`` (same learners, zoo entry, seeds and seeded evaluation
episodes), with more measured at each evaluation, on the evaluation episodes themselves (the current
deterministic policy's states, which no model or critic has trained on):

- **what the walker does**: per episode, the torso height and uprightness over its last 200 steps and a
  label: ``stands`` (height >= 1.1), ``crouches`` (0.6-1.1) or ``lies`` (< 0.6), the stand reward's own
  height scale (dm_control's ``_STAND_HEIGHT`` 1.2 with margin 0.6);
- **over-estimation**: the critics' ``min(Q1, Q2)(s_t, a_t)`` against the discounted Monte Carlo return of the
  same episode from ``t`` (first half of each episode: the truncation at 1000 steps costs < 0.7 %), their
  ratio and correlation;
- **the policy**: the entropy coefficient, the mean std of the squashed Gaussian's pre-tanh distribution on
  the episode states, the mean |pre-tanh mean|;
- **the critic**: SB3's ``train/critic_loss`` and ``train/actor_loss`` of the last update call;
- **the model on the current policy's states** (model-based learners): one-step error of the ensemble mean
  relative to "nothing changes", ``sum (pred - s') ^ 2 / sum (s - s') ^ 2``, and the reward's mean absolute
  error and R², on the evaluation transitions; the same relative error on 4,000 rows of the real replay buffer
  (rows the model trained on) for contrast; the last model update's ``holdout_r2`` and
  ``rollout_out_of_range``.

Nothing here draws a random number from the learner's generators (no sampling, buffer rows chosen with a
private generator), so a run reproduces the sample-efficiency run of the same seed and code.

    python benchmarks/seed_diagnosis.py --learners nll --seeds 1          # one run, ~40-60 min on one core
    python benchmarks/seed_diagnosis.py --report                          # tables only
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
from sample_efficiency import (
    LEARNERS,
    ModelStatsCallback,
    SeededEvalCallback,
    build,
    claim,
    load_runs,
)

from sb3_uduc import tune_malloc
from sb3_uduc.evaluation.host import code_version, cpu_model

#: Torso height thresholds of the labels (dm_control walker: standing height 1.2, the reward's margin 0.6).
STAND_HEIGHT, LIE_HEIGHT = 1.1, 0.6


class DiagnosticEvalCallback(SeededEvalCallback):
    """:class:`SeededEvalCallback` that also records the diagnostics of the module docstring.

    :param env_id: evaluation env ID
    :param eval_freq: env steps between evaluations
    :param n_episodes: episodes per evaluation
    """

    def __init__(self, env_id: str, eval_freq: int, n_episodes: int) -> None:
        super().__init__(env_id, eval_freq, n_episodes)
        self.diagnostics: list[dict[str, Any]] = []
        self._rng = np.random.default_rng(12345)  # private: buffer rows for the in-distribution error

    def evaluate(self) -> list[float]:
        physics = self.env.unwrapped.physics  # type: ignore[attr-defined]
        eps = []
        for i in range(self.n_episodes):
            obs, _ = self.env.reset(seed=self.seed_base + i)
            states, acts, rews, heights, uprights = [obs], [], [], [], []
            done = False
            while not done:
                action, _ = self.model.predict(obs, deterministic=True)
                obs, reward, terminated, truncated, _ = self.env.step(action)
                states.append(obs)
                acts.append(self.model.policy.scale_action(action))
                rews.append(float(reward))
                heights.append(float(physics.torso_height()))
                uprights.append(float(physics.torso_upright()))
                done = terminated or truncated
            eps.append(
                {
                    "obs": np.asarray(states, dtype=np.float32),
                    "actions": np.asarray(acts, dtype=np.float32),
                    "rewards": np.asarray(rews),
                    "height": np.asarray(heights),
                    "upright": np.asarray(uprights),
                }
            )
        self.diagnostics.append(self._measure(eps))
        return [float(e["rewards"].sum()) for e in eps]

    @th.no_grad()
    def _measure(self, eps: list[dict[str, np.ndarray]]) -> dict[str, Any]:
        model = self.model
        out: dict[str, Any] = {"timesteps": int(self.num_timesteps)}
        h = [float(e["height"][-200:].mean()) for e in eps]
        out["end_height"] = [round(x, 3) for x in h]
        out["end_upright"] = [round(float(e["upright"][-200:].mean()), 3) for e in eps]
        out["posture"] = [
            "stands" if x >= STAND_HEIGHT else "lies" if x < LIE_HEIGHT else "crouches" for x in h
        ]
        # Q against the Monte Carlo return
        gamma = float(model.gamma)
        qs, mcs, stds, mus = [], [], [], []
        for e in eps:
            rew = e["rewards"]
            mc = np.zeros(len(rew))
            acc = 0.0
            for t in range(len(rew) - 1, -1, -1):
                acc = rew[t] + gamma * acc
                mc[t] = acc
            half = len(rew) // 2
            obs = th.as_tensor(e["obs"][:half])
            act = th.as_tensor(e["actions"][:half])
            qs.append(th.min(th.cat(model.critic(obs, act), dim=1), dim=1).values.numpy())
            mcs.append(mc[:half])
            mean_actions, log_std, _ = model.actor.get_action_dist_params(th.as_tensor(e["obs"][:-1]))
            stds.append(float(log_std.exp().mean()))
            mus.append(float(mean_actions.abs().mean()))
        q_all, mc_all = np.concatenate(qs), np.concatenate(mcs)
        out["q_mean"] = round(float(q_all.mean()), 2)
        out["mc_mean"] = round(float(mc_all.mean()), 2)
        out["q_over_mc"] = round(float(q_all.mean() / max(abs(mc_all.mean()), 1e-9)), 3)
        out["q_mc_corr"] = round(float(np.corrcoef(q_all, mc_all)[0, 1]), 3) if mc_all.std() > 0 else None
        out["policy_std"] = round(float(np.mean(stds)), 4)
        out["policy_abs_mean"] = round(float(np.mean(mus)), 4)
        if model.ent_coef_optimizer is not None:
            out["ent_coef"] = round(float(th.exp(model.log_ent_coef.detach())), 5)
        else:
            out["ent_coef"] = round(float(model.ent_coef_tensor), 5)
        logged = model.logger.name_to_value
        for key in ("train/critic_loss", "train/actor_loss"):
            if key in logged:
                out[key.split("/")[1]] = round(float(logged[key]), 4)
        ens = getattr(model, "ensemble", None)
        if ens is not None:
            obs = th.as_tensor(np.concatenate([e["obs"][:-1] for e in eps]))
            nxt = th.as_tensor(np.concatenate([e["obs"][1:] for e in eps]))
            act = th.as_tensor(np.concatenate([e["actions"] for e in eps]))
            rew = th.as_tensor(np.concatenate([e["rewards"] for e in eps]), dtype=th.float32)
            out.update(_one_step(ens, obs, act, nxt, rew, "policy"))
            real = model.replay_buffer
            size = real.buffer_size if real.full else real.pos
            idx = self._rng.integers(0, size, min(4000, size))
            out.update(
                _one_step(
                    ens,
                    th.as_tensor(real.observations[idx, 0]),
                    th.as_tensor(real.actions[idx, 0]),
                    th.as_tensor(real.next_observations[idx, 0]),
                    th.as_tensor(real.rewards[idx, 0]),
                    "buffer",
                )
            )
            stats = dict(getattr(model, "last_model_stats", {}))
            for key in ("holdout_r2", "rollout_out_of_range"):
                if key in stats:
                    out[key] = round(float(stats[key]), 4)
        return out


def _one_step(
    ens: Any, obs: th.Tensor, act: th.Tensor, nxt: th.Tensor, rew: th.Tensor, tag: str
) -> dict[str, float]:
    """One-step error of the ensemble mean (relative to "nothing changes") and its reward error.

    :param ens: the ensemble
    :param obs: observations
    :param act: actions (SB3's scaled units)
    :param nxt: next observations
    :param rew: rewards
    :param tag: key prefix
    :return: ``{tag_rel_error, tag_reward_mae, tag_reward_r2}``
    """
    mean, _ = ens.members_distribution(obs, act)
    m = mean.mean(dim=0)
    step = m[:, : ens.obs_dim]
    pred = obs + step if ens.target == "delta" else step
    r_pred = m[:, ens.obs_dim]
    rel = float((pred - nxt).square().sum() / (obs - nxt).square().sum().clamp_min(1e-12))
    r_var = float(rew.var())
    r2 = 1.0 - float((r_pred - rew).square().mean()) / r_var if r_var > 1e-12 else float("nan")
    return {
        f"{tag}_rel_error": round(rel, 4),
        f"{tag}_reward_mae": round(float((r_pred - rew).abs().mean()), 4),
        f"{tag}_reward_r2": round(r2, 4),
    }


def run_one(name: str, seed: int, args: argparse.Namespace, console: Console) -> dict[str, Any]:
    """Train one learner with the diagnostic evaluation.

    :param name: learner
    :param seed: seed
    :param args: parsed arguments
    :param console: progress lines
    :return: the run's record
    """
    model, _ = build(name, args, seed, dict(args.overrides))
    eval_cb = DiagnosticEvalCallback(args.env, args.eval_freq, args.eval_episodes)
    stats_cb = ModelStatsCallback()
    t0 = time.perf_counter()
    model.learn(args.steps, callback=[eval_cb, stats_cb])
    wall = time.perf_counter() - t0
    final = np.median(eval_cb.returns[-1]) if eval_cb.returns else float("nan")
    console.print(f"{name} seed {seed}: {wall / 60:.1f} min, final median return {final:.1f}")
    return {
        "learner": name,
        "seed": seed,
        "env": args.env,
        "variant": args.variant,
        "overrides": dict(args.overrides),
        "steps": args.steps,
        "timesteps": eval_cb.timesteps,
        "returns": eval_cb.returns,
        "diagnostics": eval_cb.diagnostics,
        "model_updates": stats_cb.updates,
        "wall_s": round(wall, 1),
        "eval_s": round(eval_cb.eval_s, 1),
        "timings": {k: round(v, 1) for k, v in dict(getattr(model, "timings", {})).items()},
        "load_avg": [round(x, 2) for x in os.getloadavg()],
        "code": code_version(),
        "cpu": cpu_model(),
        "finished": time.strftime("%Y-%m-%d %H:%M:%S"),
    }


def report(out: Path, console: Console) -> None:
    """Write ``table.md``: per run and evaluation, the return, postures and the main diagnostics.

    :param out: results folder
    :param console: where the table is printed
    """
    runs = sorted(load_runs(out / "runs.jsonl"), key=lambda r: (r["learner"], r["seed"]))
    cols = (
        "q_over_mc", "q_mc_corr", "ent_coef", "policy_std", "critic_loss", "policy_rel_error",
        "buffer_rel_error", "policy_reward_r2", "rollout_out_of_range",
    )  # fmt: skip
    lines = []
    for run in runs:
        lines.append(
            f"\n**{run['learner']} seed {run['seed']}** ({run['wall_s'] / 60:.0f} min, code {run['code']})\n"
        )
        lines.append("| env steps | mean return | stands / crouches / lies | " + " | ".join(cols) + " |")
        lines.append("|" + " --- |" * (len(cols) + 3))
        for t, rets, d in zip(run["timesteps"], run["returns"], run["diagnostics"], strict=True):
            p = d["posture"]
            cells = [str(d.get(c, "")) for c in cols]
            postures = f"{p.count('stands')} / {p.count('crouches')} / {p.count('lies')}"
            lines.append(f"| {t} | {np.mean(rets):.0f} | {postures} | " + " | ".join(cells) + " |")
    text = "\n".join(lines).lstrip() + "\n"
    (out / "table.md").write_text(text)
    console.print(text)


def main() -> None:
    import yaml

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="UDUC/WalkerStand-v0")
    p.add_argument("--variant", default="cpu")
    p.add_argument("--learners", nargs="+", default=["nll"], choices=list(LEARNERS))
    p.add_argument("--seeds", nargs="+", type=int, default=[1, 2])
    p.add_argument("--steps", type=int, default=20_000)
    p.add_argument("--eval-freq", type=int, default=2000)
    p.add_argument("--eval-episodes", type=int, default=10)
    p.add_argument("--set", nargs="*", default=[], help="hyperparameter overrides, key=value (YAML values)")
    p.add_argument("--report", action="store_true")
    p.add_argument("--out", default="benchmarks/results/seed_diagnosis")
    args = p.parse_args()
    args.overrides = {k: yaml.safe_load(v) for k, v in (item.split("=", 1) for item in args.set)}
    th.set_num_threads(1)
    tune_malloc()
    console = Console(width=160)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if not args.report:
        for seed in args.seeds:
            for name in args.learners:
                done = {(r["learner"], int(r["seed"])) for r in load_runs(out / "runs.jsonl")}
                if (name, seed) in done or not claim(out, name, seed):
                    continue
                record = run_one(name, seed, args, console)
                with (out / "runs.jsonl").open("a") as fh:
                    fh.write(json.dumps(record) + "\n")
    report(out, console)


if __name__ == "__main__":
    main()
