"""Running controllers in real time: a paced loop, devices, two sites over a network link."""

from bilateral.runtime.loop import MIN_PERIOD_S, LoopSettings, LoopStats, Pacer, RealtimeLoop, RealtimeWarning

__all__ = ["MIN_PERIOD_S", "LoopSettings", "LoopStats", "Pacer", "RealtimeLoop", "RealtimeWarning"]
