"""The base algorithm's arguments with model-based training: each works or is refused.

One test per argument family of the table in docs/learners.md ("Arguments of the base algorithm"): n-step
returns, the replay buffer (class, kwargs, memory optimization), gSDE, the training schedule (``train_freq`` in
episodes, ``gradient_steps=-1``), ``action_noise``, the policy type, ``stats_window_size``; and the table names
every argument of every learner's signature.
"""

from __future__ import annotations

import pathlib
import re

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.buffers import DictReplayBuffer, NStepReplayBuffer, ReplayBuffer
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.her import HerReplayBuffer
from test_learners import ALL, _cls
from test_sac_with_model import TINY

from sb3_uduc.buffers import MixedNStepReplayBuffer, ModelReplayBuffer, as_mixed

DOC = pathlib.Path(__file__).resolve().parents[1] / "docs" / "learners.md"


def _model(name: str, policy: object = "MlpPolicy", **kw: object):
    return _cls(name)(policy, "Pendulum-v1", **{**TINY, "seed": 0, **kw})


# --------------------------------------------------------------------------- n-step returns
def test_n_step_real_rows_keep_their_discounts_and_synthetic_rows_get_gamma():
    gamma, n = 0.9, 3
    obs_space = _model("sac", _init_setup_model=False).observation_space
    act_space = _model("sac", _init_setup_model=False).action_space
    real = NStepReplayBuffer(50, obs_space, act_space, device="cpu", n_steps=n, gamma=gamma)
    for t in range(40):  # one episode that ends at t = 19 (a termination), then another
        done = t == 19
        real.add(np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 1)), np.ones(1), np.array([done]), [{}])
    syn = ModelReplayBuffer(50, obs_space, act_space, device="cpu")
    syn.add_batch(*(np.zeros((20, 3)),) * 2, np.zeros((20, 1)), np.ones(20), np.zeros(20))
    mixed = as_mixed(real)
    assert isinstance(mixed, MixedNStepReplayBuffer)
    mixed.set_mixing(syn, real_ratio=0.5, gamma=gamma)
    batch = mixed.sample(400)
    assert batch.discounts is not None and batch.discounts.shape == (400, 1)
    real_disc, syn_disc = batch.discounts[:200].flatten(), batch.discounts[200:].flatten()
    th.testing.assert_close(syn_disc, th.full((200,), gamma))
    allowed = th.tensor([gamma**k for k in range(1, n + 1)])
    assert th.isclose(real_disc[:, None], allowed[None]).any(dim=1).all()  # k-step targets, k <= n
    assert (real_disc < gamma - 1e-6).any()
    mixed.set_mixing(syn, real_ratio=0.5)
    with pytest.raises(ValueError, match="cannot mix n-step samples"):
        mixed.sample(64)  # without gamma the rows cannot be joined


@pytest.mark.parametrize("name", ALL)
def test_n_steps_trains_with_mixed_batches(name):
    model = _model(name, n_steps=3)
    model.learn(150)
    assert isinstance(model.replay_buffer, MixedNStepReplayBuffer) and model.replay_buffer.n_steps == 3
    assert model.replay_buffer_class is NStepReplayBuffer  # SB3's choice, as its zip records it
    assert model._n_model_updates == 1 and model.synthetic_buffer.size() > 0


def test_n_steps_through_replay_buffer_kwargs_trains():
    kwargs = {"n_steps": 2, "gamma": 0.99}
    model = _model("sac", replay_buffer_class=NStepReplayBuffer, replay_buffer_kwargs=kwargs)
    model.learn(150)
    assert model.synthetic_buffer.size() > 0


# --------------------------------------------------------------------------- replay buffer
REFUSED_BUFFERS = [
    ({"optimize_memory_usage": True}, "optimize_memory_usage=True"),
    (
        {"optimize_memory_usage": True, "replay_buffer_kwargs": {"handle_timeout_termination": False}},
        "optimize_memory_usage=True",
    ),
    ({"replay_buffer_class": DictReplayBuffer}, "replay_buffer_class=DictReplayBuffer"),
    ({"replay_buffer_class": HerReplayBuffer}, "replay_buffer_class=HerReplayBuffer"),
    ({"replay_buffer_class": dict}, "replay_buffer_class=dict"),
]


@pytest.mark.parametrize("name", ALL)
@pytest.mark.parametrize(("kwargs", "named"), REFUSED_BUFFERS)
def test_unsupported_replay_buffers_are_refused_at_construction(name, kwargs, named):
    with pytest.raises(ValueError, match=re.escape(named)) as err:
        _model(name, **kwargs)
    assert "\n" not in str(err.value) and "does not support" in str(err.value)


def test_plain_buffer_class_and_no_timeout_handling_train():
    model = _model(
        "sac", replay_buffer_class=ReplayBuffer, replay_buffer_kwargs={"handle_timeout_termination": False}
    )
    model.learn(150)
    assert not model.replay_buffer.handle_timeout_termination and model.synthetic_buffer.size() > 0


class Mine(ReplayBuffer):
    """A user's ReplayBuffer subclass (module level: a pickle names it)."""


def test_another_replay_buffer_subclass_trains_and_saves_as_itself(tmp_path):
    import pickle

    model = _model("sac", replay_buffer_class=Mine)
    model.learn(150)
    assert isinstance(model.replay_buffer, Mine) and type(model.replay_buffer).__name__ == "MixedMine"
    assert (
        model.replay_buffer.synthetic_buffer is model.synthetic_buffer and model.synthetic_buffer.size() > 0
    )
    model.save_replay_buffer(tmp_path / "rb.pkl")
    assert type(pickle.loads((tmp_path / "rb.pkl").read_bytes())) is Mine


# --------------------------------------------------------------------------- policy types
@pytest.mark.parametrize("name", ALL)
def test_image_and_dict_policies_are_refused_at_construction(name):
    for alias in ("CnnPolicy", "MultiInputPolicy"):
        if alias not in _cls(name).policy_aliases:  # CrossQ has neither: SB3's own one-line error
            with pytest.raises(ValueError, match=f"Policy {alias} unknown"):
                _model(name, alias)
            continue
        with pytest.raises(ValueError, match=f"does not support {alias}.*valid policies") as err:
            _model(name, alias)
        assert "\n" not in str(err.value)
        with pytest.raises(ValueError, match=f"does not support {alias}"):  # a subclass of it too
            _model(name, type("Mine", (_cls(name).policy_aliases[alias],), {}))


def test_a_policy_subclass_trains():
    base = _cls("sac").policy_aliases["MlpPolicy"]
    model = _model("sac", type("MyPolicy", (base,), {}))
    model.learn(120)
    assert type(model.policy).__name__ == "MyPolicy"


# --------------------------------------------------------------------------- exploration
@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # SAC's fast update falls back to SB3's for gSDE
@pytest.mark.parametrize("name", [n for n in ALL if n != "td3"])  # TD3 has no gSDE
def test_gsde_trains(name):
    model = _model(name, use_sde=True, sde_sample_freq=4, use_sde_at_warmup=True)
    model.learn(150)
    assert model.use_sde and model.synthetic_buffer.size() > 0


def test_action_noise_is_used_in_the_env():
    noise = NormalActionNoise(np.zeros(1), np.full(1, 0.3))
    model = _model("sac", action_noise=noise)
    model.learn(150)
    assert model.action_noise is noise and model.synthetic_buffer.size() > 0


# --------------------------------------------------------------------------- training schedule
def test_train_freq_in_episodes_and_all_gradient_steps():
    model = _model("sac", train_freq=(1, "episode"), gradient_steps=-1)
    model.learn(150)  # SB3 finishes the 200-step episode; model updates still every 100 env steps
    assert model.num_timesteps == 200 and model._n_model_updates == 2
    assert model.synthetic_buffer.size() > 0 and model.timings["sac_train_s"] > 0


def test_stats_window_size():
    model = _model("sac", stats_window_size=3)
    model.learn(120)
    assert model.ep_info_buffer.maxlen == 3


# --------------------------------------------------------------------------- the table is complete
@pytest.mark.parametrize("name", ALL)
def test_the_arguments_table_names_every_base_argument(name):
    text = DOC.read_text()
    table = text.split("<!-- ARGUMENTS -->")[1].split("<!-- /ARGUMENTS -->")[0]
    listed = set(re.findall(r"`(\w+)`", table))
    missing = [arg for arg in ["policy", *_cls(name).base_kwarg_names()] if arg not in listed]
    assert not missing, f"docs/learners.md's argument table lacks {missing}"
