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
