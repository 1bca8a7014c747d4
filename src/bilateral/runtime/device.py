"""A haptic device as a loop sees it, and the library's simulated robots as reference devices.

:class:`HapticDevice` is what a real-time loop needs of a device: ``read()`` the handle's state,
``command(forces)`` the force to render, its number of axes ``dof`` and ``limits``, ``close()``.
Forces are handle (task-space) forces in N, positions in m (rad for the 1-DoF joint), as in the
thesis' chapters 2 and 4; a device compensates its own gravity, as commercial haptic devices do.

The simulated devices advance in wall-clock time: every ``read`` first integrates the simulated
robot, under the last commanded force, up to the current time (in whole control periods), so a
loop that runs late sees a robot that moved on, exactly as a real device would.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from bilateral.control.impedance.vic import VICCommand
from bilateral.errors import BilateralError, InputError, NonFiniteError, ShapeError


class DeviceError(BilateralError):
    """The device cannot be opened, read or commanded."""


@dataclass(frozen=True, slots=True)
class DeviceState:
    """One reading: handle ``positions``, ``velocities`` and the ``forces`` last applied (dof,),
    ``timestamp`` [s] on the monotonic clock, and the measured ``external`` force (None without
    a force sensor)."""

    positions: np.ndarray
    velocities: np.ndarray
    forces: np.ndarray
    timestamp: float
    external: np.ndarray | None = None


@dataclass(frozen=True)
class DeviceLimits:
    """The largest force magnitude per axis [N] a device renders; commands beyond it are clipped."""

    max_force: np.ndarray


class HapticDevice(Protocol):
    dof: int
    limits: DeviceLimits

    def read(self) -> DeviceState: ...

    def command(self, forces: Any) -> None: ...

    def close(self) -> None: ...


def checked_forces(forces: Any, dof: int, limits: DeviceLimits) -> tuple[np.ndarray, bool]:
    """``forces`` as a finite (dof,) array clipped to the limits, and whether it was clipped."""
    f = np.asarray(forces, dtype=float).reshape(-1) if np.ndim(forces) else np.array([float(forces)])
    if f.shape != (dof,):
        raise ShapeError("forces", f"expected {dof} values, got shape {np.shape(forces)}")
    if not np.all(np.isfinite(f)):
        raise NonFiniteError("forces", "holds NaN or infinity; nothing was sent to the device")
    clipped = np.clip(f, -limits.max_force, limits.max_force)
    return clipped, bool(np.any(clipped != f))


class SimulatedDevice:
    """One robot of a simulated teleoperation system as a device, in wall-clock time.

    ``system``: a :class:`~bilateral.sim.teleop.TeleopSystem1DoF` (``robot`` 0 the leader, 1 the
    follower) or a :class:`~bilateral.sim.teleop3dof.TeleopSystem3DoF` (it simulates that robot
    only); the commanded force is the handle force (for the 3-DoF arm, ``tau = J' f + g_q``).
    """

    def __init__(self, system: Any, robot: str, max_force: float = 10.0) -> None:
        if robot not in ("leader", "follower"):
            raise InputError("robot", f"must be 'leader' or 'follower', got {robot!r}")
        self.system, self.robot = system, robot
        self.three_dof = hasattr(system, "only")
        if self.three_dof:
            system.only(robot)
        self.dof = 3 if self.three_dof else 1
        self.limits = DeviceLimits(np.full(self.dof, float(max_force)))
        self.Ts = float(system.Ts)
        self._force = np.zeros(self.dof)
        self._t0 = time.monotonic()
        self._periods = 0
        self._obs: Any = system.observe()
        self.n_clipped = 0
        self.closed = False

    def _catch_up(self) -> None:
        due = int((time.monotonic() - self._t0) / self.Ts)
        while self._periods < due:
            self.system.advance(self._held())
            self._periods += 1
            self._obs = self.system.observe()

    def _held(self) -> Any:
        f = self._force
        if not self.three_dof:
            return np.array([f[0], 0.0]) if self.robot == "leader" else np.array([0.0, f[0]])
        port = self._obs.leader if self.robot == "leader" else self._obs.follower
        tau = port.J.T @ f + port.g_q
        z = np.zeros(3)
        return VICCommand(f, z, tau, z) if self.robot == "leader" else VICCommand(z, f, z, tau)

    def read(self) -> DeviceState:
        if self.closed:
            raise DeviceError("the device is closed")
        self._catch_up()
        o = self._obs
        if self.three_dof:
            port = o.leader if self.robot == "leader" else o.follower
            ext = np.asarray(o.f_e, dtype=float) if self.robot == "follower" else None
            return DeviceState(port.x.copy(), port.xd.copy(), self._force.copy(), time.monotonic(), ext)
        i = 0 if self.robot == "leader" else 2
        ext = np.array([self.system.signals()["f_e_meas"]]) if self.robot == "follower" else None
        return DeviceState(o[i : i + 1].copy(), o[i + 1 : i + 2].copy(), self._force.copy(), time.monotonic(), ext)

    def command(self, forces: Any) -> None:
        if self.closed:
            raise DeviceError("the device is closed")
        self._catch_up()  # the old force was held until now
        self._force, clipped = checked_forces(forces, self.dof, self.limits)
        self.n_clipped += clipped

    def close(self) -> None:
        """Zero force, then no more reads or commands."""
        if not self.closed:
            self._catch_up()
            self._force = np.zeros(self.dof)
            self.closed = True
