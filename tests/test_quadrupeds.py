"""The two quadruped parts: they compile, match SPECS.md, and stand under a joint PD hold."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from coopmanip.models.robots import FOOT_GEOMS, LEG_JOINTS, LEG_NAMES, base_spec

# Figures from /work/shared/SPECS.md: hip position (x, y), thigh lateral offset, thigh and calf
# lengths, foot radius, joint ranges [rad], torque limits per joint kind [N m].
SPEC = {
    "a1": dict(
        hip=(0.1805, 0.047), thigh_off=0.0838, thigh=0.20, calf=0.20, foot_r=0.02,
        ranges={"hip": (-46.0, 46.0), "thigh": (-60.0, 240.0), "calf": (-154.5, -52.5)},
        torque={"hip": 33.5, "thigh": 33.5, "calf": 33.5},
        mass=(12.5, 13.9), inertia=(0.132, 0.3475, 0.3775), arm_mass=2.0,
    ),
    "aliengo": dict(
        hip=(0.2407, 0.051), thigh_off=0.0868, thigh=0.25, calf=0.25, foot_r=0.0265,
        ranges={"hip": (-70.0, 70.0), "thigh": (-120.0, 240.0), "calf": (-159.0, -37.0)},
        torque={"hip": 35.28, "thigh": 35.28, "calf": 44.4},
        mass=(21.0, 22.0), inertia=(0.0509, 0.640, 0.657), arm_mass=3.7,
    ),
}
ROBOTS = tuple(SPEC)


def _wrapped(name: str, payload: float = 0.0) -> mujoco.MjModel:
    """The part attached as ``r1/`` in a tiny scene of our own: a floor, elliptic cones."""
    bs = base_spec(name)
    spec = mujoco.MjSpec()
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[5.0, 5.0, 0.1])
    child = mujoco.MjSpec.from_file(str(bs.path))
    if payload > 0:
        # an arm-sized point mass 0.15 m above the mount, welded to the trunk
        mount = child.site(bs.mount_site)
        body = child.body(bs.root_body).add_body(
            name="payload", pos=np.asarray(mount.pos) + [0.0, 0.0, 0.15]
        )
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.03], mass=payload,
                      contype=0, conaffinity=0)
    frame = spec.worldbody.add_frame(pos=[0.0, 0.0, bs.height])
    frame.attach_body(child.body(bs.root_body), "r1/", "")
    return spec.compile()


def _pd_stand(model: mujoco.MjModel, name: str, seconds: float) -> tuple[float, float]:
    """Hold the legs at ``home`` with a joint PD; lowest trunk height [m], largest tilt [deg]."""
    bs = base_spec(name)
    data = mujoco.MjData(model)
    mujoco.mj_resetData(model, data)
    qadr = np.array([model.joint(f"r1/{j}").qposadr[0] for j in LEG_JOINTS])
    vadr = np.array([model.joint(f"r1/{j}").dofadr[0] for j in LEG_JOINTS])
    act = np.array([model.actuator(f"r1/{j}").id for j in LEG_JOINTS])
    home = np.array(bs.home)
    data.qpos[qadr] = home
    trunk = model.body("r1/trunk").id
    lo = model.actuator_ctrlrange[act, 0]
    hi = model.actuator_ctrlrange[act, 1]
    kp, kd = 80.0, 2.0
    zmin, tilt = math.inf, 0.0
    for _ in range(int(seconds / model.opt.timestep)):
        tau = kp * (home - data.qpos[qadr]) - kd * data.qvel[vadr]
        data.ctrl[act] = np.clip(tau, lo, hi)
        mujoco.mj_step(model, data)
        zmin = min(zmin, float(data.xpos[trunk, 2]))
        up = data.xmat[trunk].reshape(3, 3)[2, 2]
        tilt = max(tilt, math.degrees(math.acos(min(1.0, up))))
    return zmin, tilt


@pytest.mark.parametrize("name", ROBOTS)
def test_compiles_standalone_with_unique_names(name: str) -> None:
    model = mujoco.MjModel.from_xml_path(str(base_spec(name).path))
    for objtype, count in (
        (mujoco.mjtObj.mjOBJ_BODY, model.nbody),
        (mujoco.mjtObj.mjOBJ_JOINT, model.njnt),
        (mujoco.mjtObj.mjOBJ_GEOM, model.ngeom),
        (mujoco.mjtObj.mjOBJ_SITE, model.nsite),
        (mujoco.mjtObj.mjOBJ_ACTUATOR, model.nu),
        (mujoco.mjtObj.mjOBJ_SENSOR, model.nsensor),
    ):
        names = [mujoco.mj_id2name(model, objtype, i) for i in range(count)]
        named = [n for n in names if n]
        assert len(named) == len(set(named)), f"duplicate {objtype} names in {name}"
    assert model.joint("root").type[0] == mujoco.mjtJoint.mjJNT_FREE
    assert model.body("trunk").id == model.jnt_bodyid[model.joint("root").id]
    assert {model.actuator(i).name for i in range(model.nu)} == set(LEG_JOINTS)
    for i in range(model.nu):
        assert model.actuator_trntype[i] == mujoco.mjtTrn.mjTRN_JOINT
        assert model.joint(model.actuator_trnid[i, 0]).name == model.actuator(i).name
        assert model.actuator_gainprm[i, 0] == 1.0 and model.actuator_biastype[i] == 0
    for site in ("arm_mount", "imu"):
        assert model.site(site).bodyid[0] == model.body("trunk").id


@pytest.mark.parametrize("name", ROBOTS)
def test_mass_and_trunk_inertia_match_specs(name: str) -> None:
    sp = SPEC[name]
    model = mujoco.MjModel.from_xml_path(str(base_spec(name).path))
    total = float(model.body_subtreemass[model.body("trunk").id])
    lo, hi = sp["mass"]
    assert abs(total - (lo + hi) / 2) <= 0.1 * (lo + hi) / 2
    assert lo <= total <= hi
    assert base_spec(name).mass_range == (lo, hi)
    np.testing.assert_allclose(model.body_inertia[model.body("trunk").id], sp["inertia"],
                               rtol=1e-6)


@pytest.mark.parametrize("name", ROBOTS)
def test_link_lengths_ranges_and_torques(name: str) -> None:
    sp = SPEC[name]
    model = mujoco.MjModel.from_xml_path(str(base_spec(name).path))
    for leg in LEG_NAMES:
        sx = 1.0 if leg[0] == "F" else -1.0
        sy = 1.0 if leg[1] == "L" else -1.0
        np.testing.assert_allclose(model.body(f"{leg}_hip").pos,
                                   [sx * sp["hip"][0], sy * sp["hip"][1], 0.0], atol=1e-9)
        np.testing.assert_allclose(model.body(f"{leg}_thigh").pos, [0, sy * sp["thigh_off"], 0],
                                   atol=1e-9)
        np.testing.assert_allclose(model.body(f"{leg}_calf").pos, [0, 0, -sp["thigh"]],
                                   atol=1e-9)
        foot = model.geom(f"{leg}_foot")
        assert foot.type[0] == mujoco.mjtGeom.mjGEOM_SPHERE
        assert model.body(foot.bodyid[0]).name == f"{leg}_calf"
        np.testing.assert_allclose(foot.pos, [0, 0, -sp["calf"]], atol=1e-9)
        assert foot.size[0] == pytest.approx(sp["foot_r"])
        assert foot.friction[0] == pytest.approx(0.8, abs=0.1)
        assert foot.priority[0] > 0
        np.testing.assert_allclose(model.joint(f"{leg}_hip").axis, [1, 0, 0])
        for kind in ("thigh", "calf"):
            np.testing.assert_allclose(model.joint(f"{leg}_{kind}").axis, [0, 1, 0])
        for kind, (rlo, rhi) in sp["ranges"].items():
            j = model.joint(f"{leg}_{kind}")
            assert j.limited[0]
            np.testing.assert_allclose(j.range, np.radians([rlo, rhi]), atol=2e-4)
            lim = sp["torque"][kind]
            np.testing.assert_allclose(model.actuator(f"{leg}_{kind}").ctrlrange, [-lim, lim])
            np.testing.assert_allclose(model.jnt_actfrcrange[j.id], [-lim, lim])
            assert 0.005 <= j.armature[0] <= 0.03


@pytest.mark.parametrize("name", ROBOTS)
def test_home_pose_puts_feet_on_the_floor_at_nominal_height(name: str) -> None:
    bs = base_spec(name)
    model = _wrapped(name)
    data = mujoco.MjData(model)
    for j, q in zip(bs.joints, bs.home, strict=True):
        data.qpos[model.joint(f"r1/{j}").qposadr[0]] = q
    mujoco.mj_forward(model, data)
    assert data.xpos[model.body("r1/trunk").id, 2] == pytest.approx(bs.height)
    for foot in FOOT_GEOMS:
        g = model.geom(f"r1/{foot}")
        assert data.geom_xpos[g.id, 2] - g.size[0] == pytest.approx(0.0, abs=2e-3)
    lo, hi = {"a1": (0.27, 0.30), "aliengo": (0.38, 0.40)}[name]
    assert lo <= bs.height <= hi
    # the mount is on top of the trunk box, the imu at its centre
    box = model.geom("r1/trunk")
    mount = model.site("r1/arm_mount")
    assert mount.pos[2] == pytest.approx(box.size[2], abs=1e-6)
    np.testing.assert_allclose(model.site("r1/imu").pos, 0.0)


@pytest.mark.parametrize("payload", [False, True])
@pytest.mark.parametrize("name", ROBOTS)
def test_stands_under_joint_pd_hold(name: str, payload: bool) -> None:
    mass = SPEC[name]["arm_mass"] if payload else 0.0
    model = _wrapped(name, payload=mass)
    zmin, tilt = _pd_stand(model, name, seconds=5.0)
    assert zmin > 0.8 * base_spec(name).height
    assert tilt < 10.0
