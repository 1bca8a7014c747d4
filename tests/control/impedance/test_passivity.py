"""Passivity filter (4.23)-(4.34): the power balance it enforces, per step."""

import numpy as np
import pytest

from bilateral.control.impedance.passivity import PassivityFilter, PassivityInput, PassivitySettings
from bilateral.errors import InputError

TS = 0.002


def random_input(rng, m=3):
    def spd(lo, hi):
        return np.diag(rng.uniform(lo, hi, m))

    return PassivityInput(
        x_l=rng.normal(0, 0.01, m),
        xd_l=rng.normal(0, 0.05, m),
        x_f=rng.normal(0, 0.01, m),
        xd_f=rng.normal(0, 0.05, m),
        f_e=rng.normal(0, 1.0, m),
        K_l_d=spd(0, 100),
        K_f_d=spd(50, 800),
        D_l_d=spd(0, 2),
        D_f_d=spd(1, 20),
    )


@pytest.mark.parametrize("per_axis", [False, True])
def test_filter_keeps_omega_nonnegative_up_to_the_slack(rng, per_axis):
    f = PassivityFilter(PassivitySettings(per_axis=per_axis), TS)
    f.reset(np.zeros(3), np.zeros(3), np.eye(3) * 50, np.eye(3) * 300)
    n_active = 0
    for _ in range(500):
        z = random_input(rng)
        lam, zeta = f.coefficients(z)
        out = f.step(z)
        assert out.beta.shape == ((9,) if per_axis else (5,))
        # omega is the affine function (4.33) of the chosen gains, and omega + slack >= 0
        assert out.omega == pytest.approx(float(lam @ out.beta + zeta), rel=1e-9, abs=1e-12)
        assert out.omega + out.slack >= -1e-9
        bmax = np.array([316, 316, 75, 75, 100.0]) if not per_axis else np.array([316.0] * 6 + [75, 75, 100.0])
        assert np.all(out.beta >= -1e-12) and np.all(out.beta <= bmax + 1e-9)
        n_active += out.beta[-1] > 0 or np.any(out.beta[:-1] < bmax[:-1] - 1e-9)
    assert n_active > 50  # the filter did have to act


def test_unfiltered_mode_applies_targets_at_once(rng):
    f = PassivityFilter(PassivitySettings(enabled=False), TS)
    f.reset(np.zeros(3), np.zeros(3), np.zeros((3, 3)), np.eye(3) * 100)
    z = random_input(rng)
    out = f.step(z)
    np.testing.assert_allclose(out.K_f, z.K_f_d)
    np.testing.assert_allclose(out.x_f_r, z.x_l)
    np.testing.assert_allclose(out.x_l_r, z.x_f)
    assert out.beta[-1] == 0.0


def test_stiffness_increase_with_tracking_error_is_filtered():
    """A large stiffness rise with a tracking error injects power: beta_2 must drop below its maximum."""
    f = PassivityFilter(PassivitySettings(), TS)
    f.reset(np.zeros(3), np.zeros(3), np.zeros((3, 3)), np.eye(3) * 50)
    z = PassivityInput(
        x_l=np.zeros(3),
        xd_l=np.zeros(3),
        x_f=np.array([0.0, 0.02, 0.0]),
        xd_f=np.zeros(3),
        f_e=np.zeros(3),
        K_l_d=np.zeros((3, 3)),
        K_f_d=np.eye(3) * 800,
        D_l_d=np.zeros((3, 3)),
        D_f_d=np.eye(3),
    )
    f.x_f_r = np.zeros(3)
    out = f.step(z)
    assert out.beta[1] < 316.0 and out.omega >= -1e-12


def test_settings_are_checked():
    with pytest.raises(InputError, match=r"^beta_max\[0\]"):
        PassivityFilter(PassivitySettings(beta_max=(600.0, 316.0, 75.0, 75.0, 100.0)), TS)  # 600 * 0.002 > 1
    with pytest.raises(InputError, match="^weights"):
        PassivitySettings(weights=(-1.0, -1.0))


def test_tank_level_stays_bounded_and_pays_for_injection(rng):
    s = PassivitySettings(tank=True, tank_max=0.002, tank_initial=0.001)
    f = PassivityFilter(s, TS)
    f.reset(np.zeros(3), np.zeros(3), np.zeros((3, 3)), np.eye(3) * 300)
    spent = False
    for _ in range(500):
        tank_before = f.tank
        out = f.step(random_input(rng))
        assert 0.0 <= out.tank <= 0.002 + 1e-15
        # omega may be negative only as far as the tank (and the slack) can pay for it
        assert out.omega * TS + tank_before + out.slack * TS >= -1e-12
        spent |= out.omega < -1e-9
    assert spent  # the tank was actually used


def test_no_damping_injection_below_the_velocity_threshold(rng):
    s = PassivitySettings(damping_velocity_threshold=0.5)  # every sampled velocity is slower
    f = PassivityFilter(s, TS)
    f.reset(np.zeros(3), np.zeros(3), np.zeros((3, 3)), np.eye(3) * 300)
    for _ in range(200):
        out = f.step(random_input(rng))
        assert out.beta[-1] == 0.0
        assert out.omega + out.slack >= -1e-9


def test_psd_check_agrees_with_eigenvalues(rng):
    from bilateral.control.impedance.kernel import is_psd

    scratch = np.empty((3, 3))
    for _ in range(3000):
        A = rng.standard_normal((3, 3))
        kind = rng.integers(4)
        if kind == 0:
            M = A @ A.T  # PSD, generically definite
        elif kind == 1:
            v = rng.standard_normal((3, rng.integers(1, 3)))
            M = v @ v.T  # PSD and singular
        elif kind == 2:
            M = 0.5 * (A + A.T)  # symmetric, often indefinite
        else:
            M = np.diag(rng.uniform(-1, 1, 3))  # diagonal shortcut
        M *= 10.0 ** rng.uniform(-3, 3)
        lam_min = np.linalg.eigvalsh(M)[0]
        scale = np.abs(M).max()
        if abs(lam_min) <= 1e-8 * scale:
            continue  # too close to call in floating point
        assert is_psd(M, scratch) == (lam_min > 0)
    assert not is_psd(np.array([[1.0, 2.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]), scratch)  # not symmetric


def base_input(**changes):
    fields = dict(
        x_l=np.zeros(3),
        xd_l=np.zeros(3),
        x_f=np.zeros(3),
        xd_f=np.zeros(3),
        f_e=np.zeros(3),
        K_l_d=np.zeros((3, 3)),
        K_f_d=np.eye(3) * 300,
        D_l_d=np.zeros((3, 3)),
        D_f_d=np.eye(3) * 10,
    )
    fields.update(changes)
    return PassivityInput(**fields)


@pytest.mark.parametrize(
    "field, value",
    [
        ("K_f_d", np.diag([300.0, -1.0, 300.0])),
        ("K_l_d", np.array([[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]])),  # symmetric, indefinite
        ("D_f_d", np.array([[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])),  # not symmetric
        ("D_l_d", np.diag([0.0, np.nan, 0.0])),
    ],
)
def test_non_psd_desired_impedance_is_refused_by_name(field, value):
    from bilateral.errors import NotPSDError

    f = PassivityFilter(PassivitySettings(), TS)
    with pytest.raises(NotPSDError) as info:
        f.step(base_input(**{field: value}))
    assert info.value.field == field


@pytest.mark.parametrize("field", ["x_l", "xd_l", "x_f", "xd_f", "f_e"])
def test_nan_in_a_measurement_is_refused_by_name(field):
    from bilateral.errors import NonFiniteError

    f = PassivityFilter(PassivitySettings(), TS)
    with pytest.raises(NonFiniteError) as info:
        f.step(base_input(**{field: np.array([0.0, np.nan, 0.0])}))
    assert info.value.field == f"observation.{field}"


@pytest.mark.parametrize(
    "field, value", [("x_l", np.zeros(2)), ("K_f_d", np.eye(2)), ("xd_f", np.zeros((3, 3))), ("f_e", [0.0, 0.0])]
)
def test_wrong_shapes_are_refused_by_name(field, value):
    from bilateral.errors import ShapeError

    f = PassivityFilter(PassivitySettings(), TS)
    with pytest.raises(ShapeError) as info:
        f.step(base_input(**{field: value}))
    assert info.value.field == f"observation.{field}"


def test_lists_are_accepted_like_arrays():
    f, g = PassivityFilter(PassivitySettings(), TS), PassivityFilter(PassivitySettings(), TS)
    a = f.step(base_input(x_l=np.array([0.0, 0.01, 0.0])))
    b = g.step(base_input(x_l=[0.0, 0.01, 0.0]))
    np.testing.assert_array_equal(a.x_f_r, b.x_f_r)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"beta_max": (316.0, -1.0, 75.0, 75.0, 100.0)}, "beta_max[1]"),
        ({"beta_max": (316.0, 316.0, 75.0, 75.0, -5.0)}, "beta_max[4]"),
        ({"weights": (-10.0, 10.0, -10.0, -10.0, 100.0)}, "weights[1]"),  # would minimise beta_2
        ({"weights": (-10.0, -10.0, -10.0, -10.0, -100.0)}, "weights[4]"),  # would maximise damping
        ({"slack_weight": 0.0}, "slack_weight"),
        ({"damping_smoothing_hz": -1.0}, "damping_smoothing_hz"),
    ],
)
def test_bad_filter_settings_name_the_field(kwargs, field):
    with pytest.raises(InputError) as info:
        PassivitySettings(**kwargs)
    assert info.value.field == field


def test_outputs_are_not_changed_by_later_steps(rng):
    f = PassivityFilter(PassivitySettings(), TS)
    f.reset(np.zeros(3), np.zeros(3), np.zeros((3, 3)), np.eye(3) * 300)
    first = f.step(random_input(rng))
    kept = (first.K_f.copy(), first.x_f_r.copy(), first.beta.copy())
    for _ in range(5):
        f.step(random_input(rng))
    np.testing.assert_array_equal(first.K_f, kept[0])
    np.testing.assert_array_equal(first.x_f_r, kept[1])
    np.testing.assert_array_equal(first.beta, kept[2])


def test_per_axis_stiffness_filters_stay_symmetric_and_their_power_is_exact(rng):
    """With full (non-diagonal) matrices, the per-axis update keeps K symmetric, and the storage
    change of the stiffness step equals Ts * sum_j lambda_j beta_j over the stiffness gains."""
    f = PassivityFilter(PassivitySettings(per_axis=True), TS)
    A = rng.standard_normal((3, 3))
    f.reset(np.zeros(3), np.zeros(3), A @ A.T * 20, np.eye(3) * 300)
    for _ in range(50):
        B, C = rng.standard_normal((3, 3)), rng.standard_normal((3, 3))
        z = random_input(rng)
        z.K_l_d, z.K_f_d = B @ B.T * 50, C @ C.T * 200
        e_l, e_f = z.x_l - f.x_l_r, z.x_f - f.x_f_r
        K_l0, K_f0 = f.K_l.copy(), f.K_f.copy()
        out = f.step(z)
        np.testing.assert_allclose(out.K_l, out.K_l.T, atol=1e-12)
        np.testing.assert_allclose(out.K_f, out.K_f.T, atol=1e-12)
        dV = 0.5 * e_l @ (out.K_l - K_l0) @ e_l + 0.5 * e_f @ (out.K_f - K_f0) @ e_f
        assert dV == pytest.approx(-f.Ts * out.lam[:6] @ out.beta[:6], rel=1e-9, abs=1e-15)


def test_reference_step_storage_change_is_covered_by_its_power_term(rng):
    """Discrete dissipativity of (4.25): the change of 1/2 e_l' K_l e_l caused by the Euler step of
    x_l^r never exceeds what omega books for it, -Ts lambda_3 beta_3 (with the second-order
    correction; without it the bound fails by 1/2 Ts^2 beta_3^2 x~' K_l x~)."""
    s = PassivitySettings()
    worst = -np.inf
    for _ in range(500):
        f = PassivityFilter(s, TS)
        A = rng.standard_normal((3, 3))
        K_l = A @ A.T * 100
        f.reset(rng.normal(0, 0.01, 3), rng.normal(0, 0.01, 3), K_l, np.eye(3) * 300)
        z = random_input(rng)
        z.K_l_d = K_l.copy()  # no stiffness change: only the reference moves
        e0 = z.x_l - f.x_l_r
        out = f.step(z)
        e1 = z.x_l - out.x_l_r
        dV = 0.5 * e1 @ K_l @ e1 - 0.5 * e0 @ K_l @ e0
        booked = -TS * out.lam[-3] * out.beta[-3]
        worst = max(worst, dV - booked)
    assert worst <= 1e-15


@pytest.mark.parametrize("layer", [True, False])
def test_with_the_layer_the_reference_is_never_sped_up_to_pay(layer):
    """In stick-slip contact the sampled f_e flips sign between samples. With the energy layer,
    lambda_4 > 0 (the sample pointing along x~_f) must not let the filter accelerate the follower
    reference to pay for other power: from beta_4 = 0 it rises only at the smoothed cost's pace
    (|p_4| / w of its maximum per period) and the slack takes the rest. The thesis' filter (no
    layer) does raise it. Catches the clamp of lambda_4 dropped."""
    s = PassivitySettings(beta_max=(316.0, 316.0, 75.0, 75.0, 0.0), energy_layer=layer)
    f = PassivityFilter(s, TS)
    u = np.array([0.0, 1.0, 0.0])
    K_f = np.eye(3) * 300
    f.reset(np.zeros(3), np.zeros(3), np.zeros((3, 3)), K_f)
    x_l = 0.004 * u  # the leader 4 mm ahead of the follower reference, along y
    zero, Z = np.zeros(3), np.zeros((3, 3))

    def step(f_e, xd_l):
        return f.step(PassivityInput(x_l, xd_l, zero, zero, f_e, Z, K_f, Z, np.eye(3) * 10.0))

    # friction opposing the catch-up: lambda_4 < 0, nothing else to pay with, beta_4 -> 0
    first = step(-1.0 * u, zero)
    assert first.beta[3] == pytest.approx(0.0, abs=1e-12)
    # the sample flips: lambda_4 = 1/2 f_e' x~ = 2e-3 > 0, and the leader moving along f_e
    # makes zeta = -f_e' xd_l = -0.01 W
    second = step(1.0 * u, 0.01 * u)
    assert second.lam[3] == pytest.approx(2e-3, rel=1e-9)
    if layer:
        assert second.beta[3] <= 10.0 / s.gain_smoothing * 75.0 + 1e-9
        # the slack covers zeta whole (the reference's power is not counted on), and omega
        # books what the reference really contributes
        assert second.slack == pytest.approx(0.01, rel=1e-6)
        assert second.omega == pytest.approx(-0.01 + second.lam[3] * second.beta[3], rel=1e-6)
    else:  # the thesis' filter pays with the reference: beta_4 = 0.01 / 2e-3
        assert second.beta[3] == pytest.approx(5.0, rel=1e-6)
        assert second.slack == pytest.approx(0.0, abs=1e-12)
