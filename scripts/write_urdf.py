"""Write the URDF of the shipped arms into src/bilateral/data/ (run after changing their parameters;
tests/models/test_urdf.py checks the files against the parameters)."""

from pathlib import Path

from bilateral.models.robot3dof import omega3_like, omega7_like
from bilateral.models.urdf import arm_urdf

DATA = Path(__file__).resolve().parents[1] / "src" / "bilateral" / "data"

if __name__ == "__main__":
    for params in (omega7_like(), omega3_like()):
        path = DATA / f"{params.name.replace('-', '_')}.urdf"
        path.write_text(arm_urdf(params))
        print(f"written {path}")
