"""Tests of the glibc malloc settings (:mod:`sb3_uduc.allocator`)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from sb3_uduc import allocator

GLIBC = allocator._glibc() is not None
needs_glibc = pytest.mark.skipif(not GLIBC, reason="the C library is not glibc")

# A child process that runs ensemble training steps and prints the minor page faults per step.
_CHILD = """
import resource, sys, torch
from sb3_uduc import allocator
from sb3_uduc.dynamics import EnsembleTrainer, ProbabilisticEnsemble
if sys.argv[1] == "tuned":
    assert allocator.tune_malloc()
torch.set_num_threads(1)
ens = ProbabilisticEnsemble(24, 6, 5, device="cpu")
trainer = EnsembleTrainer(ens, loss="nll", seed=0)
x, y, w = torch.randn(256, 30), torch.randn(256, 25), torch.ones(5, 256)
for _ in range(5):
    trainer._step(x, y, w)
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(40):
    trainer._step(x, y, w)
print((resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / 40)
"""


def _faults_per_step(mode: str) -> float:
    out = subprocess.run([sys.executable, "-c", _CHILD, mode], capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


@needs_glibc
def test_tuned_malloc_stops_page_faults_in_training_steps() -> None:
    default, tuned = _faults_per_step("default"), _faults_per_step("tuned")
    # Measured here: ~200 minor faults per step with glibc's defaults, ~1 once tuned.
    assert default > 20, f"expected page faults with glibc's defaults, got {default:.1f} per step"
    assert tuned < default / 10, f"tuned malloc: {tuned:.1f} faults per step vs {default:.1f} by default"


@needs_glibc
def test_tune_malloc_reports_its_settings() -> None:
    assert allocator.tune_malloc(trim_threshold=1 << 29, top_pad=1 << 25)
    assert allocator.applied_settings() == {
        "trim_threshold": 1 << 29,
        "mmap_threshold": allocator.MAX_MMAP_THRESHOLD,
        "top_pad": 1 << 25,
    }


def test_tune_malloc_rejects_bad_values() -> None:
    with pytest.raises(ValueError, match="mmap_threshold must be an integer"):
        allocator.tune_malloc(mmap_threshold=1 << 30)
    with pytest.raises(ValueError, match="trim_threshold"):
        allocator.tune_malloc(trim_threshold=-1)


@pytest.mark.parametrize("value", ["0", "off", "False"])
def test_env_var_turns_it_off(monkeypatch: pytest.MonkeyPatch, value: str) -> None:
    monkeypatch.setenv(allocator.ENV_VAR, value)
    assert allocator.tune_malloc_from_env() is False


@needs_glibc
def test_env_var_default_is_on(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(allocator.ENV_VAR, raising=False)
    assert allocator.tune_malloc_from_env() is True
