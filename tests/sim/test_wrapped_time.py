"""``wrapped_time``: the run time of a system that wraps another is the wrapped one's, read and set
through it (a wrapper that kept its own copy would drift from the plant it drives: caught by
the setter and the advance checks)."""

import types

from bilateral.sim.simulator import wrapped_time


class _Wrapper:
    t = wrapped_time("system")

    def __init__(self, system):
        self.system = system


def test_reads_and_sets_the_wrapped_systems_time():
    inner = types.SimpleNamespace(t=0.25)
    w = _Wrapper(inner)
    assert w.t == 0.25 and isinstance(w.t, float)
    w.t = 1.5
    assert inner.t == 1.5
    inner.t = 2.0  # the wrapped system advanced on its own
    assert w.t == 2.0
