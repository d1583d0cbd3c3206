"""Legged locomotion on torque-driven legs with real foot contacts (short versions of the
benchmark's cases; ``benchmarks/locomotion.py`` runs the full ones)."""

from __future__ import annotations

import collections
import math
from dataclasses import replace

import mujoco
import numpy as np
import pytest

from coopmanip.controllers.locomotion import (
    BaseState,
    GaitConfig,
    LeggedController,
    gait_config,
    is_fallen,
)
from coopmanip.errors import ConfigError, InvalidState, UnknownNameError
from coopmanip.models.config import RobotConfig, SceneConfig
from coopmanip.models.robots import LEG_NAMES, base_spec
from coopmanip.models.scene import build_scene, reset_to_start, scene_layout

ARMS = {"a1": "coop6", "aliengo": "vx300s"}


class World:
    """One legged robot carrying its paper arm; the object and its stand moved out of the way."""

    def __init__(self, base: str, config: GaitConfig | None = None) -> None:
        cfg = SceneConfig((RobotConfig("r1", base, ARMS[base]),), start="free")
        self.model = m = build_scene(cfg)
        layout = scene_layout(cfg)
        self.data = d = mujoco.MjData(m)
        reset_to_start(m, d)
        oj = m.joint(layout.object_joint)
        d.qpos[oj.qposadr[0] : oj.qposadr[0] + 3] = [-6.0, -6.0, 0.05]
        stand = m.body(layout.stand_body).id
        for g in range(m.ngeom):
            if m.geom_bodyid[g] == stand:
                m.geom_contype[g] = m.geom_conaffinity[g] = 0
        mujoco.mj_forward(m, d)
        self.spec = base_spec(base)
        self.ctrl = LeggedController(m, "r1/", self.spec, config)
        self.ctrl.reset(d)
        rl = layout.robots[0]
        self.tcp = m.site(rl.ee_site).id
        self.trunk = m.body(rl.base_body).id
        self.arm_act = np.array([m.actuator(a).id for a in rl.arm_actuators])
        self.arm_home = np.array(rl.arm_home)

    def ee_force(self, f) -> None:
        """A world force [N] at the tcp point, as xfrc_applied on the tcp's body."""
        m, d = self.model, self.data
        b = m.site_bodyid[self.tcp]
        d.xfrc_applied[b, :3] += f
        d.xfrc_applied[b, 3:] += np.cross(d.site_xpos[self.tcp] - d.xipos[b], f)

    def run(self, seconds: float, cmd=(0.0, 0.0, 0.0), disturb=None, estimate=None,
            arm=None) -> tuple[np.ndarray, float | None]:
        """Step ``seconds``; the log rows are (t, x, y, yaw, z); the time of a fall or None.

        ``estimate``: None (the controller reads the free joint), ``'state'`` (a BaseState
        copied from the free joint) or ``'imu'`` (the pose with the IMU's velocities)."""
        m, d, c = self.model, self.data, self.ctrl
        n = int(round(seconds / m.opt.timestep))
        log = np.zeros((n, 5))
        c.set_command(*cmd)
        for k in range(n):
            d.xfrc_applied[:] = 0.0
            if disturb is not None:
                disturb(self, d.time)
            if arm is not None:
                d.ctrl[self.arm_act] = arm(d.time)
            bs = None
            if estimate == "state":
                bs = BaseState.from_data(m, d, "r1/root")
            elif estimate == "imu":
                bs = BaseState.from_imu(m, d, "r1/", d.qpos[0:3], d.qpos[3:7])
            c.compute(d, bs)
            mujoco.mj_step(m, d)
            xm = d.xmat[self.trunk]
            log[k] = (d.time, *d.xpos[self.trunk, :2], math.atan2(xm[3], xm[0]),
                      d.xpos[self.trunk, 2])
            if c.is_fallen(d):
                return log[: k + 1], float(d.time)
        return log, None


def cycle_rms(log: np.ndarray, cmd, period: float, t0: float) -> tuple[float, float]:
    """RMS over whole gait cycles after ``t0`` of the cycle-averaged velocity error (heading
    frame, vector norm) [m/s] and yaw-rate error [rad/s]."""
    dt = log[1, 0] - log[0, 0]
    n = int(round(period / dt))
    s0 = int(np.searchsorted(log[:, 0], t0))
    lin, yaw = [], []
    for s in range(s0, len(log) - n, n):
        e = s + n
        yw = np.unwrap(log[s : e + 1, 3])
        ym = 0.5 * (yw[0] + yw[-1])
        dx, dy = log[e, 1] - log[s, 1], log[e, 2] - log[s, 2]
        vx = (math.cos(ym) * dx + math.sin(ym) * dy) / period
        vy = (-math.sin(ym) * dx + math.cos(ym) * dy) / period
        lin.append(math.hypot(vx - cmd[0], vy - cmd[1]))
        yaw.append((yw[-1] - yw[0]) / period - cmd[2])
    assert len(lin) >= 5, "too few gait cycles to judge"
    return float(np.sqrt(np.mean(np.square(lin)))), float(np.sqrt(np.mean(np.square(yaw))))


@pytest.fixture(scope="module")
def bare_a1() -> tuple[mujoco.MjModel, LeggedController]:
    """The A1 part alone on a floor (no arm), attached as ``r1/``."""
    bs = base_spec("a1")
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[5.0, 5.0, 0.1])
    child = mujoco.MjSpec.from_file(str(bs.path))
    spec.worldbody.add_frame(pos=[0, 0, bs.height]).attach_body(child.body("trunk"), "r1/", "")
    model = spec.compile()
    return model, LeggedController(model, "r1/", bs)


# ----------------------------------------------------------------------------- unit level


@pytest.mark.parametrize("base", ["a1", "aliengo"])
def test_leg_kinematics_match_mujoco(base: str) -> None:
    bs = base_spec(base)
    spec = mujoco.MjSpec()
    child = mujoco.MjSpec.from_file(str(bs.path))
    spec.worldbody.add_frame().attach_body(child.body("trunk"), "r1/", "")
    m = spec.compile()
    d = mujoco.MjData(m)
    ctrl = LeggedController(m, "r1/", bs)
    rng = np.random.default_rng(3)
    qadr = [m.joint(f"r1/{j}").qposadr[0] for j in bs.joints]
    for _ in range(5):
        d.qpos[3:7] = rng.normal(size=4)
        d.qpos[3:7] /= np.linalg.norm(d.qpos[3:7])
        q = np.array(bs.home) + rng.normal(scale=0.4, size=12)
        d.qpos[qadr] = q
        mujoco.mj_forward(m, d)
        p, J = ctrl.leg_kinematics(q)
        R = d.xmat[ctrl.trunk].reshape(3, 3)
        for i, leg in enumerate(LEG_NAMES):
            g = m.geom(f"r1/{leg}_foot").id
            np.testing.assert_allclose(p[i], R.T @ (d.geom_xpos[g] - d.xpos[ctrl.trunk]),
                                       atol=1e-12)
            jac = np.zeros((3, m.nv))
            mujoco.mj_jac(m, d, jac, None, d.geom_xpos[g], m.geom_bodyid[g])
            dofs = [m.joint(f"r1/{leg}_{k}").dofadr[0] for k in ("hip", "thigh", "calf")]
            np.testing.assert_allclose(J[i], R.T @ jac[:, dofs], atol=1e-12)


def test_inertial_model_excludes_the_arm() -> None:
    w = World("a1")
    m = w.model
    arm = m.body("r1/arm/base_link").id
    assert w.ctrl.arm_mass == pytest.approx(m.body_subtreemass[arm])
    assert w.ctrl.mass + w.ctrl.arm_mass == pytest.approx(m.body_subtreemass[w.trunk])
    assert w.ctrl.mass == pytest.approx(12.776, abs=1e-6)
    assert np.all(np.linalg.eigvalsh(w.ctrl.inertia) > 0.1)


def test_arm_wrench_reads_the_arm_weight_and_an_ee_force() -> None:
    w = World("a1")
    w.run(1.0)
    g = 9.81 * w.ctrl.arm_mass
    wr = w.ctrl.arm_wrench(w.data)
    np.testing.assert_allclose(wr[:3], [0.0, 0.0, -g], atol=0.05 * g)
    # standing still, the torque about the mount is the arm's weight at its centre of mass
    d, m = w.data, w.model
    lever = d.subtree_com[m.body("r1/arm/base_link").id] - d.site_xpos[m.site("r1/arm_mount").id]
    np.testing.assert_allclose(wr[3:], np.cross(lever, [0.0, 0.0, -g]), atol=0.05)
    w.run(0.5, disturb=lambda s, t: s.ee_force(np.array([0.0, 10.0, 0.0])))
    wr = w.ctrl.arm_wrench(w.data)
    np.testing.assert_allclose(wr[:3], [0.0, 10.0, -g], atol=0.1 * g)


def test_bad_inputs_get_typed_errors(bare_a1) -> None:
    model, ctrl = bare_a1
    with pytest.raises(ConfigError, match="duty"):
        GaitConfig(duty=0.4)
    with pytest.raises(ConfigError, match="period"):
        GaitConfig(period=-1.0)
    with pytest.raises(ConfigError, match="qp_weights"):
        GaitConfig(qp_weights=(1.0, 1.0))
    with pytest.raises(UnknownNameError, match="'a1', 'aliengo'"):
        gait_config("husky")
    with pytest.raises(ConfigError, match="legged"):
        LeggedController(model, "r1/", base_spec("husky"))
    with pytest.raises(UnknownNameError, match="r2/trunk"):
        LeggedController(model, "r2/", base_spec("a1"))
    with pytest.raises(InvalidState, match="finite"):
        ctrl.set_command(float("nan"), 0.0, 0.0)
    with pytest.raises(InvalidState, match="pos"):
        BaseState(np.zeros(2), np.array([1.0, 0, 0, 0]), np.zeros(3), np.zeros(3))
    with pytest.raises(InvalidState, match="lin_vel"):
        BaseState(np.zeros(3), np.array([1.0, 0, 0, 0]), np.array([0, np.inf, 0]), np.zeros(3))
    data = mujoco.MjData(model)
    ctrl.reset(data)
    with pytest.raises(InvalidState, match="external_wrench"):
        ctrl.compute(data, external_wrench=np.zeros(5))


def test_commands_are_clipped_to_the_safe_limits(bare_a1) -> None:
    _, ctrl = bare_a1
    ctrl.set_command(1.0, -1.0, 2.0)
    np.testing.assert_allclose(ctrl.command, [0.4, -0.3, 0.5])
    ctrl.set_command(-0.1, 0.1, -0.2)
    np.testing.assert_allclose(ctrl.command, [-0.1, 0.1, -0.2])


def test_fall_detection(bare_a1) -> None:
    model, ctrl = bare_a1
    data = mujoco.MjData(model)
    bs = base_spec("a1")
    mujoco.mj_forward(model, data)
    assert not ctrl.is_fallen(data) and not is_fallen(model, data, "r1/", bs)
    data.qpos[2] = 0.4 * bs.height
    mujoco.mj_forward(model, data)
    assert ctrl.is_fallen(data) and is_fallen(model, data, "r1/", bs)
    data.qpos[2] = bs.height
    ang = math.radians(50.0)
    data.qpos[3:7] = [math.cos(ang / 2), math.sin(ang / 2), 0.0, 0.0]
    mujoco.mj_forward(model, data)
    assert ctrl.is_fallen(data) and is_fallen(model, data, "r1/", bs)


# ----------------------------------------------------------------------------- behaviour


def test_zero_twist_stands_still_on_four_feet_from_an_estimate() -> None:
    w = World("a1")
    log, fell = w.run(5.0, estimate="state")
    assert fell is None
    assert not w.ctrl.walking
    assert np.hypot(*(log[-1, 1:3] - log[0, 1:3])) < 0.02
    assert abs(log[-1, 3] - log[0, 3]) < 0.02
    assert abs(log[-1, 4] - w.spec.height) < 0.02
    # every foot carries part of the weight
    assert np.all(w.ctrl.last_forces[:, 2] > 0.1 * 9.81 * w.ctrl.mass / 4)


def test_stands_while_the_arm_moves() -> None:
    w = World("a1")
    amp = np.array([0.6, 0.4, 0.4, 0.4, 0.4, 0.6])
    log, fell = w.run(4.0, arm=lambda t: w.arm_home + amp * np.sin(2 * math.pi * 0.4 * t))
    assert fell is None
    assert np.hypot(*(log[-1, 1:3] - log[0, 1:3])) < 0.02


@pytest.mark.parametrize("cmd", [(0.2, 0.0, 0.0), (0.0, 0.0, 0.4), (0.2, -0.1, -0.3)])
def test_twist_is_tracked(cmd) -> None:
    w = World("a1")
    log, fell = w.run(6.0, cmd)
    assert fell is None
    lin, yaw = cycle_rms(log, cmd, w.ctrl.config.period, t0=2.0)
    assert lin <= 0.03
    assert yaw <= 0.05
    # the trunk really went somewhere: at least 80 % of the commanded distance and turn
    dist = np.hypot(*(log[-1, 1:3] - log[0, 1:3]))
    assert dist >= 0.8 * math.hypot(cmd[0], cmd[1]) * 5.0 - 0.05
    turn = np.unwrap(log[:, 3])[-1] - log[0, 3]
    assert abs(turn - cmd[2] * 6.0) < 0.2 + 0.1 * abs(cmd[2] * 6.0)


def test_lateral_ee_force_and_trunk_push_while_walking() -> None:
    w = World("a1")

    def disturb(s: World, t: float) -> None:
        if t >= 0.5:
            s.ee_force(np.array([0.0, 10.0, -15.0]))
        if 2.0 <= t < 2.1:
            s.data.xfrc_applied[s.trunk, :3] += [0.0, -50.0, 0.0]

    log, fell = w.run(4.0, (0.2, 0.0, 0.0), disturb)
    assert fell is None
    assert log[-1, 1] - log[0, 1] > 0.5  # it kept walking forward


def test_arm_wrench_compensation_is_what_keeps_it_up() -> None:
    """A 20 N sustained lateral force at the EE: the compensated robot walks on, the one that
    ignores its mount wrench tips over."""
    push = np.array([0.0, 20.0, -15.0])

    def disturb(s: World, t: float) -> None:
        if t >= 0.5:
            s.ee_force(push)

    w = World("a1")
    _, fell = w.run(3.0, (0.2, 0.0, 0.0), disturb)
    assert fell is None
    blind = World("a1", replace(gait_config("a1"), use_arm_wrench=False))
    _, fell = blind.run(3.0, (0.2, 0.0, 0.0), disturb)
    assert fell is not None


def test_aliengo_walks_with_its_arm_under_a_lateral_force() -> None:
    w = World("aliengo")
    cmd = (0.2, 0.0, 0.0)
    log, fell = w.run(5.0, cmd, lambda s, t: s.ee_force(np.array([0.0, -20.0, -15.0]))
                      if t >= 1.0 else None)
    assert fell is None
    lin, _ = cycle_rms(log, cmd, w.ctrl.config.period, t0=2.5)
    assert lin <= 0.05


def test_walks_on_imu_velocities() -> None:
    w = World("a1")
    w.run(0.5)
    m, d = w.model, w.data
    truth = BaseState.from_data(m, d, "r1/root")
    imu = BaseState.from_imu(m, d, "r1/", truth.pos, truth.quat)
    np.testing.assert_allclose(imu.lin_vel, truth.lin_vel, atol=0.02)
    np.testing.assert_allclose(imu.ang_vel, truth.ang_vel, atol=0.05)
    cmd = (0.2, 0.1, 0.2)
    log, fell = w.run(5.0, cmd, estimate="imu")
    assert fell is None
    lin, yaw = cycle_rms(log, cmd, w.ctrl.config.period, t0=2.0)
    assert lin <= 0.03 and yaw <= 0.05
    with pytest.raises(UnknownNameError, match="imu_vel"):
        BaseState.from_imu(m, d, "r9/", truth.pos, truth.quat)


def test_two_robots_holding_the_bar_stay_up() -> None:
    """paper-real, grasped: the A1 and the Aliengo hold the bar, stand, then walk together
    along it (open loop: the same world velocity for both)."""
    from coopmanip.models.config import scene_preset

    cfg = scene_preset("paper-real")
    m = build_scene(cfg)
    layout = scene_layout(cfg)
    d = mujoco.MjData(m)
    reset_to_start(m, d)
    ctrls = [LeggedController(m, r.prefix, base_spec(rc.base))
             for r, rc in zip(layout.robots, cfg.robots, strict=True)]
    for c in ctrls:
        c.reset(d)
    obj = m.body(layout.object_body).id
    z0 = d.xpos[obj, 2]
    start = [d.xpos[c.trunk, 0] for c in ctrls]
    for _ in range(int(3.0 / m.opt.timestep)):
        v = 0.1 if d.time >= 1.0 else 0.0
        ctrls[0].set_command(v, 0.0, 0.0)  # r1 faces +x
        ctrls[1].set_command(-v, 0.0, 0.0)  # r2 faces -x: backwards is +x for it
        for c in ctrls:
            c.compute(d)
        mujoco.mj_step(m, d)
        assert not any(c.is_fallen(d) for c in ctrls)
    for c, x0 in zip(ctrls, start, strict=True):
        assert d.xpos[c.trunk, 0] - x0 > 0.1  # both moved along +x
    assert abs(d.xpos[obj, 2] - z0) < 0.05  # and the bar is still held up


def test_control_dt_holds_torques_between_updates() -> None:
    step = SceneConfig((RobotConfig("r1", "a1", "coop6"),)).timestep
    w = World("a1", replace(gait_config("a1"), control_dt=2 * step))
    m, d, c = w.model, w.data, w.ctrl
    c.set_command(0.2, 0.0, 0.0)
    taus = []
    for _ in range(200):
        taus.append(c.compute(d))
        mujoco.mj_step(m, d)
    taus = np.array(taus)
    # updates at every other physics step, the same torques in between
    np.testing.assert_array_equal(taus[1::2], taus[0:-1:2])
    assert np.abs(taus[2::2] - taus[0:-2:2]).max() > 0.0
    log, fell = w.run(4.0, (0.2, 0.0, 0.0))
    assert fell is None
    lin, yaw = cycle_rms(log, (0.2, 0.0, 0.0), c.config.period, t0=1.0)
    assert lin <= 0.03 and yaw <= 0.05


def test_qp_shortcut_gives_daqps_forces() -> None:
    """The controller takes the QP's unconstrained minimiser where it meets every constraint
    and calls daqp only where it does not. On every QP of a walk under a 20 N sideways pull at
    the end effector (two and four stance feet; friction binds in some four-foot phases) the
    forces must be daqp's; the shortcut must carry most calls and daqp the rest. Two feet
    asked for more sideways force than friction allows, and three feet on a line (the
    shortcut's 6x6 system is singular there), go to daqp."""
    step = SceneConfig((RobotConfig("r1", "a1", "coop6"),)).timestep
    w = World("a1", replace(gait_config("a1"), control_dt=step))  # a QP at every step
    c = w.ctrl
    daqp_qp = c._qp_daqp
    used: list[int] = []
    c._qp_daqp = lambda *a: used.append(len(a[0])) or daqp_qp(*a)
    solve = c._solve_qp
    seen: collections.Counter = collections.Counter()

    def checked(idx, rel, wrench):
        ref = daqp_qp(idx, rel, wrench)  # reads f_prev, which solve then replaces
        status = c.last_qp_status
        k = len(used)
        f = solve(idx, rel, wrench)
        assert c.last_qp_status == status
        np.testing.assert_allclose(f, ref, rtol=0.0, atol=1e-7)
        seen[(len(idx), len(used) > k)] += 1
        return f

    c._solve_qp = checked
    _, fell = w.run(3.0, (0.2, 0.0, 0.0),
                    lambda s, t: s.ee_force(np.array([0.0, 20.0, -15.0])) if t >= 0.5 else None)
    assert fell is None
    assert seen[(2, False)] > 300 and seen[(4, False)] > 50 and seen[(4, True)] > 5
    walked = seen.copy()
    feet = [(0.2, -0.13, -0.28), (-0.2, 0.13, -0.28)]
    checked([0, 3], feet, (0.0, 120.0, 150.0, 0.0, 0.0, 0.0))
    line = [(0.2, -0.1, -0.3), (0.0, 0.0, -0.3), (-0.2, 0.1, -0.3)]
    checked([0, 1, 2], line, (0.0, 0.0, 150.0, 0.5, 0.3, 0.1))
    assert seen - walked == collections.Counter({(2, True): 1, (3, True): 1})


def test_a_replaced_config_takes_effect() -> None:
    """compute derives constants from ``config`` once; a new config object is picked up."""
    w = World("a1")
    m, d, c = w.model, w.data, w.ctrl
    c.set_command(0.2, 0.0, 0.0)
    c.config = replace(c.config, control_dt=4 * m.opt.timestep)
    taus = []
    for _ in range(12):
        taus.append(c.compute(d))
        mujoco.mj_step(m, d)
    changed = [bool(np.any(taus[k] != taus[k - 1])) for k in range(1, 12)]
    assert changed == [False, False, False, True] * 2 + [False, False, False]


@pytest.mark.parametrize("base, estimate", [("a1", None), ("aliengo", "imu")])
def test_fast_update_equals_its_plain_numpy_reference(base, estimate) -> None:
    """compute's stages (Python floats, unrolled) against ``_compute_reference`` (the same
    update in plain numpy, stance forces always by daqp), in lockstep on a walk that turns
    under a sideways pull at the end effector: two controllers of the same robot see the same
    states, the fast one drives the simulation. Every update must give the same gait state and
    the same torques and ground forces to round-off. The A1 reads the mount sensor and the
    free joint; the Aliengo gets an IMU estimate and the mount wrench as ``external_wrench``."""
    w = World(base)
    m, d, fast = w.model, w.data, w.ctrl
    plain = LeggedController(m, "r1/", w.spec)
    plain.reset(d)
    cmd = (0.2, 0.05, 0.3) if base == "a1" else (0.25, -0.1, -0.2)
    fast.set_command(*cmd)
    plain.set_command(*cmd)
    pull = np.array([0.0, 20.0 if base == "a1" else -20.0, -15.0])
    stance_counts: collections.Counter = collections.Counter()
    for _ in range(int(2.5 / m.opt.timestep)):
        d.xfrc_applied[:] = 0.0
        if d.time >= 0.5:
            w.ee_force(pull)
        bs = (BaseState.from_imu(m, d, "r1/", d.qpos[0:3], d.qpos[3:7]) if estimate == "imu"
              else None)
        wrench = fast.arm_wrench(d) if estimate == "imu" else None
        due = fast.due(d.time)
        assert plain.due(d.time) == due
        if due:
            ref = plain._compute_reference(d, bs, wrench)
        tau = fast.compute(d, bs, wrench)
        if due:
            assert (fast._phase, fast.walking, fast._stance) == (
                plain._phase, plain.walking, plain._stance)
            np.testing.assert_allclose(tau, ref, rtol=0.0, atol=1e-8)
            np.testing.assert_allclose(fast.last_forces, plain.last_forces, rtol=0.0, atol=1e-8)
            stance_counts[sum(fast._stance)] += 1
        mujoco.mj_step(m, d)
        assert not fast.is_fallen(d)
    assert stance_counts[2] > 50 and stance_counts[4] > 10  # swing legs and four-foot phases
