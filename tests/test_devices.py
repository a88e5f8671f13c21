"""``device="cuda"`` without CUDA: one warning naming both devices, and config.yml records the device."""

from __future__ import annotations

import warnings

import pytest
import torch
import yaml

from sb3_uduc.devices import DeviceFallbackWarning, resolve_device

no_cuda = pytest.mark.skipif(torch.cuda.is_available(), reason="CUDA is available: nothing falls back")


@no_cuda
def test_cuda_without_cuda_warns_naming_the_device_asked_and_the_one_used():
    with pytest.warns(
        DeviceFallbackWarning, match=r"--device='cuda' asked for, but CUDA is not available.*cpu"
    ):
        assert resolve_device("cuda", "--device") == torch.device("cpu")


@pytest.mark.parametrize("device", ["auto", "cpu", torch.device("cpu")])
def test_auto_and_available_devices_do_not_warn(device):
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeviceFallbackWarning)
        used = resolve_device(device)
    assert used.type in ("cpu", "cuda")


def test_a_string_that_is_no_device_is_one_clear_error():
    with pytest.raises(
        ValueError, match=r"--device='gpu' is not a torch device; valid: 'auto', 'cpu', 'cuda'"
    ):
        resolve_device("gpu", "--device")


@no_cuda
def test_model_based_learner_warns_once_and_runs_on_the_cpu():
    from test_sac_with_model import TINY

    from sb3_uduc import SACWithModel

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = SACWithModel("MlpPolicy", "Pendulum-v1", **{**TINY, "device": "cuda"})
    fallbacks = [w for w in caught if issubclass(w.category, DeviceFallbackWarning)]
    assert len(fallbacks) == 1 and "SACWithModel(device=...)='cuda'" in str(fallbacks[0].message)
    assert model.device == torch.device("cpu")


@no_cuda
@pytest.mark.parametrize("algo", ["sac_with_model", "sac"])
def test_train_device_cuda_warns_once_and_config_records_the_device_used(algo, tmp_path):
    from test_resume import _train_argv

    from sb3_uduc.train.driver import main as train_main

    argv = _train_argv(tmp_path, "--device", "cuda", "--algo", algo, "-n", "120", "--eval-episodes", "0")
    if algo == "sac":  # the model-free algorithm takes no model options
        argv = [a for a in argv if a.split("=")[0] not in ("model_max_epochs", "rollouts_per_step")]
        argv = [a for a in argv if a.split("=")[0] not in ("model_train_freq", "model_hidden")]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert train_main(argv) == 0
    fallbacks = [w for w in caught if issubclass(w.category, DeviceFallbackWarning)]
    assert len(fallbacks) == 1 and "--device='cuda'" in str(fallbacks[0].message)
    config = yaml.safe_load((tmp_path / algo / "Pendulum-v1_0" / "config.yml").read_text())
    assert config["device"] == "cpu"


def test_a_bad_device_or_model_error_leaves_no_run_folder(tmp_path, capsys):
    from test_resume import _train_argv

    from sb3_uduc.train.driver import main as train_main

    assert train_main(_train_argv(tmp_path, "--device", "gpu")) == 2
    assert "is not a torch device" in capsys.readouterr().err
    argv = _train_argv(tmp_path, "--hyperparams", "policy_kwargs=dict(net_arch=[16], no_such_option=1)")
    assert train_main(argv) == 2  # raised while the model is built, after the run folder was created
    assert "no_such_option" in capsys.readouterr().err
    assert not (tmp_path / "sac_with_model" / "Pendulum-v1_0").exists()
