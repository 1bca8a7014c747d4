"""The closed loop: a system (truth plus sensors) and a controller, stepped at the control period.

The simulator knows neither which controller it runs nor what the system is:
it only calls ``system.observe()``, ``controller.step(obs)``, ``system.advance(u)``
and records what both report. Signals recorded at step ``k`` are the measurement
at ``t_k`` and the command held over ``[t_k, t_k + Ts)``.
"""

from __future__ import annotations

import dataclasses
import operator
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from bilateral.errors import InputError

if TYPE_CHECKING:
    from bilateral.runtime.loop import Pacer

__all__ = [
    "Controller",
    "Recorder",
    "System",
    "Trajectory",
    "diagnostic_fields",
    "run_closed_loop",
    "signal_spec",
    "wrapped_time",
]


def wrapped_time(inner: str) -> Any:
    """The settable run time ``t`` [s] of a :class:`System` that wraps another: the time of its
    attribute ``inner`` (``t = wrapped_time("system")`` in the wrapper's class body).

    Parameters
    ----------
    inner : str
        The attribute that holds the wrapped system.

    Returns
    -------
    property
        Reads ``float(self.<inner>.t)``; assigning sets ``self.<inner>.t``.
    """

    def get(self: Any) -> float:
        return float(getattr(self, inner).t)

    def put(self: Any, value: float) -> None:
        getattr(self, inner).t = value

    return property(get, put, doc="The wrapped system's run time [s] (settable).")


class System(Protocol):
    """The simulated world as the controller sees it."""

    Ts: float
    t: float

    def observe(self) -> Any:
        """Measurement handed to the controller at the current time."""
        ...

    def advance(self, u: Any) -> None:
        """Hold command ``u`` for one control period and integrate the truth."""
        ...

    def signals(self) -> Mapping[str, object]:
        """Values to record at the current time (true and measured)."""
        ...


class Controller(Protocol):
    """What the loop needs of a controller: ``step(observation) -> command``.

    A controller may also expose ``diagnostics``, an immutable dataclass record of its
    last step with fixed-size fields; the loop records each field under its own name.
    """

    def step(self, obs: Any) -> Any:
        """The command to hold over the next period, given the observation ``obs``."""
        ...


def signal_spec(value: object) -> tuple[tuple[int, ...], Any]:
    """The per-sample shape and the storage dtype of a recorded signal's first value: numbers keep
    their dtype, text is stored as ``U16``, anything else as objects."""
    arr = np.asarray(value)
    if arr.dtype.kind == "U":
        return arr.shape, "U16"
    return arr.shape, (arr.dtype if arr.dtype.kind in "biuf" else object)


class Recorder:
    """Storage of named signals for up to ``n_steps`` samples, in preallocated arrays written by
    index.

    The first sample fixes the names, shapes and dtypes; the arrays are allocated ``chunk`` rows
    at a time (the first chunk with the first sample, the next when one is full), so that no
    sample copies what came before and the first sample of a long run does not allocate the
    whole run. :meth:`trajectory` joins the chunks.

    Parameters
    ----------
    n_steps : int
        Number of samples it holds.
    chunk : int
        Rows allocated at a time (> 0).
    """

    def __init__(self, n_steps: int, chunk: int = 4096) -> None:
        if chunk <= 0:
            raise InputError("chunk", f"must be > 0, got {chunk}")
        self.n_steps = n_steps
        self.chunk = int(chunk)
        self.k = 0
        self._spec: dict[str, tuple[tuple[int, ...], Any]] = {}
        self._chunks: dict[str, list[np.ndarray]] = {}
        self._cur: dict[str, np.ndarray] = {}  # each signal's chunk being written
        self._row = 0  # the next row of the current chunk
        self._rows = 0  # the rows of the current chunk

    def _next_chunk(self, values: Mapping[str, object]) -> None:
        if not self._spec:
            for name, v in values.items():
                self._spec[name] = signal_spec(v)
                self._chunks[name] = []
        rows = min(self.chunk, self.n_steps - self.k)
        for name, (shape, dtype) in self._spec.items():
            arr = np.zeros((rows,) + shape, dtype=dtype)
            self._chunks[name].append(arr)
            self._cur[name] = arr
        self._row, self._rows = 0, rows

    def record(self, values: Mapping[str, object]) -> None:
        """Store one sample: ``values`` maps each signal name to a scalar or fixed-shape array.

        The first sample fixes the names, shapes and dtypes (text as ``U16``); a full recorder
        raises ``IndexError``.
        """
        if self.k >= self.n_steps:
            raise IndexError("recorder is full")
        if self._row >= self._rows:
            self._next_chunk(values)
        cur, row = self._cur, self._row
        for name, v in values.items():
            cur[name][row] = v
        self._row = row + 1
        self.k += 1

    def trajectory(self, meta: dict | None = None) -> Trajectory:
        """The samples recorded so far (a partial run keeps what it has), with metadata ``meta``."""
        k = self.k
        signals = {n: (c[0] if len(c) == 1 else np.concatenate(c))[:k].copy() for n, c in self._chunks.items()}
        return Trajectory(signals, dict(meta or {}))


@dataclass(frozen=True)
class Trajectory:
    """Recorded signals, each an array whose first axis is the step index, plus metadata.

    Attributes
    ----------
    signals : dict of str to array
        Each signal, ``(T, ...)``.
    meta : dict
        Metadata (JSON-serialisable values), e.g. the scenario.
    """

    signals: dict[str, np.ndarray]
    meta: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]

    def __len__(self) -> int:
        return len(self.signals["t"]) if "t" in self.signals else 0

    def window(self, start: int, stop: int | None = None) -> Trajectory:
        """Steps ``start:stop`` of every signal."""
        return Trajectory({n: a[start:stop] for n, a in self.signals.items()}, dict(self.meta))

    def save_npz(self, path: str | Path) -> None:
        """Write every signal (and ``meta`` as JSON text) to the compressed ``.npz`` file ``path``."""
        import json

        arrays: dict[str, Any] = dict(self.signals, meta=json.dumps(self.meta, default=str))
        np.savez_compressed(path, **arrays)


def diagnostic_fields(controller: object) -> tuple[str, ...]:
    """Names of the fields of ``controller.diagnostics`` (empty if it has none)."""
    diag = getattr(controller, "diagnostics", None)
    if diag is None or not dataclasses.is_dataclass(diag):
        return ()
    return tuple(f.name for f in dataclasses.fields(diag))


def run_closed_loop(
    system: System,
    controller: Controller,
    n_steps: int,
    recorder: Recorder | None = None,
    on_step: Callable[[int], None] | None = None,
    pacer: Pacer | None = None,
    phase_ns: int | None = None,
    on_sample: Callable[[Mapping[str, object]], None] | None = None,
) -> Recorder:
    """Step the loop ``n_steps`` times, recording into ``recorder`` (a new one if omitted).

    With a ``pacer`` (:class:`~bilateral.runtime.loop.Pacer`, already entered) the loop runs in
    real time: each period waits for its deadline, and ``n_steps`` counts periods. A period the
    pacer skipped (the previous one overran) is a period in which the plant held the last command:
    the system advances under it and nothing is recorded for it (``t`` shows the gap).
    ``phase_ns`` aligns the pacer's schedule (:meth:`~bilateral.runtime.loop.Pacer.start`).

    ``step_time_us`` records the wall time of each ``controller.step`` call. Array
    observations and commands are recorded as ``obs`` and ``u``, and every field of
    the controller's ``diagnostics`` record under its own name (a name that a system
    signal already uses is an error). Exceptions propagate; the recorder keeps every
    step completed before them.

    Parameters
    ----------
    system : System
        Truth plus sensors.
    controller : Controller
        Anything with ``step(obs) -> command``.
    n_steps : int
        Number of control periods.
    recorder : Recorder, optional
        Where to record (a new one of ``n_steps`` samples if omitted).
    on_step : callable, optional
        Called with the step index after each recorded step (progress, early stop by raising).
    pacer : Pacer, optional
        Real-time pacing (above).
    phase_ns : int, optional
        Phase of the pacer's schedule [ns].
    on_sample : callable, optional
        Called with each recorded period's values (the mapping the recorder got, a new one each
        period, ``t`` among them): a live view or a bridge keeps it for its own thread and returns.
    """
    rec = recorder if recorder is not None else Recorder(n_steps)
    names: tuple[str, ...] | None = None
    fields: Callable[[Any], tuple] | None = None
    u: Any = None
    if pacer is not None:
        pacer.start(phase_ns)
    k = 0
    while k < n_steps:
        if pacer is not None:
            for _ in range(pacer.wait()):
                if k >= n_steps - 1 or u is None:
                    break
                system.advance(u)
                k += 1
        obs = system.observe()
        values: dict[str, object] = dict(system.signals())
        t0 = time.perf_counter()
        u = controller.step(obs)
        values["step_time_us"] = (time.perf_counter() - t0) * 1e6
        if isinstance(obs, np.ndarray):
            values["obs"] = obs
        if isinstance(u, np.ndarray):
            values["u"] = u
        if names is None:
            names = diagnostic_fields(controller)
            clash = sorted(set(names) & set(values))
            if clash:
                raise ValueError(f"diagnostics fields {clash} clash with the system's signals")
            fields = operator.attrgetter(*names) if len(names) > 1 else None
        if fields is not None:
            values.update(zip(names, fields(controller.diagnostics)))  # type: ignore[attr-defined]
        elif names:
            values[names[0]] = getattr(controller.diagnostics, names[0])  # type: ignore[attr-defined]
        rec.record(values)
        system.advance(u)
        if on_sample is not None:  # after the period's work: a bridge's thread runs in the idle time that follows
            on_sample(values)
        if pacer is not None:
            pacer.done()
        if on_step is not None:
            on_step(k)
        k += 1
    return rec
