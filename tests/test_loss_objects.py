"""The loss objects (NLL, L2, FDIV, UDUC): registry, settings checks, building from the flat options, trainers."""

from __future__ import annotations

import dataclasses
import math
from typing import Any, ClassVar

import numpy as np
import pytest
import torch

from sb3_uduc.control.physics_ensemble import CartpolePhysicsEnsemble
from sb3_uduc.control.physics_trainer import PhysicsEnsembleTrainer
from sb3_uduc.dynamics import (
    FALLBACK_REG_COEF,
    FDIV,
    L2,
    LOSS_NAMES,
    LOSSES,
    NLL,
    UDUC,
    EnsembleTrainer,
    Loss,
    LossSettingError,
    LossTerms,
    ProbabilisticEnsemble,
    build_loss,
    loss_class,
)
from sb3_uduc.dynamics.losses import LossModel, gaussian_nll
from sb3_uduc.dynamics.objective import flat_loss_options, split_loss_options
from sb3_uduc.envs import default_reg_coef
from sb3_uduc.experiments.cartpole.config import ModelSpec
from sb3_uduc.model_check.check import LossSetting


def _toy(n: int = 200, seed: int = 0) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    obs = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
    act = rng.uniform(-1, 1, (n, 1)).astype(np.float32)
    next_obs = (obs + 0.3 * np.sin(2 * obs) * act + 0.05 * rng.standard_normal((n, 2))).astype(np.float32)
    reward = (0.3 * obs[:, 0] + 0.05 * rng.standard_normal(n)).astype(np.float32)
    return obs, act, next_obs, reward


def _fit(loss: object, seed: int = 0, **kwargs: object) -> dict[str, torch.Tensor]:
    torch.manual_seed(seed)
    ens = ProbabilisticEnsemble(2, 1, ensemble_size=3, hidden_sizes=(8,), device="cpu")
    trainer = EnsembleTrainer(ens, loss=loss, batch_size=32, max_steps=12, seed=seed, **kwargs)  # type: ignore[arg-type]
    trainer.fit(*_toy())
    return ens.state_dict()


# ---------------------------------------------------------------------- registry
def test_registry_maps_the_names_to_the_classes() -> None:
    assert LOSS_NAMES == ("nll", "l2", "fdiv", "uduc") == tuple(LOSSES)
    assert [LOSSES[n] for n in LOSS_NAMES] == [NLL, L2, FDIV, UDUC]
    assert all(loss_class(n).name == n for n in LOSS_NAMES)
    with pytest.raises(ValueError, match=r"Unknown loss 'mse'; valid choices: nll, l2, fdiv, uduc"):
        loss_class("mse")


def test_default_coefficients_are_the_fallback_of_table5() -> None:
    assert {n: cls().coef for n, cls in LOSSES.items()} == FALLBACK_REG_COEF
    assert FALLBACK_REG_COEF == {"nll": 0.0, "l2": 1e-2, "fdiv": 1e-3, "uduc": 1e-3}


def test_objects_are_frozen_values_with_float_settings() -> None:
    loss = UDUC(coef=1, tau=np.float32(2.0))
    assert loss == UDUC(coef=1.0, tau=2.0) and hash(loss) == hash(UDUC(coef=1.0, tau=2.0))
    assert isinstance(loss.coef, float) and isinstance(loss.tau, float)
    with pytest.raises(dataclasses.FrozenInstanceError):
        loss.tau = 3.0  # type: ignore[misc]
    assert dataclasses.replace(loss, tau=3.0).tau == 3.0
    assert repr(FDIV()) == "FDIV(coef=0.001, reduction='mean', noise_scale=5.0, squash='tanh')"


# ---------------------------------------------------------------------- settings checks
@pytest.mark.parametrize(
    ("make", "field", "needle"),
    [
        (lambda: NLL(coef=0.1), "coef", "'nll' has no regularizer"),
        (lambda: L2(coef=-1.0), "coef", "l2 coef must be a finite number >= 0, got -1.0"),
        (lambda: UDUC(coef=math.nan), "coef", "finite number >= 0"),
        (lambda: UDUC(coef="0.1"), "coef", "finite number >= 0, got '0.1'"),
        (lambda: UDUC(tau=0.0), "tau", "uduc tau must be a finite number > 0"),
        (lambda: UDUC(self_regularization="yes"), "self_regularization", "True or False"),
        (lambda: L2(reduction="max"), "reduction", "unknown reduction 'max'; valid choices: mean, sum"),
        (lambda: FDIV(squash="clip"), "squash", "unknown FDIV squash 'clip'; valid choices: tanh, none"),
        (lambda: FDIV(noise_scale=-1.0), "noise_scale", "finite number >= 0"),
    ],
)
def test_settings_are_checked_with_the_valid_values(make, field: str, needle: str) -> None:
    with pytest.raises(LossSettingError) as err:
        make()
    assert err.value.field == field and needle in str(err.value)
    assert isinstance(err.value, ValueError)


def test_settings_are_keyword_only() -> None:
    with pytest.raises(TypeError):
        UDUC(0.1)  # type: ignore[misc]


# ---------------------------------------------------------------------- the flat options
def test_build_loss_from_the_flat_options() -> None:
    assert build_loss("uduc", reg_coef=0.01, uduc_tau=2.0, self_regularization=False) == UDUC(
        coef=0.01, tau=2.0, self_regularization=False
    )
    assert build_loss(
        "fdiv", reg_coef=0.1, fdiv_squash="none", nll_reduction="sum", fdiv_noise_scale=2
    ) == FDIV(coef=0.1, squash="none", reduction="sum", noise_scale=2.0)
    assert build_loss("nll") == NLL() and build_loss("nll", reg_coef=0) == NLL()
    # None is "not given"; another loss's options are ignored (a learner passes all of them)
    assert build_loss("l2", reg_coef=None, uduc_tau=3.0, fdiv_squash="none") == L2()
    assert build_loss() == UDUC()


def test_build_loss_reg_coef_mapping_and_table5() -> None:
    table = {"nll": 0.0, "l2": 0.1, "fdiv": 0.01, "uduc": 0.02}
    assert [build_loss(n, reg_coef=table).coef for n in LOSS_NAMES] == [0.0, 0.1, 0.01, 0.02]
    with pytest.raises(ValueError, match="reg_coef mapping has no entry for loss 'uduc'; it has: l2"):
        build_loss("uduc", reg_coef={"l2": 0.1})
    # a task's Table 5 value is the caller's to look up: the losses know no task
    assert build_loss("l2", reg_coef=default_reg_coef("walker_stand", "l2")).coef == 0.1
    assert build_loss("uduc", reg_coef=default_reg_coef("HumanoidWalk", "uduc")).coef == 1e-3
    with pytest.raises(ValueError, match="unknown loss option"):
        build_loss("uduc", task="walker_stand")


def test_build_loss_errors_name_the_flat_option() -> None:
    with pytest.raises(
        ValueError, match=r"^fdiv_squash: unknown FDIV squash 'clip'; valid choices: tanh, none"
    ):
        build_loss("fdiv", fdiv_squash="clip")
    with pytest.raises(ValueError, match=r"^uduc_tau: uduc tau must be a finite number > 0"):
        build_loss("uduc", uduc_tau=-1.0)
    with pytest.raises(ValueError, match=r"^reg_coef: 'nll' has no regularizer"):
        build_loss("nll", reg_coef=0.1)
    with pytest.raises(ValueError, match=r"^nll_reduction: .*valid choices: mean, sum"):
        build_loss("l2", nll_reduction="max")
    with pytest.raises(ValueError, match=r"unknown loss option\(s\) tau; valid: .*uduc_tau"):
        build_loss("uduc", tau=2.0)


def test_a_loss_object_passes_through_and_refuses_flat_options() -> None:
    loss = UDUC(coef=0.3)
    assert build_loss(loss) is loss and build_loss(loss, uduc_tau=None) is loss
    with pytest.raises(ValueError, match="give reg_coef, uduc_tau in it"):
        build_loss(loss, uduc_tau=2.0, reg_coef=0.1)


@pytest.mark.parametrize("loss", [NLL(reduction="sum"), L2(coef=0.2), FDIV(squash="none"), UDUC(tau=3.0)])
def test_options_build_the_loss_again(loss: Loss) -> None:
    options = loss.options()
    assert options["loss"] == loss.name and set(options) - {"loss"} <= flat_loss_options()
    assert build_loss(**options) == loss


def test_split_loss_options() -> None:
    options, rest = split_loss_options({"nll_reduction": "sum", "patience": 3, "task": "x", "loss": "l2"})
    # ``task`` is no loss option (the losses know no task): it stays with the trainer's other arguments
    assert options == {"nll_reduction": "sum"} and rest == {"patience": 3, "task": "x", "loss": "l2"}


# ---------------------------------------------------------------------- trainers
@pytest.mark.parametrize(
    ("flat", "loss"),
    [
        ({"loss": "nll"}, NLL()),
        ({"loss": "l2", "reg_coef": 0.05}, L2(coef=0.05)),
        (
            {"loss": "fdiv", "fdiv_squash": "none", "nll_reduction": "sum"},
            FDIV(squash="none", reduction="sum"),
        ),
        ({"loss": "uduc", "uduc_tau": 2.0, "reg_coef": 1.0}, UDUC(coef=1.0, tau=2.0)),
        ({"loss": "uduc", "bootstrap": "resample"}, UDUC()),
    ],
)
def test_trainer_with_a_loss_object_is_bit_identical_to_the_flat_options(flat: dict, loss: Loss) -> None:
    flat = dict(flat)
    extra = {k: flat.pop(k) for k in ("bootstrap",) if k in flat}
    a = _fit(flat.pop("loss"), **flat, **extra)
    b = _fit(loss, **extra)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_trainer_exposes_the_loss_and_refuses_mixed_settings() -> None:
    torch.manual_seed(0)
    ens = ProbabilisticEnsemble(2, 1, ensemble_size=2, hidden_sizes=(8,), device="cpu")
    trainer = EnsembleTrainer(ens, loss="fdiv", reg_coef=0.2, nll_reduction="sum")
    assert trainer.loss == FDIV(coef=0.2, reduction="sum")
    assert (trainer.loss_name, trainer.reg_coef, trainer.nll_reduction) == ("fdiv", 0.2, "sum")
    with pytest.raises(ValueError, match="give fdiv_squash in it"):
        EnsembleTrainer(ens, loss=FDIV(), fdiv_squash="none")


def test_physics_trainer_takes_the_same_loss_objects() -> None:
    rng = np.random.default_rng(0)
    obs = rng.normal(scale=0.1, size=(64, 4)).astype(np.float32)
    act = rng.uniform(-1, 1, size=(64, 1)).astype(np.float32)
    nxt = (obs + 0.01 * rng.standard_normal(obs.shape)).astype(np.float32)

    def fit(**kwargs: object) -> np.ndarray:
        ens = CartpolePhysicsEnsemble.random_init(3, seed=1)
        PhysicsEnsembleTrainer(ens, epochs=2, seed=2, **kwargs).fit(obs, act, nxt)  # type: ignore[arg-type]
        return ens.numpy_params()

    assert np.array_equal(fit(loss="uduc", uduc_tau=0.5), fit(loss=UDUC(coef=1.0, tau=0.5)))
    assert np.array_equal(fit(loss="nll", nll_reduction="sum"), fit(loss=NLL(reduction="sum")))
    assert PhysicsEnsembleTrainer(CartpolePhysicsEnsemble.random_init(3)).loss == UDUC(coef=1.0)
    with pytest.raises(ValueError, match="valid choices: nll, uduc"):
        PhysicsEnsembleTrainer(CartpolePhysicsEnsemble.random_init(3), loss=L2())
    # the cart-pole study passes its spec's loss object where it passed the flat options
    flat = PhysicsEnsembleTrainer(
        CartpolePhysicsEnsemble.random_init(3), uduc_tau=2.0, self_regularization=False, nll_reduction="sum"
    )
    assert ModelSpec("uduc", tau=2.0, self_regularization=False).loss("sum") == flat.loss
    assert ModelSpec("ensemble").loss() == NLL()


def test_both_trainers_run_the_shared_training_loop(monkeypatch: pytest.MonkeyPatch) -> None:
    from sb3_uduc.control import physics_trainer
    from sb3_uduc.dynamics import TrainableEnsemble, epoch_loop, trainer

    physics = CartpolePhysicsEnsemble.random_init(3, seed=1)
    neural = ProbabilisticEnsemble(2, 1, ensemble_size=2, hidden_sizes=(8,), device="cpu")
    assert isinstance(physics, TrainableEnsemble) and isinstance(neural, TrainableEnsemble)
    calls: list[int] = []
    run_epochs = epoch_loop.run_epochs

    def counting(*args: Any, **kwargs: Any) -> Any:
        calls.append(len(calls))
        return run_epochs(*args, **kwargs)

    monkeypatch.setattr(physics_trainer, "run_epochs", counting)
    monkeypatch.setattr(trainer, "run_epochs", counting)
    rng = np.random.default_rng(0)
    obs = rng.normal(scale=0.1, size=(40, 4)).astype(np.float32)
    act = rng.uniform(-1, 1, size=(40, 1)).astype(np.float32)
    info = PhysicsEnsembleTrainer(physics, epochs=2, batch_size=16, seed=0).fit(obs, act, obs)
    assert info["grad_steps"] == 6.0 and np.isfinite(info["train_loss"])
    EnsembleTrainer(neural, loss="nll", seed=0).fit(obs[:, :2], act, obs[:, :2], obs[:, 0], max_epochs=1)
    assert calls == [0, 1]


def test_model_check_setting_builds_the_loss_object() -> None:
    assert LossSetting("uduc", 0.1, uduc_tau=2.0).to_loss() == UDUC(coef=0.1, tau=2.0)
    assert LossSetting("l2", 1e-4, nll_reduction="sum").to_loss() == L2(coef=1e-4, reduction="sum")
    assert LossSetting("fdiv", 0.01).to_loss(fdiv_squash="none") == FDIV(coef=0.01, squash="none")
    assert LossSetting("nll").trainer_kwargs() == {"loss": NLL()}


# ---------------------------------------------------------------------- a new loss is one class
@dataclasses.dataclass(frozen=True, kw_only=True)
class _Huberish(Loss):
    """A made-up loss: the NLL plus ``coef`` times the mean squared mean (to test registration)."""

    name: ClassVar[str] = "huberish"
    coef: float = 0.5

    def terms(
        self, model: LossModel, inputs: torch.Tensor, target: torch.Tensor, generator: torch.Generator
    ) -> LossTerms:
        mean, logvar = model.member_predictions(inputs)
        per_row = gaussian_nll(mean, logvar, target, self.reduction)
        reg = mean.square().mean(dim=(1, 2))
        return LossTerms(per_row, per_row.detach(), self.coef * reg, reg.detach())


def test_a_registered_loss_works_by_name(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(LOSSES, "huberish", _Huberish)
    assert build_loss("huberish", reg_coef=0.25, uduc_tau=2.0) == _Huberish(coef=0.25)
    torch.manual_seed(0)
    ens = ProbabilisticEnsemble(2, 1, ensemble_size=2, hidden_sizes=(8,), device="cpu")
    info = EnsembleTrainer(ens, loss="huberish", batch_size=32, max_steps=3, seed=0).fit(*_toy())
    assert info["regularizer"] > 0 and math.isfinite(info["train_loss"])


def test_learner_builds_its_loss_from_the_flat_options_and_trainer_kwargs() -> None:
    from sb3_uduc.sac_with_model import SACWithModel

    small = {"ensemble_size": 2, "model_hidden": (8,), "buffer_size": 500, "zoo_variant": None}
    model = SACWithModel(
        "MlpPolicy",
        "Pendulum-v1",
        model_loss="uduc",
        reg_coef={"uduc": 0.2, "l2": 0.1},
        uduc_tau=2.0,
        trainer_kwargs={"nll_reduction": "sum", "patience": 3},
        **small,
    )
    assert model.trainer.loss == UDUC(coef=0.2, tau=2.0, reduction="sum") and model.trainer.patience == 3
    assert model.trainer_kwargs == {"nll_reduction": "sum", "patience": 3}  # the saved option is untouched
    own = FDIV(coef=0.3, squash="none")
    model = SACWithModel("MlpPolicy", "Pendulum-v1", model_loss="l2", trainer_kwargs={"loss": own}, **small)
    assert model.trainer.loss is own
