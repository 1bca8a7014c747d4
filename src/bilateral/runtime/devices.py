"""Devices by name: what a configuration file or a command line selects."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from bilateral.errors import InputError
from bilateral.runtime.device import HapticDevice, SimulatedDevice
from bilateral.runtime.forcedimension import ForceDimensionDevice

DEVICES: dict[str, Callable[..., HapticDevice]] = {
    "simulated": SimulatedDevice,  # SimulatedDevice(system, "leader" | "follower", max_force=...)
    "forcedimension": ForceDimensionDevice,  # ForceDimensionDevice(index=None, max_force=...)
}


def open_device(name: str, *args: Any, **kwargs: Any) -> HapticDevice:
    """Open the device called ``name`` (see :data:`DEVICES`) with its own arguments."""
    try:
        factory = DEVICES[name]
    except KeyError:
        raise InputError("device", f"unknown device {name!r}; known: {sorted(DEVICES)}") from None
    return factory(*args, **kwargs)
