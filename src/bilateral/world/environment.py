"""Environments the follower touches."""

from __future__ import annotations

import bisect
import itertools
import math
from dataclasses import dataclass

from bilateral.errors import InputError, ShapeError
from bilateral.validation import check_positive

__all__ = ["EnvironmentSegments", "SpringDamperEnvironment"]


@dataclass(frozen=True)
class SpringDamperEnvironment:
    """Linear spring-damper in permanent contact with the follower, (2.5).

    ``f_e = -k_e x_f - b_e xd_f``: the force the environment applies to the
    follower, positive along ``x_f``. The contact is bilateral (the spring also
    pulls), which is assumption 3 of section 2.1.2.1.

    Attributes
    ----------
    k_e : float
        Stiffness [N/m or Nm/rad], >= 0.
    b_e : float
        Damping [N s/m or Nm s/rad], >= 0.
    """

    k_e: float
    b_e: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "k_e", check_positive("k_e", self.k_e, allow_zero=True))
        object.__setattr__(self, "b_e", check_positive("b_e", self.b_e, allow_zero=True))

    def force(self, x_f: float, xd_f: float) -> float:
        """Environment force on the follower [N], (2.5), at position ``x_f`` [m] and velocity ``xd_f`` [m/s]."""
        return -self.k_e * x_f - self.b_e * xd_f


@dataclass(frozen=True)
class EnvironmentSegments:
    """A spring-damper environment whose parameters change during a run: segment ``i`` lasts
    ``durations[i]`` seconds with stiffness ``k_e[i]`` and damping ``b_e[i]`` (2.5), one after the
    other from ``t = 0``; the follower stays in contact throughout (assumption 3 of section
    2.1.2.1). A change is a step of the parameters; the position and velocity of the follower are
    continuous across it.

    Attributes
    ----------
    durations : tuple of float
        Length of each segment [s], finite and > 0; at least one segment.
    k_e : tuple of float
        Stiffness of each segment [N/m or Nm/rad], finite and >= 0.
    b_e : tuple of float
        Damping of each segment [N s/m or Nm s/rad], finite and >= 0; empty: 0 in every segment.
    """

    durations: tuple[float, ...]
    k_e: tuple[float, ...]
    b_e: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if len(self.durations) == 0:
            raise InputError("durations", "needs at least one segment")
        b_e = self.b_e if len(self.b_e) else (0.0,) * len(self.durations)
        for name, values in (("k_e", self.k_e), ("b_e", b_e)):
            if len(values) != len(self.durations):
                raise ShapeError(name, f"needs one value per segment ({len(self.durations)}), got {len(values)}")
        for name, values, positive in (
            ("durations", self.durations, True),
            ("k_e", self.k_e, False),
            ("b_e", b_e, False),
        ):
            for i, v in enumerate(values):
                ok = isinstance(v, int | float) and math.isfinite(v) and (v > 0 if positive else v >= 0)
                if not ok:
                    bound = "> 0" if positive else ">= 0"
                    raise InputError(f"{name}[{i}]", f"must be finite and {bound}, got {v!r}")
        object.__setattr__(self, "b_e", tuple(float(v) for v in b_e))

    def __len__(self) -> int:
        return len(self.durations)

    @property
    def starts(self) -> tuple[float, ...]:
        """Start time [s] of each segment."""
        return tuple(float(t) for t in itertools.accumulate((0.0,) + tuple(self.durations[:-1])))

    @property
    def total(self) -> float:
        """Length of the whole run [s]."""
        return float(sum(self.durations))

    def index_at(self, t: float) -> int:
        """The segment that holds time ``t`` [s] (the last one from its start on)."""
        return max(0, bisect.bisect_right(self.starts, t) - 1)

    def environment(self, i: int) -> SpringDamperEnvironment:
        """Segment ``i``'s spring-damper."""
        return SpringDamperEnvironment(self.k_e[i], self.b_e[i])

    def at(self, t: float) -> SpringDamperEnvironment:
        """The spring-damper in contact at time ``t`` [s]."""
        return self.environment(self.index_at(t))

    def scaled(self, k_factor: float, b_factor: float) -> EnvironmentSegments:
        """Every stiffness times ``k_factor`` and every damping times ``b_factor`` (a seeded
        parameter error applied alike to all segments)."""
        return EnvironmentSegments(
            self.durations, tuple(k * k_factor for k in self.k_e), tuple(b * b_factor for b in self.b_e)
        )
