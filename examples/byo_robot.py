"""Bring your own robot: load an MJCF file from disk as one member of a team.

Here the file is one of our own (the ViperX 300 s-class arm), loaded through exactly the path a
user's file would take; point ``path`` at your own model (a MuJoCo Menagerie arm, say) and name
its base body, EE site and arm joints. Each arm joint needs a position actuator of the same name.

Run: ``python examples/byo_robot.py``
"""

from __future__ import annotations

import mujoco

from coopmanip import CustomRobot, RobotConfig, SceneConfig, build_scene
from coopmanip.models.robots import arm_spec

ours = arm_spec("vx300s")  # our file, used as if it were yours
my_arm = CustomRobot(
    path=ours.path,                 # any MJCF file on your disk
    base_body="base_link",          # the body attached to the world
    ee_site="tcp",                  # tool centre point: x approach, y closing, z up
    arm_joints=("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate"),
    home=ours.home,                 # [rad]
    gripper_actuator="gripper",     # closes at its range's high end (gripper_closed); or None
    kind="fixed",                   # 'fixed' or 'legged' run in an env
)
scene = SceneConfig(
    robots=(
        RobotConfig("mine", custom=my_arm, pos=(-0.82, 0.0), yaw=0.0),
        RobotConfig("r2", base="pedestal", arm="vx300s", pos=(0.82, 0.0), yaw=3.14159),
    ),
    start="free",
)
model = build_scene(scene)
data = mujoco.MjData(model)
mujoco.mj_resetDataKeyframe(model, data, model.key("start").id)
mujoco.mj_forward(model, data)
print("robots:", [r.name for r in scene.robots])
print("mine/tcp at", data.site("mine/tcp").xpos.round(3))
print("bodies:", model.nbody, "actuators:", model.nu)
