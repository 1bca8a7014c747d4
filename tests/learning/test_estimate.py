"""The online contact estimate (section 5.2.1): a known stiffness step on synthetic contact data.

Mutations caught: a window that keeps old samples (the sums never drop them: the estimate after
the stated convergence time is a blend of both segments), a wrong wrap-around recomputation of the
sums, the regressor's sign flipped, the LMS step without its normalisation (diverges or stalls),
an estimate that moves while the follower is at rest, settings that accept a non-positive window.
"""

import numpy as np
import pytest

from bilateral.errors import InputError
from bilateral.learning.estimate import ContactEstimator, ContactEstimatorSettings

TS = 0.002


def contact(t, k, b, amp=0.2, freq=1.3):
    """A follower moving sinusoidally against ``f_e = -k x - b v`` (2.5), exactly."""
    x = amp * np.sin(2 * np.pi * freq * t)
    v = amp * 2 * np.pi * freq * np.cos(2 * np.pi * freq * t)
    return x, v, -k * x - b * v


def run(est, x, v, f):
    return np.array([[e.k_e, e.b_e] for e in (est.update(*s) for s in zip(x, v, f))])


def test_windowed_estimate_is_exact_from_its_stated_convergence_time():
    """A step of (k_e, b_e) at t = 1 s: from ``step + convergence_time`` on, the window holds only
    new samples and the estimate is the new segment's (to 5e-4, the ridge's pull); halfway there it
    is still far off (the stated time is not an overstatement). Runs past two wraps of the buffer."""
    est = ContactEstimator([0.7, 0.0], TS, ContactEstimatorSettings(window=0.5))
    assert est.convergence_time == pytest.approx(0.5)
    t = np.arange(0.0, 3.0, TS)
    k = np.where(t < 1.0, 0.3, 1.5)
    b = np.where(t < 1.0, 0.001, 0.003)
    x, v, _ = contact(t, 0.0, 0.0)
    theta = run(est, x, v, -k * x - b * v)
    step = int(round(1.0 / TS))
    done = step + int(round(est.convergence_time / TS)) - 1  # the first sample whose window is all new
    np.testing.assert_allclose(theta[step - 1], [0.3, 0.001], rtol=5e-4)
    np.testing.assert_allclose(theta[done:], np.tile([1.5, 0.003], (len(t) - done, 1)), rtol=5e-4)
    assert abs(theta[step + (done - step) // 2, 0] / 1.5 - 1.0) > 0.1


def test_windowed_estimate_under_sensor_noise_is_unbiased():
    """Load-cell noise 2 mNm and a 4000-count encoder through 1:10: after convergence the
    stiffness is within 1% on average and the damping within 2e-4 Nm s/rad."""
    rng = np.random.default_rng(1)
    est = ContactEstimator([0.7, 0.0], TS, ContactEstimatorSettings(window=0.5))
    t = np.arange(0.0, 4.0, TS)
    x, v, f = contact(t, 2.5, 0.001)
    res = 2 * np.pi / 40000
    theta = run(est, np.round(x / res) * res, v, f + 0.002 * rng.standard_normal(t.size))
    after = theta[int(round(0.5 / TS)) :]
    assert abs(np.mean(after[:, 0]) / 2.5 - 1.0) < 0.01
    assert abs(np.mean(after[:, 1]) - 0.001) < 2e-4


def test_lms_estimate_converges_geometrically():
    """The normalised LMS of chapter 3 on the same step: within 2% of the new stiffness 1 s later."""
    est = ContactEstimator([0.7, 0.0], TS, ContactEstimatorSettings(method="lms", gain=0.05))
    assert est.convergence_time == np.inf
    t = np.arange(0.0, 3.0, TS)
    k = np.where(t < 1.0, 0.3, 1.5)
    x, v, _ = contact(t, 0.0, 0.0)
    theta = run(est, x, v, -k * x)
    assert abs(theta[int(round(0.99 / TS)), 0] / 0.3 - 1.0) < 0.02
    assert np.all(np.abs(theta[int(round(2.0 / TS)) :, 0] / 1.5 - 1.0) < 0.02)


@pytest.mark.parametrize("method", ["window", "lms"])
def test_the_estimate_holds_while_the_follower_is_at_rest(method):
    est = ContactEstimator([0.7, 0.0], TS, ContactEstimatorSettings(method=method))
    z = np.zeros(500)
    theta = run(est, z, z, z + 0.002)
    np.testing.assert_array_equal(theta, np.tile([0.7, 0.0], (500, 1)))


@pytest.mark.parametrize(
    "kwargs, field",
    [({"window": 0.0}, "window"), ({"gain": 2.0}, "gain"), ({"method": "rls"}, "method"),
     ({"lower": (1.0, 0.0), "upper": (0.5, 1.0)}, "upper[0]")],
)  # fmt: skip
def test_bad_settings_are_refused(kwargs, field):
    with pytest.raises(InputError, match=field.replace("[", r"\[")):
        ContactEstimatorSettings(**kwargs)
