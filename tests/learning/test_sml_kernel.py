"""The compiled steps of the set-membership learner and the LMS (``bilateral.learning.sml_kernel``)
against the formulas written out with NumPy here, and the compiled (clip) learner against the LP one
over whole runs, box and cube, with and without inflation.

Mutations caught: a term of the residual (3.39) dropped (``E f_h``, ``B u``); the window's oldest set
not dropped (or the newest dropped) when it is full; the inflation's relaxation of the older sets
left out of the clip path; the cube's centre not kept inside the previous cube (3.43); the LMS
normalisation or projection dropped.
"""

import subprocess
import sys

import numpy as np
import pytest

from bilateral.learning.sml import LMSEstimator, LMSSettings, SetMembershipLearner, SMLSettings
from bilateral.learning.sml_kernel import lms_step, push_delta, settle
from bilateral.models.uncertain import transition_terms_into

from .test_sml import DIST, THETA0, robot_model, simulate


def test_transition_terms_match_the_model_formulas(rng):
    model = robot_model()
    for _ in range(20):
        x, u, f_h, xn = rng.normal(size=4), rng.normal(size=2), float(rng.normal()), rng.normal(size=4)
        D, r = np.empty((4, 2)), np.empty(4)
        transition_terms_into(model.A_0, model.A_theta, model.B, model.E, x, u, f_h, xn, D, r)
        np.testing.assert_allclose(D, np.einsum("pij,j->ip", model.A_theta, x), rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(r, xn - model.A_0 @ x - model.B @ u - model.E * f_h, rtol=1e-12, atol=1e-15)


def test_the_window_keeps_the_newest_sets_oldest_first(rng):
    H_D, h_D = DIST.H, DIST.h
    n0, q, M = 4, H_D.shape[0], 3
    rows_H, rows_h = np.full((n0 + M * q, 2), np.nan), np.full(n0 + M * q, np.nan)
    pushed, count = [], 0
    for _ in range(5):
        D, r = rng.normal(size=(4, 2)), rng.normal(size=4)
        count = push_delta(D, r, H_D, h_D, rows_H, rows_h, n0, count, M)
        pushed.append((-H_D @ D, h_D - H_D @ r))
        kept = pushed[-M:]
        assert count == len(kept)
        for j, (G, g) in enumerate(kept):
            np.testing.assert_allclose(rows_H[n0 + j * q : n0 + (j + 1) * q], G, rtol=1e-12, atol=1e-15)
            np.testing.assert_allclose(rows_h[n0 + j * q : n0 + (j + 1) * q], g, rtol=1e-12, atol=1e-15)


def _settle_reference(found, lower, upper, initial, scale, cube, grow):
    """The new set written out: the box, or the cube (3.43) moved inside the previous one, then grown."""
    p = lower.size
    lo, hi = found[:p], found[p:]
    if not cube:
        new_lo, new_hi = np.maximum(lo, lower), np.minimum(hi, upper)
    else:
        eta_prev = np.max((upper - lower) / scale)
        eta = min(np.max((hi - lo) / scale), eta_prev)
        if eta < eta_prev:
            c_prev = 0.5 * (lower + upper) / scale
            c = np.clip(0.5 * (lo + hi) / scale, c_prev - 0.5 * (eta_prev - eta), c_prev + 0.5 * (eta_prev - eta))
            new_lo, new_hi = (c - 0.5 * eta) * scale, (c + 0.5 * eta) * scale
        else:
            new_lo, new_hi = lower, upper
    return np.maximum(new_lo - grow, initial[:p]), np.minimum(new_hi + grow, initial[p:])


@pytest.mark.parametrize("cube", [False, True])
@pytest.mark.parametrize("inflation", [0.0, 0.01])
def test_settle_matches_the_box_and_cube_formulas(rng, cube, inflation):
    scale = np.array([800.0, 12.0])
    initial = np.array([-400.0, -6.0, 400.0, 6.0])
    grow = 0.5 * inflation * scale
    for _ in range(200):
        if cube:  # a cube (3.43) in Theta_0
            eta = rng.uniform(0.1, 1.0)
            c = rng.uniform(-0.5 + 0.5 * eta, 0.5 - 0.5 * eta, 2) * scale
            lower, upper = c - 0.5 * eta * scale, c + 0.5 * eta * scale
        else:
            lower = rng.uniform(-400, 0, 2) * [1, 6 / 400]
            upper = lower + rng.uniform(0.1, 1.0, 2) * (initial[2:] - lower)
        a, b = rng.uniform(lower - 0.2 * scale, upper + 0.2 * scale), rng.uniform(lower, upper)
        found = np.concatenate([np.minimum(a, b), np.maximum(a, b)])
        out = np.empty(4)
        changed = settle(True, found, lower, upper, initial, scale, cube, grow, out)
        ref_lo, ref_hi = _settle_reference(found, lower, upper, initial, scale, cube, grow)
        np.testing.assert_allclose(out[:2], ref_lo, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(out[2:], ref_hi, rtol=1e-12, atol=1e-12)
        assert changed == (not (np.array_equal(out[:2], lower) and np.array_equal(out[2:], upper)))
        if inflation == 0.0:  # the set never grows
            assert np.all(out[:2] >= lower - 1e-12) and np.all(out[2:] <= upper + 1e-12)


def test_lms_step_matches_the_normalised_projected_update(rng):
    for _ in range(50):
        D, r, theta = rng.normal(size=(4, 2)), rng.normal(size=4), rng.normal(size=2)
        lower, upper = theta - rng.uniform(0, 0.2, 2), theta + rng.uniform(0, 0.2, 2)
        out = np.empty(2)
        lms_step(D, r, theta, 0.5, 1e-12, lower, upper, True, out)
        ref = theta + 0.5 / (1e-12 + np.sum(D * D)) * D.T @ (r - D @ theta)
        np.testing.assert_allclose(out, np.clip(ref, lower, upper), rtol=1e-12, atol=1e-14)
        lms_step(D, r, theta, 0.5, 1e-12, lower, upper, False, out)
        np.testing.assert_allclose(out, ref, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("shape", ["box", "cube"])
@pytest.mark.parametrize("inflation", [0.0, 0.002])
def test_the_compiled_learner_follows_the_lp_learner(rng, shape, inflation):
    """The same transitions through ``box_method = "clip"`` (one compiled call per update) and
    ``"lp"`` (HiGHS on the polytope of the same rows): the same sets at every update."""
    model = robot_model()
    theta_star = np.array([150.0, -2.0])
    settings = SMLSettings(window=4, shape=shape, inflation=inflation)
    clip = SetMembershipLearner(model, THETA0, DIST, settings)
    lp = SetMembershipLearner(
        model, THETA0, DIST, SMLSettings(window=4, shape=shape, inflation=inflation, box_method="lp")
    )
    lms_a, lms_b = LMSEstimator(model, np.zeros(2), LMSSettings()), LMSEstimator(model, np.zeros(2), LMSSettings())
    for x, u, f_h, xn in simulate(model, theta_star, 60, rng):
        a, b = clip.update(x, u, f_h, xn), lp.update(x, u, f_h, xn)
        assert a.empty == b.empty
        if shape == "box":  # (a cube's side from HiGHS may shrink by its tolerance where the exact one does not)
            assert a.changed == b.changed
        np.testing.assert_allclose(clip.box.lower, lp.box.lower, rtol=1e-7, atol=1e-7)
        np.testing.assert_allclose(clip.box.upper, lp.box.upper, rtol=1e-7, atol=1e-7)
        assert clip.box.contains(theta_star)
        terms = model.transition_terms(x, u, f_h, xn)
        np.testing.assert_array_equal(
            lms_a.update(x, u, f_h, xn, clip.box), lms_b.update(x, u, f_h, xn, clip.box, terms)
        )
    assert clip.n_updates == lp.n_updates == 60


def test_transitions_of_the_wrong_shape_are_refused_by_name():
    """The compiled terms read what they are given, so the model checks the shapes first (catches a
    short state read past its end instead of refused)."""
    from bilateral.errors import ShapeError

    model = robot_model()
    sml = SetMembershipLearner(model, THETA0, DIST, SMLSettings())
    good = (np.zeros(4), np.zeros(2), 0.0, np.zeros(4))
    for i, (name, bad) in enumerate([("x", np.zeros(3)), ("u", np.zeros(1)), ("x_next", np.zeros(5))]):
        args = list(good)
        args[3 if name == "x_next" else i] = bad
        with pytest.raises(ShapeError, match=name):
            sml.update(*args)
    x, u, f_h, xn = [0.0, 0.1, 0.0, 0.2], [1.0, -1.0], 2, [0.0, 0.1, 0.0, 0.2]  # lists and an int: accepted
    D, r = model.transition_terms(x, u, f_h, xn)
    np.testing.assert_allclose(r, np.asarray(xn) - model.A_0 @ x - model.B @ u - model.E * 2.0, atol=1e-15)


def test_outlier_rejection_loads_its_kernels_when_made():
    """With outlier rejection the first transition is only held back, so the learner's warm-up loads
    the update kernel itself (catches a first applied update that loads it inside a step). In a fresh
    interpreter: this one has loaded every kernel already."""
    code = (
        "import numpy as np\n"
        "from bilateral.learning.sml import SetMembershipLearner, SMLSettings\n"
        "from bilateral.learning.sml_kernel import clip_update\n"
        "from bilateral.models import TeleopParams, UncertainAffineModel\n"
        "from bilateral.sets import Polytope\n"
        "m = UncertainAffineModel.from_params(TeleopParams(0.5, 1.0, 0.5, 1.0, 1000.0, 10.0), 0.005)\n"
        "box = lambda b: Polytope(np.vstack([np.eye(len(b)), -np.eye(len(b))]), np.concatenate([b, b]))\n"
        "SetMembershipLearner(m, box(np.array([400.0, 6.0])), box(np.full(4, 1e-3)), SMLSettings(outlier_rejection=True))\n"
        "print(len(clip_update.signatures))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.split()[-1] == "1"
