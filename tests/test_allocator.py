"""Tests of the glibc malloc settings (:mod:`sb3_uduc.allocator`)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from sb3_uduc import allocator

GLIBC = allocator._glibc() is not None
needs_glibc = pytest.mark.skipif(not GLIBC, reason="the C library is not glibc")


class _FakeLibc:
    """Records ``mallopt`` calls (what :func:`allocator.tune_malloc` asks of glibc)."""

    def __init__(self, result: int = 1) -> None:
        self.calls: list[tuple[int, int]] = []
        self.result = result

    def mallopt(self, param: object, value: object) -> int:
        self.calls.append((param.value, value.value))  # type: ignore[attr-defined]
        return self.result


def test_tune_malloc_sets_the_three_glibc_thresholds(monkeypatch: pytest.MonkeyPatch) -> None:
    """The mallopt calls themselves (the page-fault effect is machine state: benchmarks/ensemble.py measures it)."""
    fake = _FakeLibc()
    monkeypatch.setattr(allocator, "_glibc", lambda: fake)
    assert allocator.tune_malloc(trim_threshold=1 << 30, mmap_threshold=1 << 25, top_pad=1 << 26)
    assert sorted(fake.calls) == sorted(
        [
            (allocator.M_TRIM_THRESHOLD, 1 << 30),
            (allocator.M_MMAP_THRESHOLD, 1 << 25),
            (allocator.M_TOP_PAD, 1 << 26),
        ]
    )
    # A mallopt that refuses (returns 0) is reported as not applied.
    monkeypatch.setattr(allocator, "_glibc", lambda: _FakeLibc(result=0))
    assert allocator.tune_malloc() is False
    # Not glibc: nothing is called, False.
    monkeypatch.setattr(allocator, "_glibc", lambda: None)
    assert allocator.tune_malloc() is False


@needs_glibc
def test_tune_malloc_runs_on_this_glibc_in_a_child_process() -> None:
    """Real glibc: the settings are accepted (in a child, so this test process keeps its allocator)."""
    code = "from sb3_uduc import allocator; print(allocator.tune_malloc(), allocator.applied_settings())"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.startswith("True {'trim_threshold': 1073741824"), out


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
