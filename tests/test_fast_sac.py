"""fast_sac_train / FastSAC: same updates as SB3's SAC.train(), lr schedule, save/load, fallback."""

from __future__ import annotations

import copy
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.logger import configure
from torch import nn

from sb3_uduc.fast_sac.adam import FusedAdamStep, use_fused_adam
from sb3_uduc.fast_sac.fast_sac import FastSAC
from sb3_uduc.fast_sac.support import supports_fast_update
from sb3_uduc.fast_sac.update import fast_sac_train
from sb3_uduc.policies import LAYER_NORM_KEYS, SACPolicy

OBS_DIM, ACT_DIM = 24, 6


class RandomBoxEnv(gym.Env):
    """Walker-sized spaces (obs 24, act 6); the transitions come from :func:`_fill`, not from stepping."""

    def __init__(self) -> None:
        self.observation_space = spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (ACT_DIM,), np.float32)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        return np.zeros(OBS_DIM, np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        return np.zeros(OBS_DIM, np.float32), 0.0, False, False, {}


def _fill(model: SAC, n: int = 600, seed: int = 0) -> None:
    """Fill the replay buffer with random transitions (5 % terminal, some truncated episodes)."""
    rng = np.random.default_rng(seed)
    buffer = model.replay_buffer
    assert buffer is not None
    for i in range(n):
        buffer.add(
            rng.normal(size=(1, OBS_DIM)).astype(np.float32),
            rng.normal(size=(1, OBS_DIM)).astype(np.float32),
            rng.uniform(-1, 1, size=(1, ACT_DIM)).astype(np.float32),
            rng.normal(size=(1,)).astype(np.float32),
            np.array([rng.random() < 0.05]),
            [{"TimeLimit.truncated": True} if i % 97 == 96 else {}],
        )


def _make(net_arch: list[int] | None = None, device: str = "cpu", **kwargs: Any) -> SAC:
    policy_kwargs = {"net_arch": net_arch or [64, 64]}
    policy_kwargs.update(kwargs.pop("policy_kwargs", {}))
    # the LayerNorm keys need sb3_uduc's SAC policy (SB3's own MlpPolicy otherwise)
    policy = SACPolicy if set(LAYER_NORM_KEYS) & set(policy_kwargs) else "MlpPolicy"
    model = SAC(
        policy,
        RandomBoxEnv(),
        buffer_size=1000,
        learning_starts=0,
        device=device,
        seed=0,
        policy_kwargs=policy_kwargs,
        **kwargs,
    )
    model.set_logger(configure(None, [""]))
    _fill(model)
    return model


def _train_both(reference: SAC, fast: SAC, calls: list[int], batch_size: int) -> None:
    for call, steps in enumerate(calls):
        np.random.seed(100 + call)
        th.manual_seed(100 + call)
        SAC.train(reference, steps, batch_size)
        np.random.seed(100 + call)
        th.manual_seed(100 + call)
        fast_sac_train(fast, steps, batch_size)


def _assert_same_model(reference: SAC, fast: SAC) -> None:
    tol = {"atol": 1e-5, "rtol": 1e-5}
    for name in ("actor", "critic", "critic_target"):
        ref_params = dict(getattr(reference, name).named_parameters())
        for key, param in getattr(fast, name).named_parameters():
            th.testing.assert_close(
                param, ref_params[key], **tol, msg=lambda m, k=f"{name}.{key}": f"{k}: {m}"
            )
    if reference.log_ent_coef is not None:
        assert fast.log_ent_coef is not None
        th.testing.assert_close(fast.log_ent_coef, reference.log_ent_coef, **tol)
    else:
        th.testing.assert_close(fast.ent_coef_tensor, reference.ent_coef_tensor)
    assert fast._n_updates == reference._n_updates
    ref_log, fast_log = reference.logger.name_to_value, fast.logger.name_to_value
    keys = [
        "train/n_updates",
        "train/ent_coef",
        "train/actor_loss",
        "train/critic_loss",
        "train/learning_rate",
    ]
    if reference.log_ent_coef is not None:
        keys.append("train/ent_coef_loss")
    assert set(keys) <= set(fast_log)
    for key in keys:
        assert fast_log[key] == pytest.approx(ref_log[key], rel=1e-5, abs=1e-6), key
    for ref_opt, fast_opt in zip(_optimizers(reference), _optimizers(fast), strict=True):
        for ref_param, fast_param in zip(
            ref_opt.param_groups[0]["params"], fast_opt.param_groups[0]["params"], strict=True
        ):
            assert float(fast_opt.state[fast_param]["step"]) == float(ref_opt.state[ref_param]["step"])
            th.testing.assert_close(
                fast_opt.state[fast_param]["exp_avg"], ref_opt.state[ref_param]["exp_avg"], **tol
            )


def _optimizers(model: SAC) -> list[th.optim.Optimizer]:
    optimizers = [model.actor.optimizer, model.critic.optimizer]
    if model.ent_coef_optimizer is not None:
        optimizers.append(model.ent_coef_optimizer)
    return optimizers


@pytest.mark.parametrize(
    "kwargs",
    [
        pytest.param({}, id="auto-ent"),
        pytest.param({"ent_coef": 0.1}, id="fixed-ent"),
        pytest.param({"target_update_interval": 2}, id="target-interval-2"),
        pytest.param({"policy_kwargs": {"n_critics": 3}}, id="3-critics"),
        pytest.param(
            {
                "ent_coef": "auto_0.5",
                "target_update_interval": 2,
                "policy_kwargs": {"n_critics": 3, "share_features_extractor": False},
            },
            id="auto0.5-interval2-3critics-unshared",
        ),
        pytest.param(
            {"ent_coef": 0.05, "target_update_interval": 2, "n_steps": 3}, id="fixed-nstep-discounts"
        ),
        pytest.param({"net_arch": [256, 256], "policy_kwargs": {"n_critics": 1}}, id="2x256-1critic"),
        pytest.param({"net_arch": [32, 48, 16], "gamma": 0.9, "tau": 0.02}, id="3-layers"),
        pytest.param({"policy_kwargs": {"critic_layer_norm": True}}, id="critic-layernorm"),
        pytest.param(
            {"net_arch": [32, 48], "policy_kwargs": {"critic_layer_norm": True, "actor_layer_norm": True}},
            id="actor-critic-layernorm",
        ),
    ],
)
def test_matches_sb3_train(kwargs: dict[str, Any], device: str) -> None:
    reference = _make(device=device, **kwargs)
    fast = copy.deepcopy(reference)
    assert supports_fast_update(fast) == (True, "")
    _train_both(reference, fast, calls=[10], batch_size=64)
    _assert_same_model(reference, fast)
    # a second call continues from the same state (fused Adam switch is idempotent); odd batch size
    _train_both(reference, fast, calls=[3, 1], batch_size=50)
    _assert_same_model(reference, fast)
    assert fast.actor.optimizer.param_groups[0]["fused"] is True
    assert next(fast.actor.parameters()).device.type == device


def test_target_update_interval_skips_steps() -> None:
    """With interval 3, the target moves on steps 0 and 3 of a 5-step call only, as in SB3."""
    reference = _make(target_update_interval=3)
    fast = copy.deepcopy(reference)
    before = [p.clone() for p in fast.critic_target.parameters()]
    _train_both(reference, fast, calls=[5], batch_size=32)
    _assert_same_model(reference, fast)
    assert any(not th.equal(a, b) for a, b in zip(before, fast.critic_target.parameters(), strict=True))


def test_mixes_with_sb3_train() -> None:
    """SB3's train() and autograd still work on a model that fast_sac_train has updated, and vice versa."""
    reference = _make()
    fast = copy.deepcopy(reference)
    _train_both(reference, fast, calls=[3], batch_size=32)
    for model in (reference, fast):
        np.random.seed(7)
        th.manual_seed(7)
        SAC.train(model, 2, 32)
    _assert_same_model(reference, fast)
    assert all(
        p.grad is not None for p in fast.actor.parameters()
    )  # autograd gradients, not inference tensors
    _train_both(reference, fast, calls=[3], batch_size=32)
    _assert_same_model(reference, fast)


def test_learning_rate_schedule() -> None:
    calls: list[int] = []

    class Recording(FastSAC):
        def _update_learning_rate(self, optimizers: list[th.optim.Optimizer] | th.optim.Optimizer) -> None:
            calls.append(len(optimizers) if isinstance(optimizers, list) else 1)
            super()._update_learning_rate(optimizers)

    def schedule(progress_remaining: float) -> float:
        return 1e-3 * progress_remaining

    reference = _make(learning_rate=schedule)
    fast = Recording(
        "MlpPolicy",
        RandomBoxEnv(),
        learning_rate=schedule,
        buffer_size=1000,
        learning_starts=0,
        device="cpu",
        seed=0,
        policy_kwargs={"net_arch": [64, 64]},
    )
    fast.set_logger(configure(None, [""]))
    fast.policy.load_state_dict(reference.policy.state_dict())
    fast.log_ent_coef.data.copy_(reference.log_ent_coef.data)  # type: ignore[union-attr]
    fast.replay_buffer = copy.deepcopy(reference.replay_buffer)
    for progress in (1.0, 0.5, 0.25):
        reference._current_progress_remaining = progress
        fast._current_progress_remaining = progress
        _train_both(reference, fast, calls=[2], batch_size=32)
        for ref_opt, fast_opt in zip(_optimizers(reference), _optimizers(fast), strict=True):
            assert fast_opt.param_groups[0]["lr"] == pytest.approx(1e-3 * progress)
            assert fast_opt.param_groups[0]["lr"] == ref_opt.param_groups[0]["lr"]
        assert fast.logger.name_to_value["train/learning_rate"] == pytest.approx(1e-3 * progress)
    assert calls == [3, 3, 3]
    _assert_same_model(reference, fast)


def test_use_fused_adam_keeps_object_and_state() -> None:
    model = _make()
    optimizer = model.critic.optimizer
    SAC.train(model, 2, 32)
    state = {id(p): {k: v.clone() for k, v in s.items()} for p, s in optimizer.state.items()}
    assert use_fused_adam(optimizer) is True
    assert model.critic.optimizer is optimizer
    assert all(g["fused"] is True and g["foreach"] is False for g in optimizer.param_groups)
    for param, s in optimizer.state.items():
        for key, value in s.items():
            th.testing.assert_close(value, state[id(param)][key], rtol=0, atol=0)
    assert use_fused_adam(optimizer) is True  # idempotent
    sgd = th.optim.SGD(model.actor.parameters(), lr=0.1)
    assert use_fused_adam(sgd) is False
    assert "fused" not in sgd.param_groups[0] or not sgd.param_groups[0]["fused"]


@pytest.mark.parametrize(
    "adam_kwargs",
    [{}, {"amsgrad": True, "weight_decay": 0.01}, {"maximize": True, "betas": (0.8, 0.9), "eps": 1e-6}],
    ids=["default", "amsgrad-wd", "maximize-betas"],
)
@pytest.mark.parametrize("decoupled", [False, True], ids=["adam", "adamw-flag"])
def test_direct_fused_adam_step_is_optimizer_step(adam_kwargs: dict[str, Any], decoupled: bool) -> None:
    """FusedAdamStep gives bit for bit what the fused Adam's own step() gives, and defers to it when hooked."""
    gen = th.Generator().manual_seed(0)
    params = [th.nn.Parameter(th.randn(5, 3, generator=gen)), th.nn.Parameter(th.randn(3, generator=gen))]
    twins = [th.nn.Parameter(p.detach().clone()) for p in params]
    kwargs = {"lr": 1e-2, "fused": True, **adam_kwargs}
    if decoupled:
        kwargs["decoupled_weight_decay"] = True
    reference, direct = th.optim.Adam(params, **kwargs), th.optim.Adam(twins, **kwargs)
    stepper = FusedAdamStep(direct)
    for i in range(4):
        if i == 2:
            for opt in (reference, direct):
                opt.param_groups[0]["lr"] = 3e-3
        grads = [th.randn(p.shape, generator=gen) for p in params]
        for p, t, g in zip(params, twins, grads, strict=True):
            p.grad, t.grad = g.clone(), g.clone()
        reference.step()
        stepper.step()
        for p, t in zip(params, twins, strict=True):
            assert th.equal(p, t)
    assert stepper.groups is not None  # the direct path was taken after the first step
    for p, t in zip(params, twins, strict=True):
        for key, value in reference.state[p].items():
            assert th.equal(direct.state[t][key], value), key

    calls: list[int] = []
    direct.register_step_post_hook(lambda *_: calls.append(1))
    hooked = FusedAdamStep(direct)
    hooked.step()
    assert calls == [1] and hooked.groups is None


def test_fast_sac_learns_saves_loads(tmp_path: Path) -> None:
    model = FastSAC(
        "MlpPolicy",
        "Pendulum-v1",
        learning_starts=50,
        batch_size=32,
        policy_kwargs={"net_arch": [32, 32]},
        seed=0,
    )
    assert model.fast_update is True
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # no fallback warning on a supported config
        model.learn(200)
    assert model._n_updates == 150
    assert model.actor.optimizer.param_groups[0]["fused"] is True  # set by fast_sac_train
    obs = model.env.observation_space.sample()  # type: ignore[union-attr]
    action, _ = model.predict(obs, deterministic=True)
    path = tmp_path / "fast_sac.zip"
    model.save(path)

    loaded = FastSAC.load(path, env=gym.make("Pendulum-v1"))
    assert isinstance(loaded, FastSAC) and loaded.fast_update is True
    np.testing.assert_allclose(loaded.predict(obs, deterministic=True)[0], action)
    for p_loaded, p in zip(loaded.policy.parameters(), model.policy.parameters(), strict=True):
        th.testing.assert_close(p_loaded, p)
    for opt_loaded, opt in zip(_optimizers(loaded), _optimizers(model), strict=True):
        assert opt_loaded.param_groups[0]["lr"] == opt.param_groups[0]["lr"]
        assert len(opt_loaded.state) == len(opt.state)
    loaded.learn(60, reset_num_timesteps=False)
    assert loaded._n_updates == 210

    # plain SB3 SAC reads the same file (optimizer state dicts included) and keeps training
    plain = SAC.load(path, env=gym.make("Pendulum-v1"))
    plain.learn(60, reset_num_timesteps=False)

    slow = FastSAC("MlpPolicy", "Pendulum-v1", fast_update=False, learning_starts=10, batch_size=16, seed=0)
    slow.learn(20)
    assert not slow.actor.optimizer.param_groups[0].get("fused")
    slow.save(tmp_path / "slow.zip")
    assert FastSAC.load(tmp_path / "slow.zip").fast_update is False


def test_unsupported_config_falls_back_with_one_warning() -> None:
    model = FastSAC("MlpPolicy", "Pendulum-v1", use_sde=True, learning_starts=20, batch_size=16, seed=0)
    ok, reason = supports_fast_update(model)
    assert not ok and "gSDE" in reason
    with pytest.warns(RuntimeWarning, match="falling back") as record:
        model.learn(40)
    assert sum("falling back" in str(w.message) for w in record) == 1
    assert model._n_updates == 20
    with pytest.raises(ValueError, match="gSDE"):
        fast_sac_train(model, 1, 16)


def test_supports_fast_update_reasons() -> None:
    tanh = _make(policy_kwargs={"activation_fn": nn.Tanh})
    ok, reason = supports_fast_update(tanh)
    assert not ok and "Linear/ReLU" in reason
    assert supports_fast_update(_make(policy_kwargs={"share_features_extractor": False})) == (True, "")


def test_fast_sac_ent_coef_lr_sets_the_temperature_learning_rate() -> None:
    """``ent_coef_lr`` (Table 4's temperature lr) survives SB3's per-train() learning-rate update."""
    model = FastSAC("MlpPolicy", "Pendulum-v1", learning_starts=20, ent_coef_lr=3e-3, seed=0, device="cpu")
    model.learn(40)
    assert model.ent_coef_optimizer is not None
    assert model.ent_coef_optimizer.param_groups[0]["lr"] == 3e-3
    assert model.actor.optimizer.param_groups[0]["lr"] == 3e-4
    assert "ent_coef_lr" in FastSAC.valid_kwargs() and "policy" not in FastSAC.valid_kwargs()


def _state(model: SAC, name: str) -> tuple[list[th.Tensor], dict[str, Any]]:
    net = getattr(model, name)
    return [p.detach().clone() for p in net.parameters()], copy.deepcopy(net.optimizer.state_dict())


def _restore(model: SAC, name: str, saved: tuple[list[th.Tensor], dict[str, Any]]) -> None:
    net = getattr(model, name)
    with th.no_grad():
        for p, v in zip(net.parameters(), saved[0], strict=True):
            p.copy_(v)
    net.optimizer.load_state_dict(saved[1])


@pytest.mark.parametrize("layer_norm", [False, True], ids=["plain", "layernorm"])
def test_actor_update_interval_is_sb3_with_the_actor_step_undone(layer_norm: bool) -> None:
    """With ``actor_update_interval=3`` the run's gradient steps 0, 3, 6, ... are SB3's full steps; on the
    others the critics take SB3's step (same TD target, same random numbers) while the actor and the
    temperature stay where they were: SB3 one step at a time with the actor's and temperature's step undone."""
    policy_kwargs = {"critic_layer_norm": True, "actor_layer_norm": True} if layer_norm else {}
    reference = _make(policy_kwargs=policy_kwargs)
    fast = copy.deepcopy(reference)
    fast.actor_update_interval = 3  # type: ignore[attr-defined]
    use_fused_adam(reference.actor.optimizer)  # the fast update switches the optimizers to fused Adam
    step = 0
    for call, steps in enumerate([4, 3, 1]):
        np.random.seed(100 + call)
        th.manual_seed(100 + call)
        for _ in range(steps):
            actor_before = _state(reference, "actor")
            ent_before = (
                reference.log_ent_coef.detach().clone(),
                copy.deepcopy(reference.ent_coef_optimizer.state_dict()),
            )
            SAC.train(reference, 1, 32)
            if step % 3 != 0:
                _restore(reference, "actor", actor_before)
                with th.no_grad():
                    reference.log_ent_coef.copy_(ent_before[0])
                reference.ent_coef_optimizer.load_state_dict(ent_before[1])
            step += 1
        np.random.seed(100 + call)
        th.manual_seed(100 + call)
        fast_sac_train(fast, steps, 32)
    tol = {"atol": 1e-5, "rtol": 1e-5}
    for name in ("actor", "critic", "critic_target"):
        ref_params = dict(getattr(reference, name).named_parameters())
        for key, param in getattr(fast, name).named_parameters():
            th.testing.assert_close(
                param, ref_params[key], **tol, msg=lambda m, k=f"{name}.{key}": f"{k}: {m}"
            )
    th.testing.assert_close(fast.log_ent_coef, reference.log_ent_coef, **tol)
    actor_steps = fast.actor.optimizer.state[next(fast.actor.parameters())]["step"]
    critic_steps = fast.critic.optimizer.state[next(fast.critic.parameters())]["step"]
    assert (float(actor_steps), float(critic_steps)) == (3.0, 8.0)  # steps 0, 3, 6 of 8


def test_actor_update_interval_refused_without_the_fast_update() -> None:
    with pytest.raises(ValueError, match="actor_update_interval=2 needs the fast update"):
        FastSAC("MlpPolicy", RandomBoxEnv(), actor_update_interval=2, fast_update=False)
    with pytest.raises(ValueError, match="does not support this model: gSDE"):
        FastSAC("MlpPolicy", RandomBoxEnv(), actor_update_interval=2, use_sde=True)
    with pytest.raises(ValueError, match="actor_update_interval"):
        FastSAC("MlpPolicy", RandomBoxEnv(), actor_update_interval=0)


def test_layer_norm_policy_kwargs_fast_and_saved(tmp_path: Path) -> None:
    """FastSAC's MlpPolicy takes the LayerNorm keys, trains with the fast update and loads them back."""
    model = FastSAC(
        "MlpPolicy",
        RandomBoxEnv(),
        learning_starts=10,
        batch_size=16,
        policy_kwargs={"net_arch": [16, 16], "critic_layer_norm": True, "actor_layer_norm": True},
        actor_update_interval=2,
        seed=0,
    )
    assert isinstance(model.policy, SACPolicy)
    assert sum(isinstance(m, nn.LayerNorm) for m in model.critic.modules()) == 4  # 2 critics x 2 layers
    assert sum(isinstance(m, nn.LayerNorm) for m in model.critic_target.modules()) == 4
    assert sum(isinstance(m, nn.LayerNorm) for m in model.actor.modules()) == 2
    assert supports_fast_update(model) == (True, "")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no fallback warning
        model.learn(20)
    model.save(tmp_path / "ln.zip")
    loaded = FastSAC.load(tmp_path / "ln.zip")
    assert loaded.policy.critic_layer_norm and loaded.policy.actor_layer_norm
    assert loaded.actor_update_interval == 2
    obs = np.zeros((1, OBS_DIM), np.float32)
    np.testing.assert_array_equal(
        model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0]
    )


def test_layer_norm_keys_refused_for_other_policies() -> None:
    from sb3_uduc.policies import layer_norm_policy_class

    with pytest.raises(ValueError, match="need the SAC MlpPolicy"):
        layer_norm_policy_class(nn.Module, {"critic_layer_norm": True}, "TD3WithModel")
    with pytest.raises(ValueError, match="must be True or False"):
        FastSAC("MlpPolicy", RandomBoxEnv(), policy_kwargs={"critic_layer_norm": "yes"})
    plain = FastSAC("MlpPolicy", RandomBoxEnv())
    assert type(plain.policy).__module__ == "stable_baselines3.sac.policies"  # no key: SB3's own class


def test_reset_interval_resets_networks_adam_and_temperature(tmp_path: Path) -> None:
    """Resets at env steps 40 and 80 of a 100-step run: fresh weights (targets = critics), empty Adam
    states, the temperature back at its start; the buffer is kept; the count survives save/load."""
    model = FastSAC(
        "MlpPolicy",
        "Pendulum-v1",
        learning_starts=10,
        batch_size=16,
        ent_coef="auto_0.5",
        policy_kwargs={"net_arch": [16]},
        reset_interval=40,
        seed=0,
    )
    seen: list[tuple[int, float, int]] = []
    original = FastSAC.train

    def train(self: FastSAC, gradient_steps: int, batch_size: int = 64) -> None:
        before = self._n_resets
        original(self, gradient_steps, batch_size)
        if self._n_resets != before:  # the call that reset: one update from fresh weights and Adam
            step = self.critic.optimizer.state[next(self.critic.parameters())]["step"]
            seen.append((self.num_timesteps, float(th.exp(self.log_ent_coef.detach())), int(step)))

    model.train = train.__get__(model)  # type: ignore[method-assign]
    model.learn(100)
    assert [s[0] for s in seen] == [40, 80] and model._n_resets == 2
    assert all(s[2] == 1 for s in seen)  # Adam started over: one step since the reset
    assert all(abs(s[1] - 0.5) < 0.01 for s in seen)  # one temperature step away from 0.5
    assert model.replay_buffer.size() == 100
    model.save(tmp_path / "r.zip")
    assert FastSAC.load(tmp_path / "r.zip")._n_resets == 2
    with pytest.raises(ValueError, match="reset_interval"):
        FastSAC("MlpPolicy", "Pendulum-v1", reset_interval=0)


def test_reset_sac_gives_fresh_weights() -> None:
    from sb3_uduc.resets import reset_sac

    model = _make(policy_kwargs={"critic_layer_norm": True})
    _train_both(model, copy.deepcopy(model), calls=[3], batch_size=32)
    before = {k: v.clone() for k, v in model.policy.state_dict().items()}
    reset_sac(model)
    after = model.policy.state_dict()
    weights = [k for k in before if k.endswith("weight") and "critic_target" not in k]
    assert weights and all(not th.equal(before[k], after[k]) for k in weights)
    for key, value in model.critic.state_dict().items():
        th.testing.assert_close(model.critic_target.state_dict()[key], value)
    assert len(model.critic.optimizer.state) == 0 and len(model.actor.optimizer.state) == 0
