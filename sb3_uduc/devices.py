"""The torch device a learner runs on: SB3's ``get_device``, with a warning where it falls back to the CPU.

SB3's :func:`~stable_baselines3.common.utils.get_device` turns ``"cuda"`` into ``"cpu"`` without a word on a
machine without CUDA, so ``SACWithModel(env, device="cuda")`` or ``train --device cuda`` would train on the CPU
silently. :func:`resolve_device` returns the same device and warns (:class:`DeviceFallbackWarning`) naming the
device asked for and the one used; ``"auto"`` (CUDA where available, else the CPU) never warns.
"""

from __future__ import annotations

import warnings
from typing import Any

__all__ = ["DeviceFallbackWarning", "resolve_device"]


class DeviceFallbackWarning(UserWarning):
    """The device asked for is not available here: the learner runs on another one (the CPU)."""


def resolve_device(device: Any, where: str = "device") -> Any:
    """The torch device SB3 will use for ``device``, warning once when it is not the device asked for.

    :param device: ``"auto"``, ``"cpu"``, ``"cuda"``, ``"cuda:N"``, ... or a ``torch.device``
    :param where: the option's name, for the messages (``"--device"``, ``"SACWithModel(device=...)"``)
    :return: the ``torch.device`` used (SB3's ``get_device(device)``)
    :raises ValueError: for a string torch does not read as a device (the message names the valid forms)
    """
    import torch
    from stable_baselines3.common.utils import get_device

    try:
        used = get_device(device)
        asked = None if device == "auto" else torch.device(device)
    except (RuntimeError, TypeError) as exc:
        raise ValueError(
            f"{where}={device!r} is not a torch device; valid: 'auto', 'cpu', 'cuda', 'cuda:N' or another torch "
            f"device type ({exc})"
        ) from None
    if asked is not None and asked.type != used.type:
        warnings.warn(
            f"{where}={device!r} asked for, but {asked.type.upper()} is not available on this machine: "
            f"running on {used} instead",
            DeviceFallbackWarning,
            stacklevel=3,
        )
    return used
