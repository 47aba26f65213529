"""An arm from the user's own MJCF file, registered as a model (``model.name = "my_arm"``).

    blf-mujoco run examples/my_arm.toml --plugin examples/my_arm.py

The file must follow the arm conventions (hinge or slide joints only, one gear-1 <motor> per
joint in joint order): blf-mujoco sets the motors' ctrlrange to the scenario's tau_d.
"""

from pathlib import Path

import mujoco

from blf_mujoco.arms import register_model

HERE = Path(__file__).resolve().parent


@register_model("my_arm", "a two-joint arm from examples/my_arm.xml")
def build_my_arm(params) -> mujoco.MjSpec:
    return mujoco.MjSpec.from_file(str(HERE / "my_arm.xml"))
