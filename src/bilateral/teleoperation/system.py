"""A simulated teleoperation system with some of its robots on devices.

:class:`DeviceSystem` has the interface of a closed loop's plant (``observe``, ``advance``,
``signals``, ``Ts``, ``t``), so an experiment's closed loop, a paced ``bilateral run --realtime``
or one site of ``bilateral teleop`` runs unchanged with, say, a real leader device in place of
the simulated leader: each period the device is read (:class:`~bilateral.teleoperation.interfaces.DeviceReader`:
a bad reading or a silent device stops the run, naming it), its reading replaces that robot in
the simulated observation, the controller's command for that robot goes to the device by the
gravity rule, and the simulated robots get the rest. What is recorded of a device's robot is its
reading (and, for a simulated device, its own simulation's port force and energy).
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Mapping
from typing import Any

from bilateral.runtime.device import DeviceState, HapticDevice
from bilateral.runtime.devices import DeviceContext, open_device
from bilateral.sim.simulator import wrapped_time
from bilateral.sim.teleop3dof import TeleopSystem3DoF
from bilateral.teleoperation.interfaces import ROLES, DeviceReader, Interface, JointInterface, VICInterface
from bilateral.teleoperation.session import LEAD

__all__ = ["DeviceSystem", "on_devices"]


class DeviceSystem:
    """``system`` with the robots named in ``devices`` replaced by those devices.

    Parameters
    ----------
    system : object
        The simulated system (``observe``, ``advance``, ``signals``, ``Ts``, ``t``); for the 3-DoF
        arms it then simulates only the robots that are not on devices.
    devices : mapping of str to HapticDevice
        ``{"leader": device}``, ``{"follower": device}`` or both.
    interface : Interface
        The controller family's :class:`~bilateral.teleoperation.interfaces.Interface`.
    device_timeout_s : float
        How long a device may go without a fresh reading [s].
    """

    def __init__(
        self, system: Any, devices: Mapping[str, HapticDevice], interface: Interface, device_timeout_s: float = 0.05
    ) -> None:
        self.system, self.interface = system, interface
        self.roles = tuple(r for r in ROLES if r in devices)
        self.devices = {r: devices[r] for r in self.roles}
        self.readers = {r: DeviceReader(devices[r], r, device_timeout_s) for r in self.roles}
        self.Ts = system.Ts
        if hasattr(system, "only"):  # the 3-DoF arms: simulate only what is not on a device
            simulated = [r for r in ROLES if r not in self.roles]
            system.only(simulated[0] if len(simulated) == 1 else "none")
        self._states: dict[str, DeviceState] = {}
        self._started = False
        self._grid: float | None = None

    t = wrapped_time("system")
    """The simulated system's time [s] (settable)."""

    def new_loop(self) -> None:
        """A new closed loop (with its own schedule) starts on this system: a simulated device's
        world waits until its first command and then runs on the new loop's grid."""
        for dev in self.devices.values():
            pause = getattr(dev, "pause", None)
            if callable(pause):
                pause()
        self._started, self._grid = False, None

    def observe(self) -> Any:
        """The simulated observation with each device's robot from its reading."""
        if not self._started and self._grid is None:  # the time-outs count from the loop's first period
            self._grid = time.monotonic() - LEAD * self.Ts  # boundaries just before the loop's deadlines
            for r in self.roles:
                self.readers[r].restart()
        obs = self.system.observe()
        for r in self.roles:
            self._states[r] = state = self.readers[r].read()
            obs = self.interface.merge(obs, r, state)
        return obs

    def advance(self, u: Any) -> None:
        """Send each device its part of ``u``; the simulated robots advance under the rest."""
        forces = self.interface.forces(u)
        for r in self.roles:
            self.devices[r].command(forces[ROLES.index(r)])
        if not self._started:  # a simulated device's world starts with the first command, as the
            # simulated robots do (a leader site waits for the follower site's first command), on
            # the loop's grid of periods
            grid = time.monotonic() if self._grid is None else self._grid
            at = grid + math.floor((time.monotonic() - grid) / self.Ts) * self.Ts
            for r in self.roles:
                start = getattr(self.devices[r], "start", None)
                if callable(start):
                    start(at)
            self._started = True
        self.system.advance(self.interface.rest(u, self.roles))

    def signals(self) -> dict[str, Any]:
        """The simulated system's signals with each device's robot recorded from its device."""
        out = dict(self.system.signals())
        for r in self.roles:
            dev = self.devices[r]
            truth = dev.system.signals() if hasattr(dev, "system") else None  # a simulated device
            out = self.interface.merge_signals(out, r, self._states[r], truth)
        return out

    def safe(self) -> None:
        """Each device its safe command (no force at its handle), each tried even if another fails."""
        last = {r: self.readers[r].last for r in self.roles}
        forces = self.interface.safe(last.get("leader"), last.get("follower"))
        for r in self.roles:
            try:
                self.devices[r].command(forces[ROLES.index(r)])
            except Exception:  # noqa: BLE001 - the other devices must still get theirs
                pass

    def close(self) -> None:
        """The safe command, then every device closed."""
        self.safe()
        for dev in self.devices.values():
            try:
                dev.close()
            except Exception:  # noqa: BLE001 - close every device
                pass

    def info(self) -> dict[str, dict[str, str]]:
        """Each device's :class:`~bilateral.runtime.device.DeviceInfo` as a dict, by role."""
        return {r: d.info.summary() for r, d in self.devices.items() if hasattr(d, "info")}


def on_devices(system: Any, specs: Mapping[str, str], device_timeout_s: float = 0.05) -> DeviceSystem:
    """Open the devices ``specs`` (``{"leader": "forcedimension:0"}``, names of
    :mod:`~bilateral.runtime.devices`) and put them in place of ``system``'s robots.

    Parameters
    ----------
    system : TeleopSystem1DoF or TeleopSystem3DoF
        The simulated system, at its initial state (a simulated device, ``sim:device``, takes a
        copy of it).
    specs : mapping of str to str
        Role to device name.
    device_timeout_s : float
        How long a device may go without a fresh reading [s].

    Raises
    ------
    InputError
        Naming ``--device`` (unknown name, wrong axes, missing SDK); the devices already opened
        are closed.
    """
    three_dof = isinstance(system, TeleopSystem3DoF)
    opened: dict[str, Any] = {}
    try:
        for role, spec in specs.items():
            ctx = DeviceContext(role=role, dof=3 if three_dof else 1, system=copy.deepcopy(system))
            opened[role] = open_device(spec, ctx)
        interface: Any = VICInterface(opened.get("leader"), opened.get("follower")) if three_dof else JointInterface()
    except BaseException:
        for dev in opened.values():
            dev.close()
        raise
    return DeviceSystem(system, opened, interface, device_timeout_s)
