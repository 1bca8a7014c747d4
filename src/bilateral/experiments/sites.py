"""How each experiment is cut into a leader site and a follower site (``bilateral teleop``).

A split says what the leader site publishes each period, how the follower site merges it into
its controller's observation, what the follower site sends back, how the leader site turns it
into its device's command (or holds the last one), the safe commands, and how the follower
site's record becomes the experiment's summary (the offline run's keys).
"""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol

import numpy as np

from bilateral.control.impedance.vic import VICCommand, VICObservation
from bilateral.errors import InputError
from bilateral.experiments import ch2, ch4, ch4_delay
from bilateral.experiments.driver import RunContext
from bilateral.models.robot3dof import TaskSpaceTerms
from bilateral.sim.simulator import Trajectory

Payload = dict[str, np.ndarray]


class SiteSplit(Protocol):
    """How one experiment is cut into a leader site and a follower site."""

    name: str  # the trajectory name the offline run uses (so the same figures apply)
    Ts: float
    n_periods: int
    system: Any  # this site's plant (only its robot live)
    controller: Any  # the follower site's controller

    def leader_state(self, obs: Any, signals: dict[str, Any]) -> Payload: ...

    def merge(self, obs: Any, leader: Payload) -> Any: ...

    def merge_signals(self, signals: dict[str, Any], leader: Payload) -> dict[str, Any]: ...

    def leader_command(self, u: Any) -> Payload: ...

    def apply_leader(self, command: Payload | None, obs: Any) -> Any: ...

    def safe_leader(self, obs: Any) -> Any: ...

    def follower_command(self, u: Any) -> Any: ...

    def safe_follower(self, obs: Any) -> Any: ...

    def results(self, ctx: RunContext, traj: Trajectory) -> None: ...


class Ch2Sites:
    """``ch2-mpc`` on two sites: ``obs = [x_l, xd_l, x_f, xd_f, f_h]``, ``u = [f_l, f_f]`` (2.3)."""

    name = "run"
    LEADER = [0, 1, 4]

    def __init__(self, sc: ch2.Ch2Scenario) -> None:
        self.sc = sc
        setup = ch2.build(sc)
        setup.system.reset()
        setup.system.set_operator(setup.operator.draw(setup.rng_operator))
        phi = np.array(sc.mpc.Q + sc.mpc.R, dtype=float)
        setup.controller.set_weights(phi[:3], phi[3:], np.array(sc.mpc.P))
        self.phi = phi
        self.system, self.controller, self.Ts = setup.system, setup.controller, sc.mpc.Ts
        self._held = np.zeros(2)
        self.n_transient = ch2.transient_steps(sc, sc.run.transient)
        self.n_periods = self.n_transient + int(round(sc.run.duration / self.Ts))

    def leader_state(self, obs: np.ndarray, signals: dict[str, Any]) -> Payload:
        x = signals["x_true"]
        return {"meas": obs[self.LEADER], "true": np.array([x[0], x[1], signals["f_h"]])}

    def merge(self, obs: np.ndarray, leader: Payload) -> np.ndarray:
        out = obs.copy()
        out[self.LEADER] = leader["meas"]
        return out

    def merge_signals(self, signals: dict[str, Any], leader: Payload) -> dict[str, Any]:
        x = np.array(signals["x_true"], dtype=float)
        x[:2] = leader["true"][:2]
        return dict(signals, x_true=x, f_h=float(leader["true"][2]))

    def leader_command(self, u: np.ndarray) -> Payload:
        return {"u_l": u[:1]}

    def apply_leader(self, command: Payload | None, obs: Any) -> np.ndarray:
        if command is not None:  # otherwise the last command is held
            self._held = np.array([float(command["u_l"][0]), 0.0])
        return self._held

    def safe_leader(self, obs: Any) -> np.ndarray:
        return np.zeros(2)

    def follower_command(self, u: np.ndarray) -> np.ndarray:
        return np.array([0.0, float(u[1])])

    safe_follower = safe_leader

    def results(self, ctx: RunContext, traj: Trajectory) -> None:
        traj = ctx.record(self.name, Trajectory(traj.signals, {"n_transient": self.n_transient}))
        metric = ch2.scored_metric(self.sc.tuning, traj.window(self.n_transient))
        ch2.report_run(ctx, self.sc, self.phi, metric, traj)


TERMS = ("x", "xd", "H", "Cxd", "g", "J", "H_q", "g_q", "D", "q", "qd", "B")


class Ch4Sites:
    """``ch4-vic`` on two sites: the leader's task-space terms (appendix A) travel with its state,
    so that the follower site's VIC (4.5)-(4.8) and its storage (4.11) see the leader as measured."""

    name = "filtered"

    def __init__(self, sc: ch4.Ch4Scenario, robot: str) -> None:
        self.sc = sc
        self.setup = ch4.setup(sc)
        self.system = self.setup.system
        self.system.only(robot)
        self.controller: Any = ch4.build_vic(sc, self.setup, sc.passivity.enabled)
        self.Ts, self.n_periods = sc.sim.Ts, self.setup.n
        self._held: Any = None

    def leader_state(self, obs: VICObservation, signals: dict[str, Any]) -> Payload:
        L = obs.leader
        out: Payload = {k: np.asarray(getattr(L, k)) for k in TERMS}
        out.update(U=np.array(L.U), f_h=np.asarray(signals["f_h"]), E=np.array(signals["E_leader"]))
        return out

    def merge(self, obs: VICObservation, leader: Payload) -> VICObservation:
        terms = {k: leader[k] for k in TERMS}
        L = TaskSpaceTerms(C=None, U=float(leader["U"]), **terms)
        return VICObservation(L, obs.follower, obs.f_e, obs.t)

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
        return self._held

    def safe_leader(self, obs: VICObservation) -> VICCommand:
        z = np.zeros(3)
        return VICCommand(z, z, obs.leader.g_q.copy(), z)  # the arm's weight only: no force at the handle

    def follower_command(self, u: VICCommand) -> VICCommand:
        z = np.zeros(3)
        return VICCommand(z, u.f_f, z, u.tau_f)

    def safe_follower(self, obs: VICObservation) -> VICCommand:
        z = np.zeros(3)
        return VICCommand(z, z, z, obs.follower.g_q.copy())

    def results(self, ctx: RunContext, traj: Trajectory) -> None:
        run = ch4.finish_run(ctx, self.sc, self.setup, traj, self.name)
        ctx.summary.update(ch4.vic_results(self.sc, run))
        ch4.flag_generation(ctx, self.sc, ctx.summary, "the follower site's run")


class RemoteObservation(NamedTuple):
    """The follower site's view in a delayed two-site run: its own observation with the leader's
    model terms (as received) and the leader's newest message."""

    obs: VICObservation
    leader: Payload


class FollowerHalfController:
    """The follower half of :class:`~bilateral.experiments.ch4_delay.TwoSiteTeleop` as a controller:
    ``step`` runs it on a :class:`RemoteObservation` and keeps the message for the leader site."""

    def __init__(self, vic: Any, scheme: Any) -> None:
        self.vic, self.half = vic, ch4_delay.FollowerHalf(vic, scheme)
        self.message: dict[str, Any] = {}
        self.diagnostics: Any = None

    def step(self, remote: RemoteObservation) -> VICCommand:
        o, m = remote.obs, remote.leader
        V = self.vic.storage(o)
        cmd, d, msg = self.half.step(o.leader, o.follower, np.asarray(o.f_e, dtype=float), o.t, m)
        self.message = msg
        self.diagnostics = ch4_delay.TwoSiteDiagnostics(
            d.beta, d.omega, d.slack, d.K_f, d.x_f_r, V, m["f_r"], float(m["E_obs"]),
            self.half.observer.energy, float(m["E_in_L"]), float(m["E_out_L"]),
            self.half.scheme.follower_book.e_in, self.half.scheme.follower_book.e_out,
        )  # fmt: skip
        return cmd


class Ch4DelaySites(Ch4Sites):
    """``ch4-delay`` on two sites: the channel scheme (TDPA, wave variables or none) of
    :mod:`~bilateral.control.impedance.delay` on the real link, each site running its half."""

    def __init__(self, sc: ch4_delay.Ch4DelayScenario, robot: str) -> None:
        self.sc = self.delay_sc = sc
        self.setup = ch4.setup(sc)
        self.system = self.setup.system
        self.system.only(robot)
        vic, scheme = ch4_delay.delayed_vic(sc, self.setup, sc.channel.scheme)
        self.leader_half = ch4_delay.LeaderHalf(scheme, sc.sim.Ts)
        self.controller = FollowerHalfController(vic, scheme)
        self.Ts, self.n_periods = sc.sim.Ts, self.setup.n
        self.name = sc.channel.scheme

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
        runs = {self.name: ch4_delay.scheme_results(ctx.record(self.name, traj), False, "", link)}
        # the link is the real one: its delay and losses are measured (summary "link"), the
        # scenario's simulated channel.delay_ms, jitter_ms and loss are not applied on top
        ctx.summary["channel"] = {"scheme": self.name, "simulated_channel_applied": False}
        ch4_delay.summarise_runs(ctx, self.delay_sc, runs)


TWO_SITE_EXPERIMENTS = (ch2.MPC.name, ch4.VIC.name, ch4_delay.DELAY.name)


def check_two_sites(experiment: str) -> None:
    """Refuse, before anything is built, an experiment that has no two-site split."""
    if experiment not in TWO_SITE_EXPERIMENTS:
        raise InputError(
            "scenario",
            f"experiment {experiment!r} has no two-site mode (teleop runs {', '.join(TWO_SITE_EXPERIMENTS)})",
        )


def make_split(experiment: str, scenario: Any, robot: str) -> SiteSplit:
    """The split of a registered experiment for one site (``robot``: which robot lives there)."""
    check_two_sites(experiment)
    if experiment == ch2.MPC.name:
        return Ch2Sites(scenario)
    if experiment == ch4.VIC.name:
        return Ch4Sites(scenario, robot)
    return Ch4DelaySites(scenario, robot)
