# Two Go2-like quadrupeds, each carrying a ViperX-like arm, around one bar: a bring-your-own
# team from files in MuJoCo Menagerie's conventions (base and arm in separate files, composed
# at the base's mount site). Used as `--scene examples/menagerie_style/team.yaml` or
# gym.make(..., scene="examples/menagerie_style/team.yaml").
name: menagerie-pair
base_fidelity: gait
robots:
  - name: r1
    pos: [-0.82, 0.0]
    yaw: 0.0
    custom: &go2_vx300s
      kind: legged
      path: go2_like.xml
      base_body: base
      leg_joints: [FR_hip_joint, FR_thigh_joint, FR_calf_joint, FL_hip_joint, FL_thigh_joint,
                   FL_calf_joint, RR_hip_joint, RR_thigh_joint, RR_calf_joint, RL_hip_joint,
                   RL_thigh_joint, RL_calf_joint]
      actuators: {FR_hip_joint: FR_hip, FR_thigh_joint: FR_thigh, FR_calf_joint: FR_calf,
                  FL_hip_joint: FL_hip, FL_thigh_joint: FL_thigh, FL_calf_joint: FL_calf,
                  RR_hip_joint: RR_hip, RR_thigh_joint: RR_thigh, RR_calf_joint: RR_calf,
                  RL_hip_joint: RL_hip, RL_thigh_joint: RL_thigh, RL_calf_joint: RL_calf}
      arm_path: vx300s_like.xml
      mount_site: arm_mount
      arm_joints: [waist, shoulder, elbow, forearm_roll, wrist_angle, wrist_rotate]
      ee_site: pinch
      gripper_actuator: gripper
      gripper_closed: low
      finger_joints: [left_finger, right_finger]
  - name: r2
    pos: [0.82, 0.0]
    yaw: 3.14159265
    custom: *go2_vx300s
object: {shape: bar, mass: 0.5}
