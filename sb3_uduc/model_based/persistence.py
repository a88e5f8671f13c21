"""Save and load of a model-based learner: the ensemble and its resume state, the synthetic buffer.

* ``save()`` writes SB3's zip plus ``ensemble.pth`` (members, targets, normalizer, log-variance bounds) and
  ``trainer.optimizer.pth``; the trainer's counters and the random states of the trainer and of the model
  rollouts travel in the zip's data, so a loaded model continues the same schedule;
* ``save_replay_buffer(path)`` writes SB3's file for the REAL buffer (the plain SB3 buffer under the mixed
  sampling, :meth:`~sb3_uduc.buffers.MixedSampling.real_buffer`) and, beside it, the synthetic buffer
  (:func:`synthetic_buffer_path`), so ``CheckpointCallback(save_replay_buffer=True)`` carries both;
  ``load_replay_buffer`` loads both and mixes them again;
* ``load()`` refuses, with one error naming the cause, a missing file, a file that is not a zip, a zip without
  an ensemble (saved by a model-free algorithm) and a zip of another learner (``TD3WithModel`` vs
  ``SACWithModel``).
"""

from __future__ import annotations

import io
import json
import pathlib
import zipfile
import zlib
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any, TypeVar

import torch as th
from stable_baselines3.common.save_util import load_from_pkl, save_to_pkl
from stable_baselines3.common.type_aliases import GymEnv

from sb3_uduc.buffers import MixedSampling, ModelReplayBuffer
from sb3_uduc.model_based.environment import env_id_of, make_env
from sb3_uduc.registry import LEARNERS

if TYPE_CHECKING:
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

    _Base = OffPolicyAlgorithm
else:
    _Base = object

__all__ = ["ModelPersistence", "check_saved_zip", "synthetic_buffer_path"]

SelfPersistence = TypeVar("SelfPersistence", bound="ModelPersistence")

#: Module of each known learner's policies -> (base algorithm, model-based class) for the load errors.
_POLICY_MODULES: dict[str, tuple[str, str]] = {
    lrn.policy_module: (lrn.label, lrn.model_based.partition(":")[2]) for lrn in LEARNERS.values()
}


def synthetic_buffer_path(replay_buffer_path: str | pathlib.Path) -> pathlib.Path:
    """Where ``save_replay_buffer`` of a model-based learner puts the synthetic buffer beside the real one.

    :param replay_buffer_path: path given for the real buffer (``.pkl`` is added when it has no suffix, as
        SB3 does)
    :return: ``<stem>_synthetic.pkl`` in the same folder (``rb.pkl`` -> ``rb_synthetic.pkl``)
    """
    path = pathlib.Path(replay_buffer_path)
    if path.suffix == "":
        path = path.with_suffix(".pkl")
    return path.with_name(f"{path.stem}_synthetic.pkl")


def _policy_module(archive: zipfile.ZipFile) -> str | None:
    try:
        data = json.loads(archive.read("data"))
    except (KeyError, ValueError):
        return None
    policy = data.get("policy_class")
    return policy.get("__module__") if isinstance(policy, dict) else None


def _damaged_member(archive: zipfile.ZipFile) -> tuple[str, str] | None:
    """The first member whose data cannot be read back (bad CRC, cut short), with the reason; ``None`` if none."""
    for info in archive.infolist():
        try:
            with archive.open(info) as member:
                while member.read(1 << 20):
                    pass
        except (zipfile.BadZipFile, zlib.error, EOFError, OSError) as exc:
            return info.filename, f"{type(exc).__name__}: {exc}"
    return None


def check_saved_zip(path: str | pathlib.Path | io.BufferedIOBase, cls: type) -> None:
    """One clear error for a missing file or a zip that ``cls`` cannot load.

    :param path: what was passed to ``cls.load``
    :param cls: the model-based learner class (its ``policy_aliases`` tell its own policy module)
    :raises FileNotFoundError: no such file (nor with ``.zip`` added)
    :raises ValueError: not a zip, a member that cannot be read back (named), no ``ensemble.pth`` (a
        model-free zip), or another learner's zip
    """
    if isinstance(path, (str, pathlib.Path)):
        given = pathlib.Path(path)
        found = given if given.is_file() else given.with_name(given.name + ".zip")
        if not found.is_file():
            raise FileNotFoundError(f"no saved model at {str(path)!r} (nor {found.name!r})")
        source: Any = found
    else:
        source = path
    try:
        position = source.tell() if not isinstance(source, pathlib.Path) else None
        with zipfile.ZipFile(source) as archive:
            names = set(archive.namelist())
            module = _policy_module(archive)
            damaged = _damaged_member(archive)
        if position is not None:
            source.seek(position)
    except zipfile.BadZipFile as exc:
        raise ValueError(f"{path!r} is not a saved model (not a zip file: {exc})") from None
    if damaged is not None:
        raise ValueError(
            f"{path!r}: its member {damaged[0]!r} is damaged ({damaged[1]}); the file was truncated or corrupted "
            "after it was written: save the model again or load an earlier copy (a checkpoint)"
        )
    name = cls.__name__
    own_module = cls.policy_aliases["MlpPolicy"].__module__  # type: ignore[attr-defined]
    base = _POLICY_MODULES.get(own_module, (name.removesuffix("WithModel"), name))[0]
    if "ensemble.pth" not in names:
        fast = " or sb3_uduc.FastSAC" if base == "SAC" else ""
        load = f"{base}.load / FastSAC.load" if base == "SAC" else f"{base}.load"
        raise ValueError(
            f"{path!r} holds no dynamics ensemble (no ensemble.pth): it was saved by a model-free algorithm "
            f"such as SB3's {base}{fast}. Load it with that class ({load}); "
            f"{name}.load needs a zip written by {name}.save"
        )
    if module in _POLICY_MODULES and module != own_module and own_module in _POLICY_MODULES:
        other_base, other = _POLICY_MODULES[module]
        raise ValueError(
            f"{path!r} was saved by {other} (a {other_base} policy), not by {name}: load it with {other}.load"
        )


class ModelPersistence(_Base):
    """Save/load of the model-based learners (see the module docstring); a base of the model-based mixin."""

    ensemble: Any
    trainer: Any
    model_env: Any
    synthetic_buffer: ModelReplayBuffer | None
    env_id: str | None
    _saved_rng_state: dict[str, Any] | None

    if TYPE_CHECKING:

        def _build_model_env(self) -> None:
            """Defined by :class:`~sb3_uduc.model_based.rollouts.ModelRollouts`."""

        def _mix_replay_buffer(self) -> MixedSampling:
            """Defined by :class:`~sb3_uduc.model_based.ModelBasedMixin`."""

    # ------------------------------------------------------------------ synthetic buffer
    def save_synthetic_buffer(self, path: str | pathlib.Path | io.BufferedIOBase) -> None:
        """Save the synthetic (model) buffer as a pickle, like SB3's ``save_replay_buffer`` does the real one.

        :param path: file path (``.pkl`` added when it has no suffix) or file-like object
        """
        assert self.synthetic_buffer is not None, "the model has no synthetic buffer"
        save_to_pkl(path, self.synthetic_buffer, self.verbose)

    def load_synthetic_buffer(self, path: str | pathlib.Path | io.BufferedIOBase) -> None:
        """Load a synthetic buffer saved with :meth:`save_synthetic_buffer` (or beside a replay buffer).

        :param path: file path or file-like object
        :raises TypeError: when the file does not hold a :class:`~sb3_uduc.buffers.ModelReplayBuffer`
        """
        buffer = load_from_pkl(path, self.verbose)
        if not isinstance(buffer, ModelReplayBuffer):
            raise TypeError(
                f"{path} does not hold a synthetic buffer (ModelReplayBuffer) but a {type(buffer).__name__}; "
                "a real replay buffer is loaded with load_replay_buffer()"
            )
        buffer.device = self.device
        self.synthetic_buffer = buffer
        if self.replay_buffer is not None:
            self._mix_replay_buffer()

    def save_replay_buffer(
        self, path: str | pathlib.Path | io.BufferedIOBase, synthetic: bool = True
    ) -> None:
        """Save the REAL replay buffer (exactly SB3's file) and, beside it, the synthetic buffer.

        The real buffer's file is SB3's pickle of the plain buffer class under the mixed sampling
        (:meth:`~sb3_uduc.buffers.MixedSampling.real_buffer`: a model-free algorithm loads it too). With a path,
        the synthetic buffer goes to :func:`synthetic_buffer_path` (``rb.pkl`` -> ``rb_synthetic.pkl``), so SB3's
        ``CheckpointCallback(save_replay_buffer=True)`` carries both and a resumed run trains on the same mixed
        batches instead of 100 % real data until the next model update.

        :param path: file path or file-like object (a file-like object gets the real buffer only; use
            :meth:`save_synthetic_buffer` for the other)
        :param synthetic: also save the synthetic buffer (when there is one)
        """
        buffer = self.replay_buffer
        assert buffer is not None, "The replay buffer is not defined"
        # SB3's save_replay_buffer is save_to_pkl(path, self.replay_buffer, verbose): here of the plain buffer
        save_to_pkl(path, buffer.real_buffer() if isinstance(buffer, MixedSampling) else buffer, self.verbose)
        if synthetic and self.synthetic_buffer is not None and isinstance(path, (str, pathlib.Path)):
            self.save_synthetic_buffer(synthetic_buffer_path(path))

    def load_replay_buffer(
        self,
        path: str | pathlib.Path | io.BufferedIOBase,
        truncate_last_traj: bool = True,
        synthetic: bool = True,
    ) -> None:
        """Load the real replay buffer (SB3's method) and, when a file sits beside it, the synthetic buffer; the
        loaded real buffer mixes with the synthetic one again (:func:`~sb3_uduc.buffers.as_mixed`).

        :param path: file path or file-like object of the real buffer
        :param truncate_last_traj: SB3's meaning (only for ``HerReplayBuffer``)
        :param synthetic: also load :func:`synthetic_buffer_path` when that file exists
        """
        if isinstance(path, (str, pathlib.Path)):
            given = pathlib.Path(path)
            if not given.exists() and not given.with_suffix(".pkl").exists():
                raise FileNotFoundError(f"replay buffer file not found: {path}")
        super().load_replay_buffer(path, truncate_last_traj=truncate_last_traj)
        if synthetic and isinstance(path, (str, pathlib.Path)):
            sibling = synthetic_buffer_path(path)
            if sibling.exists():
                self.load_synthetic_buffer(sibling)
        self._mix_replay_buffer()

    # ------------------------------------------------------------------ save / load
    # SB3's hooks of save(): the attributes kept out of the zip's data, and the torch state dicts saved as .pth
    def _excluded_save_params(self) -> list[str]:
        return [
            *super()._excluded_save_params(),
            "ensemble",
            "trainer",
            "synthetic_buffer",
            "model_env",
            "_obs_groups",
            "_fast_update_warned",
            "_slow_run_warned",
        ]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, variables = super()._get_torch_save_params()
        return [*state_dicts, "ensemble", "trainer.optimizer"], variables

    def _restore_rng_state(self) -> None:
        """After ``load()``: the trainer's counters and the random generators saved by :meth:`save`."""
        if self._saved_rng_state is None:
            return
        state, self._saved_rng_state = self._saved_rng_state, None
        self.trainer.num_updates = int(state["num_updates"])
        self.trainer.num_rounds = int(state["num_rounds"])
        self.trainer.generator.set_state(state["trainer_generator"])
        assert self.model_env is not None
        self.model_env.generator.set_state(state["rollout_generator"])

    def save(
        self,
        path: str | pathlib.Path | io.BufferedIOBase,
        exclude: Iterable[str] | None = None,
        include: Iterable[str] | None = None,
    ) -> None:
        """Save policy, critics, ensemble (with targets, normalizer, log-variance bounds), model optimizer and
        the trainer's counters and random state. The synthetic buffer is not saved (regenerated at the next
        model update); the real one is saved separately with :meth:`save_replay_buffer`.

        :param path: zip file path or file-like object
        :param exclude: extra attribute names not to save
        :param include: attribute names to save although excluded by default
        """
        assert self.trainer is not None and self.model_env is not None
        self._saved_rng_state = {
            "num_updates": self.trainer.num_updates,
            "num_rounds": self.trainer.num_rounds,
            "trainer_generator": self.trainer.generator.get_state(),
            "rollout_generator": self.model_env.generator.get_state(),
        }
        try:
            super().save(path, exclude=exclude, include=include)
        finally:
            self._saved_rng_state = None

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfPersistence],
        path: str | pathlib.Path | io.BufferedIOBase,
        env: GymEnv | str | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        **kwargs: Any,
    ) -> SelfPersistence:
        """Load a saved model; ``env`` may also be an env ID (e.g. a perturbed ``UDUC/...`` task).

        :param path: zip file path or file-like object
        :param env: env ID, env or VecEnv to attach (``None``: none; enough for ``predict``)
        :param device: torch device
        :param custom_objects: objects replacing saved ones (SB3's meaning)
        :param print_system_info: print the saved and current system info
        :param force_reset: reset the env before further training
        :param kwargs: attributes to change on the loaded model
        :return: the model
        """
        check_saved_zip(path, cls)
        env_id = env_id_of(env) if env is not None else None
        if isinstance(env, str):
            env = make_env(env)
        model = super().load(  # type: ignore[misc]
            path,
            env=env,
            device=device,
            custom_objects=custom_objects,
            print_system_info=print_system_info,
            force_reset=force_reset,
            **kwargs,
        )
        if env_id is not None and env_id != model.env_id:
            model.env_id = env_id
            state = model.model_env.generator.get_state() if model.model_env is not None else None
            model._build_model_env()
            if state is not None and model.model_env is not None:
                model.model_env.generator.set_state(state)
        return model
