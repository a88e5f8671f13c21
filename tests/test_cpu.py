"""CPU defaults: one torch thread inside learn() (restored after), the slow-run warning, the progress bar."""

from __future__ import annotations

import warnings

import pytest
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback
from test_sac_with_model import _tiny

from sb3_uduc import cpu
from sb3_uduc.fast_sac.fast_sac import FastSAC
from sb3_uduc.sac_with_model import SACWithModel


class Threads(BaseCallback):
    def __init__(self) -> None:
        super().__init__()
        self.seen: set[int] = set()

    def _on_step(self) -> bool:
        self.seen.add(th.get_num_threads())
        return True


@pytest.fixture
def two_threads():
    before = th.get_num_threads()
    th.set_num_threads(2)
    yield
    th.set_num_threads(before)


def test_resolve_threads():
    assert cpu.resolve_threads("auto", "cpu") == 1
    assert cpu.resolve_threads("auto", "cuda") is None
    assert cpu.resolve_threads(None, "cpu") is None and cpu.resolve_threads(3, "cpu") == 3
    for bad in (0, -1, True, "two", 1.5):
        with pytest.raises(ValueError, match="n_threads must be 'auto', None or an int >= 1"):
            cpu.resolve_threads(bad, "cpu")


def test_torch_threads_restores_even_after_an_error(two_threads):
    with pytest.raises(RuntimeError), cpu.torch_threads(1):
        assert th.get_num_threads() == 1
        raise RuntimeError
    assert th.get_num_threads() == 2


@pytest.mark.parametrize(
    "make",
    [
        lambda **kw: _tiny(**kw),
        lambda **kw: FastSAC(
            "MlpPolicy",
            "Pendulum-v1",
            learning_starts=20,
            batch_size=8,
            policy_kwargs={"net_arch": [8]},
            **kw,
        ),
    ],
)
def test_learn_runs_with_one_thread_on_cpu_and_restores(two_threads, make):
    cb = Threads()
    make().learn(120, callback=cb)
    assert cb.seen == {1} and th.get_num_threads() == 2
    cb = Threads()
    make(n_threads=None).learn(30, callback=cb)
    assert cb.seen == {2}


def test_invalid_n_threads_is_refused_at_construction():
    with pytest.raises(ValueError, match="n_threads"):
        _tiny(n_threads=0)
    with pytest.raises(ValueError, match="n_threads"):
        FastSAC("MlpPolicy", "Pendulum-v1", n_threads="many")


def test_slow_run_warning_names_the_cpu_entry(monkeypatch):
    model = SACWithModel("UDUC/WalkerStand-v0", zoo_variant="paper", buffer_size=1000, learning_starts=10)
    monkeypatch.setattr(cpu, "SLOW_RUN_WARNING_S", 0.0)
    with pytest.warns(
        UserWarning, match=r"learn\(1000\) is estimated to take about .* ms each, measured"
    ) as rec:
        text = cpu.slow_run_warning(model, 1000, model._cpu_entry_call())
    assert len(rec) == 1 and 'SACWithModel("UDUC/WalkerStand-v0", zoo_variant="cpu")' in text
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert cpu.slow_run_warning(model, 1000, None) is None  # once per model


def test_no_warning_below_the_threshold_and_none_for_the_cpu_entry(monkeypatch):
    model = SACWithModel("UDUC/CartpoleBalance-v0", zoo_variant="cpu")
    assert model._cpu_entry_call() is None  # it IS the CPU entry
    monkeypatch.setattr(cpu, "SLOW_RUN_WARNING_S", float("inf"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert cpu.slow_run_warning(model, 10**6, None) is None


def test_estimate_grows_with_the_network():
    small = SAC("MlpPolicy", "Pendulum-v1", policy_kwargs={"net_arch": [8]}, buffer_size=10)
    big = SAC("MlpPolicy", "Pendulum-v1", policy_kwargs={"net_arch": [512, 512, 512]}, buffer_size=10)
    # 512^2 * 3 layers vs 8: ~3 orders of magnitude more work per pass, far beyond timing noise
    assert cpu.estimate_update_seconds(big.policy, 256) > 3 * cpu.estimate_update_seconds(small.policy, 256)


def test_progress_bar_default_follows_the_zoo_entry(monkeypatch):
    seen = []

    def fake_learn(
        self,
        total_timesteps,
        callback=None,
        log_interval=4,
        tb_log_name="",
        reset_num_timesteps=True,
        progress_bar=False,
    ):
        seen.append(progress_bar)
        return self

    monkeypatch.setattr(SAC, "learn", fake_learn)
    zoo = SACWithModel("UDUC/CartpoleBalance-v0", zoo_variant="cpu")
    assert zoo.zoo_entry == "UDUC/CartpoleBalance-v0@cpu"
    zoo.learn(10)
    zoo.learn(10, progress_bar=False)
    plain = _tiny()
    assert plain.zoo_entry is None
    plain.learn(10)
    assert seen == [True, False, False]


def test_estimate_copes_with_an_actor_left_in_the_autograd_graph():
    """After a gradient step, an SB3 actor holds a Normal of non-leaf tensors (CrossQ's delayed actor update is
    the last thing its train() does): copy.deepcopy refuses those, and a second learn() crashed in the
    slow-run estimate. The copy goes without the distribution; the actor keeps it."""
    model = SAC("MlpPolicy", "Pendulum-v1", policy_kwargs={"net_arch": [8]}, buffer_size=10)
    obs = th.randn(4, 3)
    model.actor.action_log_prob(obs)  # with grad, as in a training step
    dist = model.actor.action_dist.distribution
    assert not dist.loc.is_leaf
    with pytest.raises(RuntimeError, match="graph leaves"):
        import copy

        copy.deepcopy(model.actor)
    assert cpu.estimate_update_seconds(model.policy, 16) > 0
    assert model.actor.action_dist.distribution is dist  # left as it was
    copied = cpu.copy_for_timing(model.actor)
    assert copied is not model.actor and copied.action_dist is not model.actor.action_dist
    assert copied.action_dist.distribution is None and copied.action_dist.gaussian_actions is None
    assert model.actor.action_dist.gaussian_actions is not None
    params = dict(model.actor.named_parameters())
    for name, p in copied.named_parameters():  # equal weights, not shared
        assert th.equal(p, params[name]) and p.data_ptr() != params[name].data_ptr()


def test_crossq_with_model_learns_twice():
    pytest.importorskip("sb3_contrib")
    from sb3_uduc.learners import get_learner

    cls = get_learner("crossq").model_based_class()
    kw = {
        "gradient_steps": 3,  # CrossQ's policy_delay: the last step of every train() updates the actor
        "learning_starts": 50,
        "batch_size": 32,
        "policy_kwargs": {"net_arch": [16, 16]},
        "model_train_freq": 50,
        "rollouts_per_step": 5,
        "model_hidden": [16, 16],
        "ensemble_size": 2,
        "epoch_length": 100,
        "rollout_schedule": [1, 2, 1, 1],
    }
    model = cls("MlpPolicy", "Pendulum-v1", seed=0, zoo_variant=None, **kw)
    model.learn(120)
    model.learn(30, reset_num_timesteps=False)
    assert model.num_timesteps == 150
