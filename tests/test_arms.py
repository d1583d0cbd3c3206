"""The three arm parts (ViperX 300 s-class, coop6, Gen3-class): each compiles on its own and has
the names, masses, geometry, limits, servos and gripper that SPECS.md and robots.py promise.

Every arm is attached, as the scene builder attaches it, to a frame in a wrapper spec (gravity
on, 2 ms step) under the prefix ``a/``.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from coopmanip.models.robots import ARMS, ArmSpec

PREFIX = "a/"
TIMESTEP = 0.002
ARM_NAMES = tuple(ARMS)

# Bodies that are the add-on gripper rather than the "bare arm" of the published mass: the
# fingers everywhere; for the Gen3 also the Robotiq-class gripper body (Kinova's 8.2 kg is the
# arm to the flange), while the ViperX's published link list already counts its gripper link.
GRIPPER_BODIES = {
    "vx300s": ("left_finger_link", "right_finger_link"),
    "coop6": ("left_finger_link", "right_finger_link"),
    "gen3": ("gripper_link", "left_finger_link", "right_finger_link"),
}

# SPECS.md: ViperX 300 s link masses [kg].
VX300S_LINK_MASSES = {
    "base_link": 0.969,
    "shoulder_link": 0.799,
    "upper_arm_link": 0.793,
    "upper_forearm_link": 0.322,
    "lower_forearm_link": 0.415,
    "wrist_link": 0.115,
    "gripper_link": 0.252,
}

# Where the home pose should put the tcp (brief): x forward, z up from the mount [m].
HOME_BOX = {
    "vx300s": ((0.40, 0.50), (0.25, 0.35)),
    "coop6": ((0.30, 0.40), (0.10, 0.30)),
    "gen3": ((0.45, 0.60), (0.30, 0.60)),
}


def build(name: str, *, floor_box: float | None = None, integrator: str = "euler"):
    """Compile arm ``name`` standalone, base_link on a fixed frame at the world origin.

    ``floor_box``: if given, a fixed box of this width [m] (along y) is put at the home tcp, for
    the fingers to close on.
    """
    spec = mujoco.MjSpec()
    spec.option.timestep = TIMESTEP
    spec.option.gravity = [0.0, 0.0, -9.81]
    spec.option.integrator = {
        "euler": mujoco.mjtIntegrator.mjINT_EULER,
        "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    }[integrator]
    frame = spec.worldbody.add_frame()
    child = mujoco.MjSpec.from_file(str(ARMS[name].path))
    frame.attach_body(child.body("base_link"), PREFIX, "")
    if floor_box is not None:
        pos = home_tcp(name)[0]
        spec.worldbody.add_geom(
            name="bar",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[0.01, floor_box / 2, 0.05],
            pos=pos,
            contype=1,
            conaffinity=1,
        )
    return spec.compile()


def qadr(model: mujoco.MjModel, joints) -> np.ndarray:
    return np.array([model.joint(PREFIX + j).qposadr[0] for j in joints])


def dadr(model: mujoco.MjModel, joints) -> np.ndarray:
    return np.array([model.joint(PREFIX + j).dofadr[0] for j in joints])


def torque_limit(model: mujoco.MjModel, joint: str) -> float:
    """The joint's actuator torque limit [N m]."""
    return float(model.jnt_actfrcrange[model.joint(PREFIX + joint).id][1])


def set_arm(model, data, spec: ArmSpec, q) -> None:
    data.qpos[qadr(model, spec.joints)] = q
    mujoco.mj_kinematics(model, data)


def home_tcp(name: str) -> tuple[np.ndarray, np.ndarray]:
    """Kinematic tcp position [m] (3,) and rotation (3, 3) at the registry home pose."""
    model = build(name)
    data = mujoco.MjData(model)
    set_arm(model, data, ARMS[name], ARMS[name].home)
    site = data.site(PREFIX + "tcp")
    return site.xpos.copy(), site.xmat.reshape(3, 3).copy()


def finger_gap(model, data) -> float:
    """Distance between the two finger pads' inner faces along the tcp y axis [m]."""
    y = data.site(PREFIX + "tcp").xmat.reshape(3, 3)[:, 1]
    left, right = data.geom(PREFIX + "left_pad"), data.geom(PREFIX + "right_pad")
    half = model.geom(PREFIX + "left_pad").size[1] + model.geom(PREFIX + "right_pad").size[1]
    return float((left.xpos - right.xpos) @ y - half)


def start_at_home(model, spec: ArmSpec, grip: float = 0.0) -> mujoco.MjData:
    data = mujoco.MjData(model)
    data.qpos[qadr(model, spec.joints)] = spec.home
    for j in spec.joints:
        data.ctrl[model.actuator(PREFIX + j).id] = data.qpos[model.joint(PREFIX + j).qposadr[0]]
    data.ctrl[model.actuator(PREFIX + spec.gripper_actuator).id] = grip
    mujoco.mj_forward(model, data)
    return data


# ---------------------------------------------------------------------------------------------
# Names, actuators, limits


@pytest.mark.parametrize("name", ARM_NAMES)
def test_naming_contract(name: str) -> None:
    spec = ARMS[name]
    model = build(name)
    root = model.body(PREFIX + spec.root_body)
    assert root.parentid[0] == 0 and root.jntnum[0] == 0, "base_link hangs on the world, no joint"
    assert model.site(PREFIX + spec.ee_site).bodyid[0] == model.body(PREFIX + "gripper_link").id
    assert model.njnt == spec.dof + 2 and model.nu == spec.dof + 1
    for j in spec.joints:
        joint = model.joint(PREFIX + j)
        act = model.actuator(PREFIX + j)
        assert joint.type[0] == mujoco.mjtJoint.mjJNT_HINGE
        assert act.trntype[0] == mujoco.mjtTrn.mjTRN_JOINT and act.trnid[0] == joint.id
        kp = act.gainprm[0]
        assert kp > 0 and act.biasprm[1] == -kp, f"{j}: a position servo"
        # force limit = the joint's torque limit, and the servo can use it
        lim = act.forcerange
        assert act.forcelimited[0] and model.jnt_actfrclimited[joint.id]
        np.testing.assert_allclose(lim, model.jnt_actfrcrange[joint.id])
        assert lim[0] == -lim[1] and lim[1] > 0
        # the control range is the joint range, so every target is reachable
        np.testing.assert_allclose(act.ctrlrange, joint.range, atol=1e-6)
        # well damped: joint damping plus any actuator kv, relative to critical damping
        # 2 sqrt(kp * armature) (a lower bound on the reflected inertia)
        damping = model.dof_damping[joint.dofadr[0]] - act.biasprm[2]
        assert damping > 0.3 * 2 * math.sqrt(kp * model.dof_armature[joint.dofadr[0]]), j
    for f in spec.finger_joints:
        assert model.joint(PREFIX + f).type[0] == mujoco.mjtJoint.mjJNT_SLIDE
    grip = model.actuator(PREFIX + spec.gripper_actuator)
    np.testing.assert_allclose(grip.ctrlrange, (0.0, 1.0))
    assert grip.trntype[0] == mujoco.mjtTrn.mjTRN_TENDON
    # the fingers are coupled: one equality constraint ties right_finger to left_finger
    assert model.neq == 1
    assert model.eq_type[0] == mujoco.mjtEq.mjEQ_JOINT


@pytest.mark.parametrize("name", ARM_NAMES)
def test_names_unique(name: str) -> None:
    model = build(name)
    for objtype, count in (
        (mujoco.mjtObj.mjOBJ_BODY, model.nbody),
        (mujoco.mjtObj.mjOBJ_JOINT, model.njnt),
        (mujoco.mjtObj.mjOBJ_GEOM, model.ngeom),
        (mujoco.mjtObj.mjOBJ_SITE, model.nsite),
        (mujoco.mjtObj.mjOBJ_ACTUATOR, model.nu),
    ):
        names = [mujoco.mj_id2name(model, objtype, i) for i in range(count)]
        names = [n for n in names if n and n != "world"]
        assert len(names) == len(set(names)), objtype
        assert all(n.startswith(PREFIX) for n in names), "every name carries the attach prefix"


def _deg(model, joint: str) -> np.ndarray:
    return np.degrees(model.joint(PREFIX + joint).range)


def test_vx300s_joint_limits_and_torques() -> None:
    model = build("vx300s")
    expected = {
        "waist": (-180, 180),
        "shoulder": (-101, 101),
        "elbow": (-101, 92),
        "forearm_roll": (-180, 180),
        "wrist_angle": (-107, 130),
        "wrist_rotate": (-180, 180),
    }
    for joint, rng in expected.items():
        np.testing.assert_allclose(_deg(model, joint), rng, atol=0.01, err_msg=joint)
    torque = {j: torque_limit(model, j) for j in expected}
    # Dynamixel stall torques: paired XM540s at shoulder and elbow, one XM430 at wrist rotate
    assert torque["shoulder"] == torque["elbow"] == 2 * torque["waist"]
    assert 3.5 < torque["wrist_rotate"] < torque["wrist_angle"] <= 11


def test_gen3_joint_limits_and_torques() -> None:
    model = build("gen3")
    for j in ("joint_1", "joint_3", "joint_5", "joint_7"):
        lo, hi = model.joint(PREFIX + j).range
        assert lo <= -2 * math.pi + 1e-4 and hi >= 2 * math.pi - 1e-4, f"{j} is continuous"
    for j, deg in (("joint_2", 128.9), ("joint_4", 147.8), ("joint_6", 120.3)):
        np.testing.assert_allclose(_deg(model, j), (-deg, deg), atol=0.01, err_msg=j)
    for i in range(1, 8):
        torque = torque_limit(model, f"joint_{i}")
        assert torque == (39.0 if i <= 4 else 9.0), f"joint_{i}"


def test_coop6_axes_and_servo_torques() -> None:
    """Joints yaw, pitch, pitch, roll, pitch, roll at the zero pose; servo-class torques."""
    model = build("coop6")
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    expected = ((0, 0, 1), (0, 1, 0), (0, 1, 0), (1, 0, 0), (0, 1, 0), (1, 0, 0))
    for j, axis in zip(ARMS["coop6"].joints, expected, strict=True):
        jid = model.joint(PREFIX + j).id
        np.testing.assert_allclose(np.abs(data.xaxis[jid]), axis, atol=1e-9, err_msg=j)
        assert 1.0 <= torque_limit(model, j) <= 12.0, j


# ---------------------------------------------------------------------------------------------
# Masses and geometry


@pytest.mark.parametrize("name", ARM_NAMES)
def test_masses(name: str) -> None:
    spec = ARMS[name]
    model = build(name)
    total = model.body_subtreemass[model.body(PREFIX + "base_link").id]
    gripper = sum(model.body(PREFIX + b).mass[0] for b in GRIPPER_BODIES[name])
    lo, hi = spec.mass_range
    assert lo <= total - gripper <= hi, f"bare arm {total - gripper:.3f} kg"
    assert 0.0 < gripper < 0.15 * total
    if name == "vx300s":
        for body, mass in VX300S_LINK_MASSES.items():
            assert model.body(PREFIX + body).mass[0] == pytest.approx(mass, rel=0.10), body
    if name == "gen3":
        assert gripper == pytest.approx(0.925, rel=0.10), "Robotiq 2F-85-class gripper"


def test_vx300s_geometry_at_zero_pose() -> None:
    """SPECS: shoulder axis 0.127 m up; upper arm 0.300 m up + 0.0596 m forward; elbow to wrist
    0.300 m; wrist to EE point 0.177 m; EE at about (0.536, 0, 0.427) m with all joints 0."""
    model = build("vx300s")
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)

    def anchor(j: str) -> np.ndarray:
        return data.xanchor[model.joint(PREFIX + j).id]

    np.testing.assert_allclose(anchor("shoulder"), (0, 0, 0.127), atol=1e-3)
    np.testing.assert_allclose(anchor("elbow") - anchor("shoulder"), (0.0596, 0, 0.3), atol=1e-3)
    np.testing.assert_allclose(anchor("wrist_angle") - anchor("elbow"), (0.3, 0, 0), atol=1e-3)
    tcp = data.site(PREFIX + "tcp")
    np.testing.assert_allclose(tcp.xpos - anchor("wrist_angle"), (0.177, 0, 0), atol=1e-3)
    np.testing.assert_allclose(tcp.xpos, (0.536, 0, 0.427), atol=2e-3)
    np.testing.assert_allclose(tcp.xmat.reshape(3, 3), np.eye(3), atol=1e-9)


def test_gen3_link_offsets_and_reach() -> None:
    """Candle pose (all zeros): base to joint 2 0.2848 m, joint 2 to 4 0.4208 m, joint 4 to 6
    0.3143 m, joint 6 to flange 0.1674 m; joint 2 to flange = the published 0.902 m reach."""
    model = build("gen3")
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)

    def anchor(i: int) -> np.ndarray:
        return data.xanchor[model.joint(PREFIX + f"joint_{i}").id]

    flange = data.xpos[model.body(PREFIX + "gripper_link").id]
    assert anchor(2)[2] == pytest.approx(0.2848, abs=1e-3)
    assert np.linalg.norm(anchor(4) - anchor(2)) == pytest.approx(0.4208, abs=2e-3)
    assert np.linalg.norm(anchor(6) - anchor(4)) == pytest.approx(0.3143, abs=2e-3)
    assert np.linalg.norm(flange - anchor(6)) == pytest.approx(0.1674, abs=2e-3)
    assert np.linalg.norm(flange - anchor(2)) == pytest.approx(ARMS["gen3"].reach, abs=3e-3)
    # candle: the chain stands straight up and the tcp's approach axis points up too
    assert abs(flange[0]) < 1e-3 and abs(flange[1]) < 0.03
    tcp_x = data.site(PREFIX + "tcp").xmat.reshape(3, 3)[:, 0]
    np.testing.assert_allclose(tcp_x, (0, 0, 1), atol=1e-6)


def test_coop6_reach_when_stretched() -> None:
    """About 0.55 m from the shoulder axis to the tcp with the arm stretched out level."""
    model = build("coop6")
    data = mujoco.MjData(model)
    spec = ARMS["coop6"]
    shoulder = model.joint(PREFIX + "shoulder").id
    # stretch: the shoulder tilts the upper arm level, the elbow lines the forearm up with it
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    up = data.xanchor[model.joint(PREFIX + "elbow").id] - data.xanchor[shoulder]
    tilt = math.atan2(up[2], up[0])
    set_arm(model, data, spec, (0.0, tilt, -tilt, 0.0, 0.0, 0.0))
    mujoco.mj_comPos(model, data)
    tcp = data.site(PREFIX + "tcp").xpos
    assert tcp[2] == pytest.approx(data.xanchor[shoulder][2], abs=1e-6)
    assert np.linalg.norm(tcp - data.xanchor[shoulder]) == pytest.approx(spec.reach, abs=0.01)


# ---------------------------------------------------------------------------------------------
# Home pose and servos


@pytest.mark.parametrize("name", ARM_NAMES)
def test_home_pose_is_level_forward_and_clear_of_limits(name: str) -> None:
    spec = ARMS[name]
    pos, rot = home_tcp(name)
    (xlo, xhi), (zlo, zhi) = HOME_BOX[name]
    assert xlo <= pos[0] <= xhi and zlo <= pos[2] <= zhi and abs(pos[1]) < 0.005, pos
    # tcp x along the mount's +x, z up, to within 0.5 deg
    np.testing.assert_allclose(rot, np.eye(3), atol=0.01)
    model = build(name)
    for j, q in zip(spec.joints, spec.home, strict=True):
        lo, hi = model.joint(PREFIX + j).range
        assert lo + 0.25 <= q <= hi - 0.25, f"{j} = {q} too close to its limits [{lo}, {hi}]"


@pytest.mark.parametrize("integrator", ["euler", "implicitfast"])
@pytest.mark.parametrize("name", ARM_NAMES)
def test_holds_home_under_gravity(name: str, integrator: str) -> None:
    """Position servos at ctrl = home hold the tcp within 1 cm for 3 s."""
    spec = ARMS[name]
    model = build(name, integrator=integrator)
    data = start_at_home(model, spec)
    target = data.site(PREFIX + "tcp").xpos.copy()
    worst = 0.0
    for _ in range(int(3.0 / TIMESTEP)):
        mujoco.mj_step(model, data)
        worst = max(worst, float(np.linalg.norm(data.site(PREFIX + "tcp").xpos - target)))
    assert np.all(np.isfinite(data.qpos))
    assert worst < 0.01, f"tcp drifted {worst * 1000:.1f} mm"
    assert np.abs(data.qvel).max() < 1e-3, "settled"


@pytest.mark.parametrize("name", ARM_NAMES)
def test_servo_step_response_is_damped(name: str) -> None:
    """A 0.1 rad step on every arm joint settles within 1 s and overshoots by < 30 %."""
    spec = ARMS[name]
    model = build(name)
    data = start_at_home(model, spec)
    # settle the gravity sag first, then step
    for _ in range(500):
        mujoco.mj_step(model, data)
    adr = qadr(model, spec.joints)
    start = data.qpos[adr].copy()
    ids = [model.actuator(PREFIX + j).id for j in spec.joints]
    data.ctrl[ids] += 0.1
    trace = []
    for _ in range(int(1.5 / TIMESTEP)):
        mujoco.mj_step(model, data)
        trace.append(data.qpos[adr] - start)
    trace = np.array(trace)
    final = trace[-1]
    np.testing.assert_allclose(final, 0.1, atol=0.02)
    overshoot = trace.max(axis=0) - final
    assert np.all(overshoot < 0.03), overshoot
    settled = np.abs(trace[int(1.0 / TIMESTEP) :] - final).max(axis=0)
    assert np.all(settled < 0.005), settled


@pytest.mark.parametrize("name", ARM_NAMES)
def test_gripper_closes_and_opens(name: str) -> None:
    spec = ARMS[name]
    model = build(name)
    data = start_at_home(model, spec, grip=0.0)
    grip = model.actuator(PREFIX + spec.gripper_actuator).id
    left, right = qadr(model, spec.finger_joints)
    assert finger_gap(model, data) == pytest.approx(0.08, abs=1e-3)
    data.ctrl[grip] = 1.0
    for _ in range(int(1.0 / TIMESTEP)):
        mujoco.mj_step(model, data)
    assert finger_gap(model, data) == pytest.approx(0.03, abs=3e-3)
    assert data.qpos[left] == pytest.approx(data.qpos[right], abs=5e-4), "fingers coupled"
    data.ctrl[grip] = 0.0
    for _ in range(int(1.0 / TIMESTEP)):
        mujoco.mj_step(model, data)
    assert finger_gap(model, data) == pytest.approx(0.08, abs=3e-3)


@pytest.mark.parametrize("name", ARM_NAMES)
def test_fingers_close_on_a_4cm_bar(name: str) -> None:
    """Closing on a 0.04 m bar, the pads stop on it and press it from both sides."""
    spec = ARMS[name]
    model = build(name, floor_box=0.04)
    data = start_at_home(model, spec, grip=1.0)
    for _ in range(int(1.0 / TIMESTEP)):
        mujoco.mj_step(model, data)
    gap = finger_gap(model, data)
    assert 0.036 < gap < 0.041, gap
    bar = model.geom("bar").id
    touching = set()
    for c in data.contact[: data.ncon]:
        if bar in (c.geom1, c.geom2):
            other = c.geom2 if c.geom1 == bar else c.geom1
            touching.add(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, other))
    assert touching == {PREFIX + "left_pad", PREFIX + "right_pad"}


# ---------------------------------------------------------------------------------------------
# Reach (numerical IK)


def _best_ik_error(name: str, target: np.ndarray, seeds: int = 8) -> float:
    """Smallest tcp position error [m] that damped least squares on mj_jacSite reaches from
    several seeds inside the joint limits (position only, orientation free)."""
    spec = ARMS[name]
    model = build(name)
    data = mujoco.MjData(model)
    dof = dadr(model, spec.joints)
    lo = np.array([model.joint(PREFIX + j).range[0] for j in spec.joints])
    hi = np.array([model.joint(PREFIX + j).range[1] for j in spec.joints])
    site = model.site(PREFIX + "tcp").id
    rng = np.random.default_rng(0)
    starts = [np.array(spec.home), np.zeros(spec.dof)]
    starts += [rng.uniform(0.6 * lo, 0.6 * hi) for _ in range(seeds - 2)]
    jac = np.zeros((3, model.nv))
    best = math.inf
    for q in starts:
        for _ in range(300):
            set_arm(model, data, spec, q)
            err = target - data.site_xpos[site]
            if np.linalg.norm(err) < 1e-4:
                break
            mujoco.mj_comPos(model, data)
            mujoco.mj_jacSite(model, data, jac, None, site)
            j = jac[:, dof]
            dq = j.T @ np.linalg.solve(j @ j.T + 1e-4 * np.eye(3), err)
            q = np.clip(q + dq, lo, hi)
        set_arm(model, data, spec, q)
        best = min(best, float(np.linalg.norm(target - data.site_xpos[site])))
    return best


@pytest.mark.parametrize("azimuth", [0.0, 0.8])
def test_vx300s_reaches_0_70_not_0_80(azimuth: float) -> None:
    """Reach, where "from its mount" means the horizontal distance from the mount origin, at the
    shoulder axis's height (0.127 m), in a horizontal direction ``azimuth`` [rad] from the
    mount's +x. The ViperX 300 s (published reach 0.75 m) reaches a point 0.70 m out and
    cannot reach one 0.80 m out."""
    direction = np.array([math.cos(azimuth), math.sin(azimuth), 0.0])
    shoulder_height = np.array([0.0, 0.0, 0.127])
    assert _best_ik_error("vx300s", shoulder_height + 0.70 * direction) < 1e-3
    assert _best_ik_error("vx300s", shoulder_height + 0.80 * direction) > 0.01
