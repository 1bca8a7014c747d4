"""``ch4-vic`` and ``ch4-delay`` on two sites (``bilateral teleop``): the leader's task-space terms
(appendix A) travel with its state; with a channel scheme, each site runs its half of
:mod:`bilateral.teleoperation.delay` on the real link."""

from __future__ import annotations

from typing import Any

import numpy as np

from bilateral.control.impedance.layer import RobotPortObserver, SampleInterval
from bilateral.control.impedance.vic import VICCommand, VICObservation
from bilateral.experiments.ch4.delay import Ch4DelayScenario, delayed_vic, scheme_results, summarise_runs
from bilateral.experiments.ch4.energy import flag_generation
from bilateral.experiments.ch4.vic import Ch4Scenario, build_vic, finish_run, setup, vic_results
from bilateral.experiments.driver import RunContext
from bilateral.models.robot3dof import TaskSpaceTerms
from bilateral.sim.simulator import Trajectory
from bilateral.teleoperation.delay import FollowerHalfController, LeaderHalf, RemoteObservation
from bilateral.teleoperation.sites import Payload

TERMS = ("x", "xd", "H", "Cxd", "g", "J", "H_q", "g_q", "D", "q", "qd", "B")


class Ch4Sites:
    """``ch4-vic`` on two sites: the leader's task-space terms (appendix A) travel with its state,
    so that the follower site's VIC (4.5)-(4.8) and its storage (4.11) see the leader as measured.

    The leader's port energy is booked at the leader's site (``E_port``), from the torque it really
    held and the time it held it, and the follower's energy layer books its increments: a command
    that came late (the leader held the one before) or a leader state that was late (two periods in
    one increment) would otherwise be booked as if the follower site's command had been held for
    one nominal period (:mod:`~bilateral.control.impedance.layer`)."""

    name = "filtered"
    leader_booking = True
    """Whether the follower's layer takes the leader site's booking of its port."""

    def __init__(self, sc: Ch4Scenario, robot: str) -> None:
        self.sc = sc
        self.setup = setup(sc)
        self.system = self.setup.system
        self.system.only(robot)
        self.controller: Any = build_vic(sc, self.setup, sc.passivity.enabled)
        self.Ts, self.n_periods = sc.sim.Ts, self.setup.n
        self._held: Any = None
        self.port = RobotPortObserver(self.Ts, self.controller.layer.count_friction)
        self._interval = SampleInterval()
        self._booked: float | None = None  # the newest leader booking that arrived

    def leader_state(self, obs: VICObservation, signals: dict[str, Any]) -> Payload:
        L = obs.leader
        self.port.observe(L, self._interval(obs.t))
        out: Payload = {k: np.asarray(getattr(L, k)) for k in TERMS}
        out.update(U=np.array(L.U), f_h=np.asarray(signals["f_h"]), E=np.array(signals["E_leader"]),
                   E_port=np.array(self.port.energy))  # fmt: skip
        return out

    def merge(self, obs: VICObservation, leader: Payload) -> VICObservation:
        terms = {k: leader[k] for k in TERMS}
        L = TaskSpaceTerms(C=None, U=float(leader["U"]), **terms)
        if self.leader_booking and "E_port" in leader:
            self._booked = float(leader["E_port"])
        return VICObservation(L, obs.follower, obs.f_e, obs.t, leader_port_energy=self._booked)

    def merge_signals(self, signals: dict[str, Any], leader: Payload) -> dict[str, Any]:
        E_l = float(leader["E"])
        return dict(signals, x_l=leader["x"], xd_l=leader["xd"], f_h=leader["f_h"], E_leader=E_l,
                    E_in=E_l + float(signals["E_follower"]))  # fmt: skip

    def leader_command(self, u: VICCommand) -> Payload:
        return {"f_l": u.f_l, "tau_l": u.tau_l}

    def apply_leader(self, command: Payload | None, obs: VICObservation) -> VICCommand:
        if command is not None:  # otherwise the last command is held
            z = np.zeros(3)
            self._held = VICCommand(command["f_l"], z, command["tau_l"], z)
            self.port.hold(np.asarray(self._held.tau_l, dtype=float))
        return self._held

    def safe_leader(self, obs: VICObservation) -> VICCommand:
        z = np.zeros(3)
        # the arm's weight only: no force at the handle (the force with gravity, as the VIC's, so
        # that a device is sent it by the gravity rule)
        return VICCommand(obs.leader.g.copy(), z, obs.leader.g_q.copy(), z)

    def follower_command(self, u: VICCommand) -> VICCommand:
        z = np.zeros(3)
        return VICCommand(z, u.f_f, z, u.tau_f)

    def safe_follower(self, obs: VICObservation) -> VICCommand:
        z = np.zeros(3)
        return VICCommand(z, obs.follower.g.copy(), z, obs.follower.g_q.copy())

    def results(self, ctx: RunContext, traj: Trajectory) -> None:
        run = finish_run(ctx, self.sc, self.setup, traj, self.name)
        ctx.summary.update(vic_results(self.sc, run))
        flag_generation(ctx, self.sc, ctx.summary, "the follower site's run")


class Ch4DelaySites(Ch4Sites):
    """``ch4-delay`` on two sites: the channel scheme (TDPA, wave variables or none) of
    :mod:`~bilateral.control.impedance.delay` on the real link, each site running its half. The
    follower's layer observes the (delayed) leader itself, as the one-process run does."""

    leader_booking = False

    def __init__(self, sc: Ch4DelayScenario, robot: str) -> None:
        self.sc = self.delay_sc = sc
        self.setup = setup(sc)
        self.system = self.setup.system
        self.system.only(robot)
        vic, scheme = delayed_vic(sc, self.setup, sc.channel.scheme)
        self.leader_half = LeaderHalf(scheme, sc.sim.Ts)
        self.controller = FollowerHalfController(vic, scheme)
        self.Ts, self.n_periods = sc.sim.Ts, self.setup.n
        self.name = sc.channel.scheme
        self.port = RobotPortObserver(self.Ts)  # (sent, not used: the scheme observes the leader itself)
        self._interval, self._booked = SampleInterval(), None

    def leader_state(self, obs: VICObservation, signals: dict[str, Any]) -> Payload:
        h = self.leader_half
        h.begin(obs.leader)
        out = super().leader_state(obs, signals)
        book = h.scheme.leader_book
        out.update({k: np.asarray(v, dtype=float) for k, v in h.sent(obs.leader).items()})
        out.update(E_obs=np.array(h.observer.energy), E_in_L=np.array(book.e_in), E_out_L=np.array(book.e_out),
                   f_r=np.asarray(h.f_r, dtype=float))  # fmt: skip
        return out

    def merge(self, obs: VICObservation, leader: Payload) -> RemoteObservation:  # type: ignore[override]
        return RemoteObservation(super().merge(obs, leader), leader)

    def leader_command(self, u: VICCommand) -> Payload:
        return {k: np.asarray(v, dtype=float) for k, v in self.controller.message.items()}

    def apply_leader(self, command: Payload | None, obs: VICObservation) -> VICCommand:
        rx = None if command is None else {k: (float(v) if v.ndim == 0 else v) for k, v in command.items()}
        f_l, tau_l, _ = self.leader_half.force(obs.leader, rx)
        z = np.zeros(3)
        return VICCommand(f_l, z, tau_l, z)

    def results(self, ctx: RunContext, traj: Trajectory) -> None:
        link = {"leader_to_follower": ctx.summary.get("link", {}).get("leader_to_follower", {})}
        runs = {self.name: scheme_results(ctx.record(self.name, traj), False, "", link)}
        # the link is the real one: its delay and losses are measured (summary "link"), the
        # scenario's simulated channel.delay_ms, jitter_ms and loss are not applied on top
        ctx.summary["channel"] = {"scheme": self.name, "simulated_channel_applied": False}
        summarise_runs(ctx, self.delay_sc, runs)
