"""What sb3-uduc relies on in Stable-Baselines3 beyond its public API: each test fails, naming it, when SB3 renames
or removes it, or changes the order of the env step it depends on.

The private names (a leading underscore) the package uses, and where (the comment at each use says why):

* algorithm hooks: ``_setup_model`` (every learner, ``FastSAC``), ``_excluded_save_params`` and
  ``_get_torch_save_params`` (``model_based.persistence``, ``FastSAC``), ``_update_learning_rate``
  (``model_based.core``, ``fast_sac``), the constructor argument ``_init_setup_model`` (``model_based.core``);
* algorithm attributes: ``_vec_normalize_env`` (``model_based.rollouts``, ``fast_sac``), ``_logger``
  (``model_based.rollouts``), ``_n_updates`` (``fast_sac``);
* policy methods: ``BasePolicy._predict`` (``model_based.rollouts``, ``learners.td3``),
  ``BaseModel._update_features_extractor`` (``policies``);
* callback hooks: ``BaseCallback._init_callback``, ``_on_training_start``, ``_on_step``
  (``callbacks.ModelRolloutCallback``, ``guards.CheckedCallbackList``) and the callback's view of
  ``collect_rollouts``' variables, ``self.locals`` (:data:`sb3_uduc.guards.ROLLOUT_LOCALS`);
* the order of an env step in ``collect_rollouts``: callbacks, then ``_store_transition``, then ``_on_step()``
  (the model schedule and the finiteness check run where they do because of it: docs/ARCHITECTURE.md).
"""

from __future__ import annotations

import inspect
import io

import numpy as np
import pytest
from stable_baselines3 import SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.buffers import NStepReplayBuffer, ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BaseModel, BasePolicy
from stable_baselines3.common.save_util import save_to_pkl
from stable_baselines3.common.type_aliases import ReplayBufferSamples

from sb3_uduc.guards import ROLLOUT_LOCALS


def _algorithms() -> list[type[OffPolicyAlgorithm]]:
    algos: list[type[OffPolicyAlgorithm]] = [SAC, TD3]
    try:
        from sb3_contrib import TQC, CrossQ
    except ImportError:  # the optional [contrib] extra
        return algos
    return [*algos, TQC, CrossQ]


def _parameters(fn: object) -> list[str]:
    return list(inspect.signature(fn).parameters)  # type: ignore[arg-type]


@pytest.mark.parametrize("algo", _algorithms(), ids=lambda a: a.__name__)
def test_algorithm_hooks_keep_their_names_and_signatures(algo):
    assert "_init_setup_model" in _parameters(algo.__init__), "BaseAlgorithm(_init_setup_model=...)"
    assert _parameters(algo._setup_model) == ["self"], "_setup_model()"
    assert _parameters(algo._excluded_save_params) == ["self"], "_excluded_save_params()"
    assert _parameters(algo._get_torch_save_params) == ["self"], "_get_torch_save_params()"
    assert _parameters(algo._update_learning_rate) == ["self", "optimizers"], (
        "_update_learning_rate(optimizers)"
    )
    assert _parameters(algo.train)[:3] == ["self", "gradient_steps", "batch_size"], (
        "train(gradient_steps, batch_size)"
    )


def test_algorithm_attributes_exist():
    model = SAC("MlpPolicy", "Pendulum-v1", policy_kwargs={"net_arch": [8]}, buffer_size=10)
    assert model._vec_normalize_env is None, "BaseAlgorithm._vec_normalize_env"
    assert model._n_updates == 0, "BaseAlgorithm._n_updates"
    assert getattr(model, "_logger", None) is None  # read with a default: unset until learn() or set_logger()
    model.learn(2)
    assert model._logger is model.logger, "BaseAlgorithm._logger behind the logger property"
    # the zip never holds the replay buffer: save_replay_buffer is the only way it is written
    assert "replay_buffer" in model._excluded_save_params()


def test_save_replay_buffer_is_a_pickle_of_the_buffer(tmp_path):
    """ModelPersistence.save_replay_buffer re-implements SB3's one line for the plain buffer under the mixing."""
    model = SAC(
        "MlpPolicy", "Pendulum-v1", policy_kwargs={"net_arch": [8]}, buffer_size=20, learning_starts=5
    )
    model.learn(8)
    model.save_replay_buffer(tmp_path / "rb.pkl")
    ours = io.BytesIO()
    save_to_pkl(ours, model.replay_buffer)
    assert (tmp_path / "rb.pkl").read_bytes() == ours.getvalue()


def test_policy_private_methods():
    assert _parameters(BasePolicy._predict) == ["self", "observation", "deterministic"], "BasePolicy._predict"
    assert _parameters(BaseModel._update_features_extractor) == ["self", "net_kwargs", "features_extractor"]


def test_replay_buffer_storage_and_samples():
    """The attributes the model fit, the rollouts' start states and the mixed buffer read and write."""
    params = _parameters(ReplayBuffer.__init__)
    assert params == [
        "self",
        "buffer_size",
        "observation_space",
        "action_space",
        "device",
        "n_envs",
        "optimize_memory_usage",
        "handle_timeout_termination",
    ]
    assert {"n_steps", "gamma"} <= set(_parameters(NStepReplayBuffer.__init__))
    model = SAC("MlpPolicy", "Pendulum-v1", policy_kwargs={"net_arch": [8]}, buffer_size=10)
    buffer = model.replay_buffer
    for name in (
        "observations",
        "next_observations",
        "actions",
        "rewards",
        "dones",
        "timeouts",
        "pos",
        "full",
        "buffer_size",
        "n_envs",
        "obs_shape",
        "action_dim",
        "optimize_memory_usage",
        "handle_timeout_termination",
        "device",
    ):
        assert hasattr(buffer, name), f"ReplayBuffer.{name}"
    assert "discounts" in ReplayBufferSamples._fields


def test_callback_hooks_are_called_by_the_public_methods():
    calls: list[str] = []

    class Recorder(BaseCallback):
        def _init_callback(self) -> None:
            calls.append("init")

        def _on_training_start(self) -> None:
            calls.append("start")

        def _on_step(self) -> bool:
            calls.append("step")
            return True

    SAC("MlpPolicy", "Pendulum-v1", policy_kwargs={"net_arch": [8]}, buffer_size=10).learn(
        2, callback=Recorder()
    )
    assert calls == ["init", "start", "step", "step"]
    assert "update_child_locals" in vars(CallbackList), "CallbackList passes self.locals on to its callbacks"


def test_an_env_step_runs_the_callbacks_then_stores_the_transition_then_on_step():
    """The model update (a callback) sees the rows before the step's transition; the finiteness check (the last
    of the callbacks) sees the step's variables under the names it reads, just before the row is stored."""
    events: list[tuple[str, int, int]] = []

    class Ordered(SAC):
        def _store_transition(self, replay_buffer, *args, **kwargs):
            events.append(("store", self.num_timesteps, replay_buffer.size()))
            super()._store_transition(replay_buffer, *args, **kwargs)

        def _on_step(self) -> None:
            events.append(("on_step", self.num_timesteps, self.replay_buffer.size()))
            super()._on_step()

    class Callback(BaseCallback):
        def _on_step(self) -> bool:
            missing = [key for key in ROLLOUT_LOCALS if key not in self.locals]
            assert not missing, f"collect_rollouts no longer has {missing} in a callback's self.locals"
            new_obs = self.locals["new_obs"]
            assert np.shape(new_obs) == (1, 3) and np.shape(self.locals["buffer_actions"]) == (1, 1)
            events.append(("callback", self.num_timesteps, self.model.replay_buffer.size()))
            return True

    model = Ordered(
        "MlpPolicy", "Pendulum-v1", policy_kwargs={"net_arch": [8]}, buffer_size=10, learning_starts=5
    )
    model.learn(2, callback=Callback())
    assert events == [
        ("callback", 1, 0),
        ("store", 1, 0),
        ("on_step", 1, 1),
        ("callback", 2, 1),
        ("store", 2, 1),
        ("on_step", 2, 2),
    ]


def test_a_callback_that_stops_training_stops_before_the_store():
    """CheckedCallbackList checks only when the callbacks let training go on, as SB3 stores only then."""
    stored: list[int] = []

    class Recorded(SAC):
        def _store_transition(self, replay_buffer, *args, **kwargs):
            stored.append(self.num_timesteps)
            super()._store_transition(replay_buffer, *args, **kwargs)

    class Stop(BaseCallback):
        def _on_step(self) -> bool:
            return self.num_timesteps < 3

    Recorded("MlpPolicy", "Pendulum-v1", policy_kwargs={"net_arch": [8]}, buffer_size=10).learn(
        10, callback=Stop()
    )
    assert stored == [1, 2]


def test_base_algorithm_learn_signature():
    """RealTransitionCheck.learn and ModelBasedMixin.learn pass these on by name."""
    expected = ["self", "total_timesteps", "callback", "log_interval", "tb_log_name", "reset_num_timesteps"]
    for cls in (BaseAlgorithm, OffPolicyAlgorithm, SAC):
        assert _parameters(cls.learn) == [*expected, "progress_bar"], cls.__name__
