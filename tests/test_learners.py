"""Model-based learning for every off-policy learner: TD3WithModel, TQCWithModel, CrossQWithModel.

The machinery is SACWithModel's (tests/test_sac_with_model.py, tests/test_resume.py); here: each learner learns
with mixed batches and a filling synthetic buffer, saves and loads its ensemble, has an explicit signature with
documented arguments, reads its own zoo YAML, and sb3-contrib stays optional.
"""

from __future__ import annotations

import copy
import importlib.util
import inspect
import subprocess
import sys
import zipfile

import numpy as np
import pytest
import torch as th
from test_sac_with_model import TINY
from tiny_settings import TINY_SWEEP_HYPERPARAMS

from sb3_uduc.buffers import MixedSampling, ModelReplayBuffer
from sb3_uduc.learners import LEARNERS, get_learner, make_model_free, model_free_defaults
from sb3_uduc.model_based import COMMON_MODEL_DEFAULTS, ModelBasedMixin, UnknownOptionError

HAS_CONTRIB = importlib.util.find_spec("sb3_contrib") is not None
needs_contrib = pytest.mark.skipif(not HAS_CONTRIB, reason="sb3-contrib is not installed ([contrib] extra)")


def _param(name: str):
    return pytest.param(name, marks=needs_contrib) if LEARNERS[name].contrib else name


ALL = [_param(n) for n in LEARNERS]
OTHERS = [_param(n) for n in LEARNERS if n != "sac"]


def _cls(name: str) -> type:
    return get_learner(name).model_based_class()


def _tiny(name: str, env_id: str = "Pendulum-v1", **kw):
    # a deep copy: SB3 adds keys to policy_kwargs in place, which another learner's policy would refuse
    return _cls(name)("MlpPolicy", env_id, **{**copy.deepcopy(TINY), "seed": 0, **kw})


# --------------------------------------------------------------------------------------- signatures


@pytest.mark.parametrize("name", ALL)
def test_signature_lists_the_base_arguments_and_the_model_options_with_their_defaults(name):
    cls = _cls(name)
    params = inspect.signature(cls.__init__).parameters
    base = {k: v for k, v in model_free_defaults(name).items() if k != "_init_setup_model"}
    for key, default in base.items():
        assert key in params and params[key].default == default, key
    for key, default in cls.model_defaults.items():
        assert params[key].default == default, key
    assert set(COMMON_MODEL_DEFAULTS) <= set(cls.model_defaults)
    assert params["zoo_variant"].default == "auto" and params["kwargs"].kind is inspect.Parameter.VAR_KEYWORD
    assert set(cls.valid_kwargs()) == {*base, *cls.model_defaults, "model_options", "zoo_variant", "zoo_conf"}
    assert cls.base_kwarg_names() == list(base)


@pytest.mark.parametrize("name", ALL)
def test_every_argument_has_one_param_line_and_a_schema_entry(name):
    from sb3_uduc.hyperparams.schema import HYPERPARAMETERS

    cls = _cls(name)
    doc = cls.__doc__
    for key in inspect.signature(cls.__init__).parameters:
        if key not in ("self", "_init_setup_model"):
            assert doc.count(f":param {key}:") == 1, key
    assert set(cls.valid_kwargs()) - set(HYPERPARAMETERS) == {"zoo_variant", "zoo_conf"}
    assert "model_loss" in str(inspect.signature(cls))


def test_sac_with_model_keeps_its_options_and_defaults():
    from sb3_uduc.sac_with_model import MODEL_DEFAULTS, SACWithModel, _sac_kwarg_names

    assert SACWithModel.valid_kwargs() == sorted(
        {*_sac_kwarg_names(), *MODEL_DEFAULTS, "model_options", "zoo_variant", "zoo_conf"}
    )
    assert MODEL_DEFAULTS == {
        **COMMON_MODEL_DEFAULTS,
        "ent_coef_lr": None,
        "fast_update": True,
        "actor_update_interval": 1,
        "reset_interval": None,
    }
    assert SACWithModel.__module__ == "sb3_uduc.learners.sac" and issubclass(SACWithModel, ModelBasedMixin)


@pytest.mark.parametrize("name", OTHERS)
def test_unknown_options_get_a_suggestion(name):
    cls = _cls(name)
    with pytest.raises(
        UnknownOptionError, match=rf"{cls.__name__} got unknown option\(s\) 'model_los' \(did you"
    ):
        cls("Pendulum-v1", model_los="nll")
    with pytest.raises(TypeError, match="positional"):
        cls("MlpPolicy", "Pendulum-v1", 1e-3)  # everything after env is keyword-only
    with pytest.raises(ValueError, match="needs an environment"):
        cls("MlpPolicy")


def test_zoo_defaults_apply_only_when_nothing_but_neutral_arguments_is_passed():
    from sb3_uduc.learners.td3 import TD3WithModel

    auto = TD3WithModel("Pendulum-v1", seed=1)
    assert auto.zoo_entry == "Pendulum-v1" and auto.ensemble_size == 3 and auto.n_timesteps == 2000
    # passing a value equal to the default still counts as passing it: no zoo defaults
    with pytest.warns(UserWarning, match=r"TD3WithModel.from_zoo\('Pendulum-v1', ...\) to merge"):
        manual = TD3WithModel("Pendulum-v1", learning_starts=100)
    assert manual.zoo_entry is None and manual.ensemble_size == 5

    class Sub(TD3WithModel):  # a subclass that forwards its arguments keeps the rule
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)

    assert Sub("Pendulum-v1", seed=0).zoo_entry == "Pendulum-v1"
    assert "_passed_arguments" not in vars(auto)  # a construction detail, never saved
    with pytest.raises(KeyError, match=r"zoo config variant .gpu.* in .*td3_with_model\.yml"):
        TD3WithModel("Pendulum-v1", zoo_variant="gpu")


# ------------------------------------------------------------------------------------ learning


@pytest.mark.parametrize("name", ALL)
def test_learns_with_mixed_batches_and_round_trips_the_ensemble(name, tmp_path):
    model = _tiny(name, real_ratio=0.25)
    model.learn(250)
    # model updates at steps 100 and 200, each 10 * 100 rollouts of length 2
    assert model._n_model_updates == 2 and model.synthetic_buffer.size() == 4000
    assert model.replay_buffer.size() == 250 and not isinstance(model.replay_buffer, ModelReplayBuffer)
    key = model.update_timing_key
    assert set(model.timings) == {"model_train_s", "rollout_s", key} and model.timings[key] > 0
    logged = model.logger.name_to_value
    assert "model/holdout_mse" in logged and f"time/{key}" in logged

    calls = {"real": 0, "syn": 0}
    # the real buffer's sample() mixes; its real draws are sample_real()
    assert isinstance(model.replay_buffer, MixedSampling)
    for which, buffer, method in (
        ("real", model.replay_buffer, "sample_real"),
        ("syn", model.synthetic_buffer, "sample"),
    ):
        original = getattr(buffer, method)

        def counted(n, env=None, _which=which, _original=original):
            calls[_which] += n
            return _original(n, env=env)

        setattr(buffer, method, counted)
    model.train(gradient_steps=3, batch_size=40)  # the learner's own train(), on mixed batches
    assert calls == {"real": 3 * 10, "syn": 3 * 30}
    del model.replay_buffer.sample_real, model.synthetic_buffer.sample

    path = tmp_path / "model.zip"
    model.save(path)
    assert {"ensemble.pth", "trainer.optimizer.pth"} <= set(zipfile.ZipFile(path).namelist())
    loaded = type(model).load(path, env="Pendulum-v1", device="cpu")
    obs = model.replay_buffer.observations[:32, 0]
    np.testing.assert_array_equal(
        model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0]
    )
    o, a = th.as_tensor(obs), th.as_tensor(model.replay_buffer.actions[:32, 0])
    for use_target in (False, True):
        p1 = model.ensemble.predict(
            o, a, member_idx=th.arange(32) % 3, use_target=use_target, deterministic=True
        )
        p2 = loaded.ensemble.predict(
            o, a, member_idx=th.arange(32) % 3, use_target=use_target, deterministic=True
        )
        th.testing.assert_close(p1, p2, rtol=0, atol=0)
    assert loaded.trainer.num_rounds == 2 and loaded._last_model_step == model._last_model_step
    model.save_replay_buffer(tmp_path / "rb.pkl")
    loaded.load_replay_buffer(tmp_path / "rb.pkl")
    assert loaded.synthetic_buffer.size() == 4000  # the synthetic buffer travelled with the real one
    loaded.learn(60, reset_num_timesteps=False)
    assert loaded._n_model_updates == 3


@pytest.mark.parametrize("name", OTHERS)
def test_cartpole_terminations_and_the_task_termination_fn(name):
    from sb3_uduc.envs.cartpole import cartpole_terminated

    model = _tiny(name, "UDUC/CartpoleBalance-v0", rollout_schedule=[1, 2, 3, 3], retain_epochs=1)
    model.learn(150)
    assert model._n_model_updates == 1 and model.model_env.termination_fn is cartpole_terminated
    assert model.synthetic_buffer.observations.shape[-1] == 4 and model.synthetic_buffer.size() > 0


def test_td3_with_model_explores_with_its_noise_and_is_seeded():
    from stable_baselines3.common.noise import NormalActionNoise

    from sb3_uduc.learners.td3 import TD3WithModel

    runs = []
    for _ in range(2):
        model = _tiny("td3", seed=3)
        model.learn(220)
        runs.append(model)
    a, b = runs
    for pa, pb in zip(a.policy.parameters(), b.policy.parameters(), strict=True):
        th.testing.assert_close(pa, pb, rtol=0, atol=0)
    np.testing.assert_array_equal(a.synthetic_buffer.actions, b.synthetic_buffer.actions)
    assert isinstance(a.action_noise, NormalActionNoise) and np.allclose(a.action_noise._sigma, 0.1)
    obs = th.as_tensor(a.replay_buffer.observations[:64, 0])
    noisy = a._rollout_actions(obs)
    assert not th.equal(noisy, a.policy._predict(obs)) and noisy.abs().max() <= 1.0
    quiet = TD3WithModel(
        "Pendulum-v1", zoo_variant=None, exploration_noise=None, policy_kwargs={"net_arch": [8]}
    )
    assert quiet.action_noise is None and th.equal(quiet._rollout_actions(obs), quiet.policy._predict(obs))
    with pytest.raises(ValueError, match="exploration_noise"):
        TD3WithModel("Pendulum-v1", exploration_noise=-1.0)


def test_load_errors_name_the_learner_that_saved_the_zip(tmp_path):
    from stable_baselines3 import TD3

    from sb3_uduc.learners.td3 import TD3WithModel
    from sb3_uduc.sac_with_model import SACWithModel

    model = _tiny("td3")
    model.save(tmp_path / "td3m.zip")
    with pytest.raises(
        ValueError, match=r"saved by TD3WithModel .*not by SACWithModel: load it with TD3WithModel"
    ):
        SACWithModel.load(tmp_path / "td3m.zip")
    TD3("MlpPolicy", "Pendulum-v1", policy_kwargs={"net_arch": [8]}, buffer_size=100).save(
        tmp_path / "td3.zip"
    )
    with pytest.raises(
        ValueError, match=r"holds no dynamics ensemble.*SB3's TD3\. Load it with that class \(TD3\.load\)"
    ):
        TD3WithModel.load(tmp_path / "td3.zip")


def test_model_free_td3_gets_the_exploration_noise_as_action_noise():
    from sb3_uduc.envs import make_env

    td3 = make_model_free("td3", "MlpPolicy", make_env("Pendulum-v1"), exploration_noise=0.2, ensemble_size=3)
    assert type(td3).__name__ == "TD3" and np.allclose(td3.action_noise._sigma, 0.2)


# --------------------------------------------------------------------------- zoo configs and CLIs


@pytest.mark.parametrize("name", ALL)
def test_each_learner_has_its_zoo_file_with_cpu_entries(name):
    from sb3_uduc.config import default_conf, list_zoo_entries, load_zoo_config

    learner = get_learner(name)
    path = default_conf(learner.zoo_name)
    assert path.name == f"{learner.zoo_name}.yml" and path.is_file()
    top = path.parents[2] / "zoo_configs" / path.name
    assert top.resolve() == path.resolve()  # the checkout's symlink
    entries = list_zoo_entries(algo=learner.zoo_name)
    assert {"UDUC/WalkerStand-v0@cpu", "UDUC/CartpoleBalance-v0@cpu", "Pendulum-v1"} <= set(entries)
    cls = learner.model_based_class()
    for key in entries:
        env_id, _, variant = key.partition("@")
        cfg = load_zoo_config(env_id, variant=variant or None, algo=learner.zoo_name)
        cls.check_kwargs({k: v for k, v in cfg.items() if k not in ("policy",)})
    cpu = load_zoo_config("UDUC/WalkerStand-v0", variant="cpu", algo=learner.zoo_name)
    sac = load_zoo_config("UDUC/WalkerStand-v0", variant="cpu")
    for key in COMMON_MODEL_DEFAULTS:  # the SAC CPU entry's model options
        assert cpu.get(key) == sac.get(key), key


def test_unknown_zoo_algo_lists_the_valid_ones():
    from sb3_uduc.config import default_conf

    with pytest.raises(ValueError, match="valid choices: sac_with_model, td3_with_model, tqc_with_model"):
        default_conf("ppo_with_model")


def _train_argv(tmp_path, algo: str, *extra: str) -> list[str]:
    argv = ["--env", "Pendulum-v1", "--algo", algo, "-n", "200", "--log-folder", str(tmp_path)]
    argv += [
        "--eval-episodes",
        "1",
        "--no-progress",
        "--save-freq",
        "0",
        "--hyperparams",
        "learning_starts=100",
    ]
    argv += ["policy_kwargs=dict(net_arch=[16])", "batch_size=32"]
    if algo.endswith("_with_model"):
        argv += ["model_max_epochs=2", "rollouts_per_step=5", "model_hidden=[16]"]
    return [*argv, *extra]


@pytest.mark.parametrize(
    "algo", ["td3_with_model", "td3", pytest.param("crossq_with_model", marks=needs_contrib)]
)
def test_train_cli_trains_every_learner(tmp_path, algo):
    import json

    from sb3_uduc.train.driver import main as train_main

    assert train_main(_train_argv(tmp_path, algo)) == 0
    run = tmp_path / algo / "Pendulum-v1_0"
    results = json.loads((run / "results.json").read_text())
    assert results["algo"] == algo and "eval_mean_return" in results
    learner = get_learner(algo.removesuffix("_with_model"))
    cls = learner.model_based_class() if algo.endswith("_with_model") else learner.model_free_class()
    model = cls.load(run / "model.zip")
    assert model.num_timesteps == 200
    if algo.endswith("_with_model"):
        assert model._n_model_updates == 2 and results["timings"][cls.update_timing_key] > 0


def test_train_cli_refuses_model_options_for_model_free_learners(tmp_path, capsys):
    from sb3_uduc.train.driver import main as train_main

    assert train_main(["--env", "Pendulum-v1", "--algo", "td3", "--model-loss", "nll"]) == 2
    assert (
        "--model-loss nll needs --algo td3_with_model (--algo td3 has no dynamics model)"
        in capsys.readouterr().err
    )
    argv = [
        "--env",
        "Pendulum-v1",
        "--algo",
        "td3",
        "--hyperparams",
        "ensemble_size=2",
        "--log-folder",
        str(tmp_path),
    ]
    assert train_main(argv) == 2
    assert (
        "does not take 'ensemble_size': TD3WithModel option(s), use --algo td3_with_model"
        in capsys.readouterr().err
    )


def test_rl_zoo3_launcher_uses_the_learners_zoo_file():
    from sb3_uduc import zoo
    from sb3_uduc.config import default_conf

    args, tmp = zoo.build_rl_zoo3_argv(["--algo", "td3_with_model", "--env", "Pendulum-v1"])
    assert tmp is None and args[args.index("--conf-file") + 1] == str(default_conf("td3_with_model"))


# ------------------------------------------------------------------------------------------ sweep


def test_every_list_of_learners_reads_the_one_registry():
    import sb3_uduc
    from sb3_uduc import learners, registry, zoo
    from sb3_uduc.evaluation.algorithms import ALGORITHMS
    from sb3_uduc.model_based.persistence import _POLICY_MODULES
    from sb3_uduc.train.arguments import ALGOS

    assert learners.LEARNERS is registry.LEARNERS and learners.get_learner is registry.get_learner
    assert (
        ALGOS
        == registry.ALGO_NAMES
        == tuple(n for lrn in LEARNERS.values() for n in (f"{lrn.name}_with_model", lrn.name))
    )
    assert zoo.MODEL_BASED_ALGOS == registry.ZOO_NAMES == tuple(lrn.zoo_name for lrn in LEARNERS.values())
    assert set(_POLICY_MODULES) == {lrn.policy_module for lrn in LEARNERS.values()}
    for lrn in LEARNERS.values():
        module, _, cls = lrn.model_based.partition(":")
        assert sb3_uduc._LAZY[cls] == module and _POLICY_MODULES[lrn.policy_module] == (lrn.label, cls)
        assert lrn.name in ALGORITHMS and ALGORITHMS[lrn.name].learner == lrn.name
        if lrn.available():
            assert lrn.model_based_class().zoo_name == lrn.zoo_name


def test_sweep_names_every_learner_and_loss():
    from sb3_uduc.evaluation.algorithms import ALGORITHMS, get_algorithm, validate_algorithms

    assert get_algorithm("sac-uduc").name == "uduc" and validate_algorithms(["sac-nll", "nll"]) == ["nll"]
    for learner in ("td3", "tqc", "crossq"):
        for loss in ("nll", "l2", "fdiv", "uduc"):
            spec = ALGORITHMS[f"{learner}-{loss}"]
            assert spec.model_based and spec.fixed_kwargs == {"model_loss": loss} and spec.learner == learner
        assert not ALGORITHMS[learner].model_based and ALGORITHMS[learner].fixed_kwargs == {
            "gradient_steps": 1
        }
    assert ALGORITHMS["tqc-uduc"].label == "MBPO-TQC+UDUC" and ALGORITHMS["td3-nll"].label == "MBPO-TD3"


def test_tiny_sweep_trains_and_evaluates_td3_uduc_and_td3(tmp_path):
    from pathlib import Path

    from sb3_uduc.evaluation.saved_models import detect_class
    from sb3_uduc.evaluation.sweep import run_sweep
    from sb3_uduc.evaluation.sweep_config import make_config

    cfg = make_config(
        "tiny",
        algos=("td3-uduc", "td3"),
        seeds=(0,),
        params=("pole_length",),
        zoo_variant="cpu",
        timesteps=200,
        hyperparams=TINY_SWEEP_HYPERPARAMS,
    )
    result = run_sweep(cfg, tmp_path, backend="serial", progress=False)
    assert result.complete, result.failed
    assert {r["algo"] for r in result.auc} == {"td3-uduc", "td3"}
    zips = {a: Path(tmp_path / "models" / f"{a}-seed0.zip") for a in ("td3-uduc", "td3")}
    assert detect_class(zips["td3-uduc"]) == "sb3_uduc.learners.td3:TD3WithModel"
    assert detect_class(zips["td3"]) == "stable_baselines3:TD3"


# --------------------------------------------------------------------------- sb3-contrib optional


def _python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=False
    )


def test_importing_the_package_does_not_import_sb3_contrib():
    code = (
        "import sys, sb3_uduc, sb3_uduc.train, sb3_uduc.config, sb3_uduc.evaluation.algorithms, "
        "sb3_uduc.evaluation.algorithm_hyperparams, sb3_uduc.evaluation.sweep, sb3_uduc.zoo\n"
        "sb3_uduc.SACWithModel, sb3_uduc.TD3WithModel\n"
        "assert 'sb3_contrib' not in sys.modules, 'sb3_contrib imported'\n"
    )
    result = _python(code)
    assert result.returncode == 0, result.stderr


def test_without_sb3_contrib_its_learners_name_the_extra():
    code = (
        "import sys\n"
        "sys.modules['sb3_contrib'] = None  # as if it were not installed\n"
        "import sb3_uduc\n"
        "from sb3_uduc.evaluation.algorithm_hyperparams import resolve_hyperparams\n"
        "from sb3_uduc.evaluation.algorithms import validate_algorithms\n"
        "resolve_hyperparams('uduc', 'UDUC/CartpoleBalance-v0', 'cpu', {'ensemble_size': 2})\n"
        "validate_algorithms(['tqc-uduc'])  # names are known; building needs the package\n"
        "for what in ('sb3_uduc.TQCWithModel', 'sb3_uduc.CrossQWithModel'):\n"
        "    try:\n"
        "        eval(what)\n"
        "    except ImportError as exc:\n"
        "        assert '[contrib]' in str(exc) and 'sb3-contrib' in str(exc), exc\n"
        "    else:\n"
        "        raise AssertionError(what)\n"
        "try:\n"
        "    resolve_hyperparams('tqc-uduc', 'UDUC/CartpoleBalance-v0', 'cpu')\n"
        "except ImportError as exc:\n"
        "    assert '[contrib]' in str(exc), exc\n"
        "else:\n"
        "    raise AssertionError('tqc-uduc')\n"
        "from sb3_uduc.train.driver import main\n"
        "assert main(['--env', 'Pendulum-v1', '--algo', 'tqc_with_model']) == 2\n"
    )
    result = _python(code)
    assert result.returncode == 0, result.stderr
    assert "TQCWithModel needs sb3-contrib (the optional [contrib] extra)" in result.stderr


def test_slow_run_warning_names_the_learner_and_its_cpu_entry(monkeypatch):
    from sb3_uduc import cpu
    from sb3_uduc.learners.td3 import TD3WithModel

    model = TD3WithModel("UDUC/WalkerStand-v0", buffer_size=1000, learning_starts=10)
    assert model._cpu_entry_call().startswith('TD3WithModel("UDUC/WalkerStand-v0", zoo_variant="cpu")')
    monkeypatch.setattr(cpu, "SLOW_RUN_WARNING_S", 0.0)
    with pytest.warns(
        UserWarning, match=r"TD3WithModel: on this CPU, learn\(1000\) .* for its TD3 updates alone"
    ):
        cpu.slow_run_warning(model, 1000, model._cpu_entry_call())
    if HAS_CONTRIB:  # TQC's critics return one quantile tensor, not a tuple
        assert cpu.estimate_update_seconds(_tiny("tqc").policy, 32) > 0


def test_the_callers_policy_kwargs_are_not_mutated():
    policy_kwargs = {"net_arch": [16]}
    _tiny("sac", policy_kwargs=policy_kwargs)
    assert policy_kwargs == {"net_arch": [16]}  # SB3's SAC adds use_sde to the dict it is given
    _tiny("td3", policy_kwargs=policy_kwargs)  # the same dict still suits TD3's policy
