"""Shared pytest setup: headless MuJoCo rendering, one torch thread per test process, the devices to test on.

Tests that take the ``device`` fixture run once per device of :data:`DEVICES`: ``"cpu"``, plus ``"cuda"`` where
``torch.cuda.is_available()``. ``make test-gpu`` sets ``SB3_UDUC_REQUIRE_CUDA=1``: then those tests run on
``"cuda"`` only (``-m device``), and the run stops at once, with one line, on a machine without CUDA.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest
import torch

torch.set_num_threads(1)

#: Set (to anything but "" or "0") by ``make test-gpu``: the device tests run on CUDA only, which must exist.
REQUIRE_CUDA = os.environ.get("SB3_UDUC_REQUIRE_CUDA", "") not in ("", "0")
#: The devices the ``device`` fixture gives.
DEVICES: list[str] = ["cuda"] if REQUIRE_CUDA else ["cpu", *(["cuda"] if torch.cuda.is_available() else [])]


def pytest_configure(config: pytest.Config) -> None:
    if REQUIRE_CUDA and not torch.cuda.is_available():
        raise pytest.UsageError(
            f"SB3_UDUC_REQUIRE_CUDA is set (make test-gpu) but torch {torch.__version__} sees no CUDA device "
            f"(torch.version.cuda={torch.version.cuda}); run it on a machine with an NVIDIA GPU and a CUDA torch build"
        )


@pytest.fixture(params=DEVICES)
def device(request: pytest.FixtureRequest) -> str:
    """A torch device name the test runs on: every one of :data:`DEVICES`."""
    return str(request.param)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark the tests that take ``device`` with ``device`` (``make test-gpu`` selects them with ``-m device``)."""
    for item in items:
        if "device" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.device)
