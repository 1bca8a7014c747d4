"""The URDF-backed arm against the closed form of appendix A: same H_q, g_q, C_q qd, J and the
task-space H, C, C xd, g, D at random states, to 1e-9 (Pinocchio computes them another way:
CRBA, RNEA, frame Jacobians)."""

from importlib import resources

import numpy as np
import pytest

from bilateral.errors import InputError
from bilateral.models.robot3dof import omega3_like, omega7_like, task_space_terms
from bilateral.models.urdf import UrdfArm, arm_urdf

pytest.importorskip("pinocchio")

ARMS = [omega7_like(), omega3_like()]


def test_shipped_urdf_files_match_the_parameters():
    """Regenerate with scripts/write_urdf.py."""
    for p in ARMS:
        text = resources.files("bilateral").joinpath(f"data/{p.name.replace('-', '_')}.urdf").read_text()
        assert text == arm_urdf(p)


@pytest.mark.parametrize("p", ARMS, ids=lambda p: p.name)
def test_urdf_model_matches_the_closed_form(p):
    """Catches: an axis sign (q2 about +y lowers the arm), a mass at the wrong point, the rotor
    inertia (armature) or the joint damping left out, gravity of the wrong sign."""
    arm = UrdfArm(resources.files("bilateral").joinpath(f"data/{p.name.replace('-', '_')}.urdf"), p.rotor_inertia)
    rng = np.random.default_rng(0)
    for _ in range(25):
        q = np.array([rng.uniform(-np.pi, np.pi), rng.uniform(-0.6, 1.2), rng.uniform(-2.6, -0.4)])
        qd = rng.uniform(-2.0, 2.0, 3)
        a = task_space_terms(p, q, qd, coriolis_matrix=True)
        b = arm.task_space_terms(q, qd, coriolis_matrix=True)
        for name in ("x", "xd", "J", "H_q", "g_q", "H", "C", "Cxd", "g", "D", "B"):
            np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=0, atol=1e-9, err_msg=name)
        assert abs(a.U - b.U) < 1e-9


def test_urdf_bad_input():
    with pytest.raises(InputError, match="urdf"):
        UrdfArm("<robot name='x'><link name='a'/></robot>")
    with pytest.raises(InputError, match="handle"):
        UrdfArm(arm_urdf(omega7_like()), handle="tool")
    with pytest.raises(InputError, match="rotor_inertia"):
        UrdfArm(arm_urdf(omega7_like()), rotor_inertia=[1.0, 2.0])
    arm = UrdfArm.from_params(omega7_like())
    with pytest.raises(InputError, match="singularity"):
        arm.task_space_terms([0.0, 0.3, 0.0], [0.0, 0.0, 0.0])  # stretched arm
