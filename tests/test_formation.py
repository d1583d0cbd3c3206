"""Formation control (mode groups 5 and 6): the maths, closed-loop kinematic simulations of
followers with the locomotion errors that made the paper's open-loop bases drift, and one run on
MuJoCo bodies localised by the simulated tracker, with tracking losses."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coopmanip.controllers.formation import (
    FormationController,
    FormationGains,
    compose,
    feedforward_twist,
    relative,
    worst_status,
    wrap_angle,
)
from coopmanip.errors import ConfigError, InvalidState, UnknownNameError
from coopmanip.localisation import Dropout, OptiTrack, TrackerConfig

coord = st.floats(-5.0, 5.0)
angle = st.floats(-math.pi, math.pi)
pose = st.tuples(coord, coord, angle)


# ---------------------------------------------------------------------------------------------
# planar maths


@settings(max_examples=200, deadline=None)
@given(pose, pose)
def test_relative_inverts_compose(a, b):
    r = relative(a, compose(a, b))
    np.testing.assert_allclose(r[:2], b[:2], atol=1e-9)
    assert abs(wrap_angle(r[2] - b[2])) < 1e-9


@settings(max_examples=200, deadline=None)
@given(pose, st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5), st.floats(-1.0, 1.0)),
       pose)
def test_feedforward_is_the_derivative_of_the_desired_pose(leader, twist, rel):
    # Eqs. (17)-(18): desired follower pose = leader ∘ rel; move the leader by its twist for a
    # short time and compare the desired pose's motion, seen from the desired frame
    h = 1e-6
    vx, vy, w = twist
    c, s = math.cos(leader[2]), math.sin(leader[2])
    moved = (leader[0] + h * (c * vx - s * vy), leader[1] + h * (s * vx + c * vy),
             leader[2] + h * w)
    d0, d1 = compose(leader, rel), compose(moved, rel)
    numeric = relative(d0, d1) / h
    np.testing.assert_allclose(feedforward_twist(twist, rel), numeric, atol=1e-4)


def test_error_is_desired_minus_estimated_in_the_follower_frame():
    ctl = FormationController()
    leader, rel = np.array([1.0, 2.0, 0.5]), np.array([1.6, 0.0, math.pi])
    desired = compose(leader, rel)
    ff = np.array([0.1, 0.0, 0.2])
    out = ctl.step(leader, desired, rel, ff, 0.01)
    np.testing.assert_allclose(out.error, 0.0, atol=1e-12)
    np.testing.assert_allclose(out.twist, ff, atol=1e-12)
    # follower 5 cm behind its desired pose (along its own x) and 2 deg to the right of it
    follower = compose(desired, (-0.05, 0.0, -math.radians(2.0)))
    ctl.reset()
    out = ctl.step(leader, follower, rel, np.zeros(3), 0.01)
    c, s = math.cos(math.radians(2.0)), math.sin(math.radians(2.0))
    # the inverse of (-0.05, 0, -2 deg): the desired pose seen from the follower
    np.testing.assert_allclose(out.error, [0.05 * c, 0.05 * s, math.radians(2.0)], atol=1e-12)
    assert out.pos_error_m == pytest.approx(0.05) and out.yaw_error_rad == pytest.approx(
        math.radians(2.0))
    assert out.twist[0] > 0.0 and out.twist[2] > 0.0  # forward and left, towards the target


def test_track_towards_the_desired_pose_is_step():
    # the env may pass the coupling's desired follower pose instead of leader + relative pose
    a, b = FormationController(), FormationController()
    rel = np.array([1.6, 0.2, math.pi])
    rng = np.random.default_rng(0)
    for _ in range(20):
        leader = rng.normal(0.0, 1.0, 3)
        follower = compose(compose(leader, rel), rng.normal(0.0, 0.05, 3))
        ff = rng.normal(0.0, 0.1, 3)
        x = a.step(leader, follower, rel, ff, 0.01)
        y = b.track(compose(leader, rel), follower, ff, 0.01)
        np.testing.assert_allclose(x.twist, y.twist, atol=1e-12)
        np.testing.assert_allclose(x.error, y.error, atol=1e-12)


# ---------------------------------------------------------------------------------------------
# closed loop on a kinematic model


def _simulate(rel, *, closed=True, holonomic=True, turn_rate=0.3, seconds=20.0, dt=0.01,
              speed_scale=0.9, side_slip=0.02, yaw_bias=0.02, lag_s=0.15, seed=0):
    """Leader: 10 s forward at 0.2 m/s, then 10 s turning. Both bases follow their commanded
    twist through a first-order lag; the follower's locomotion also runs 10 % slow, slips
    sideways and turns with a bias (in its own frame), the kind of error that drifted the
    paper's open-loop bases 0.3-0.5 m. Poses are measured with tracker-like noise, one control
    period late. Returns true errors (e_x, e_y, e_yaw) per step and the commanded twists."""
    rng = np.random.default_rng(seed)
    rel = np.asarray(rel, dtype=float)
    ctl = FormationController(FormationGains(holonomic=holonomic))
    lead = np.zeros(3)
    foll = compose(lead, rel)
    lead_v, foll_v = np.zeros(3), np.zeros(3)
    sigma = np.array([3e-4, 3e-4, math.radians(0.1) / math.sqrt(3)])
    measured = [(lead.copy(), foll.copy())]
    errors, commands = [], []

    def move(p, v):
        c, s = math.cos(p[2]), math.sin(p[2])
        out = p + dt * np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]])
        out[2] = wrap_angle(out[2])
        return out

    for k in range(round(seconds / dt)):
        cmd_lead = np.array([0.2, 0.0, 0.0 if k * dt < seconds / 2 else turn_rate])
        ff = feedforward_twist(cmd_lead, rel)
        lead_m, foll_m = measured[-2] if len(measured) > 1 else measured[-1]
        cmd = ctl.step(lead_m, foll_m, rel, ff, dt).twist if closed else ff
        commands.append(cmd)
        lead_v += (cmd_lead - lead_v) * dt / lag_s
        foll_v += (cmd - foll_v) * dt / lag_s
        lead = move(lead, lead_v)
        foll = move(foll, np.array([speed_scale * foll_v[0],
                                    speed_scale * foll_v[1] + side_slip, foll_v[2] + yaw_bias]))
        measured.append((lead + rng.normal(0.0, sigma), foll + rng.normal(0.0, sigma)))
        errors.append(relative(foll, compose(lead, rel)))
    return np.array(errors), np.array(commands)


def _rms_pos(errors):
    return float(np.sqrt(np.mean(errors[:, 0] ** 2 + errors[:, 1] ** 2)))


FORMATIONS = {
    "facing pair (paper-real)": (1.6, 0.0, math.pi),
    "column": (-1.2, 0.0, 0.0),
    "side by side": (0.0, -1.0, 0.0),
    "oblique": (0.8, 0.9, math.pi / 2),
}


@pytest.mark.parametrize("name", FORMATIONS)
def test_holonomic_follower_holds_the_formation_closed_loop(name):
    rel = FORMATIONS[name]
    open_loop, _ = _simulate(rel, closed=False)
    assert np.hypot(open_loop[:, 0], open_loop[:, 1]).max() > 0.2  # the paper's drift
    errors, _ = _simulate(rel)
    assert _rms_pos(errors[:1000]) < 0.02  # straight
    assert _rms_pos(errors[1000:]) < 0.02  # turning
    assert math.degrees(np.sqrt(np.mean(errors[:, 2] ** 2))) < 1.0
    assert np.hypot(errors[-1, 0], errors[-1, 1]) < 0.005  # integral action: no steady error


@pytest.mark.parametrize(("rel", "turn_rate"), [((-1.2, 0.0, 0.0), 0.0),  # column, straight
                                               ((0.0, 1.0, 0.0), 0.3),  # side by side, turning
                                               ((0.0, -1.0, 0.0), 0.1)])
def test_skid_steer_follower_never_moves_sideways_and_steers_out_the_error(rel, turn_rate):
    open_loop, _ = _simulate(rel, closed=False, holonomic=False, turn_rate=turn_rate)
    assert np.hypot(open_loop[:, 0], open_loop[:, 1]).max() > 0.2
    errors, commands = _simulate(rel, holonomic=False, turn_rate=turn_rate)
    assert np.all(commands[:, 1] == 0.0)
    assert _rms_pos(errors) < 0.02
    # it crabs against the side slip: a heading error of about asin(slip / speed) remains
    assert np.hypot(errors[-1, 0], errors[-1, 1]) < 0.005


def test_skid_steer_standing_still_only_aligns_its_heading():
    ctl = FormationController(FormationGains(holonomic=False))
    rel = np.array([0.0, 1.0, 0.0])
    follower = compose(compose(np.zeros(3), rel), (0.0, 0.05, 0.1))  # 5 cm left-offset, yawed
    out = ctl.step(np.zeros(3), follower, rel, np.zeros(3), 0.01)
    assert out.twist[1] == 0.0 and out.twist[2] < 0.0  # turns back to the desired heading
    assert out.error[1] < 0.0  # lateral error it cannot correct without moving


# ---------------------------------------------------------------------------------------------
# statuses, limits, inputs


def test_bridged_freezes_the_integrator_and_lost_stops():
    ctl = FormationController()
    rel, ff = np.array([1.0, 0.0, 0.0]), np.array([0.2, 0.0, 0.0])
    leader = np.zeros(3)
    follower = np.array([0.97, 0.01, 0.02])  # 3 cm behind
    for _ in range(10):
        ctl.step(leader, follower, rel, ff, 0.01)
    frozen = ctl.integral
    assert frozen[0] > 0.0
    for _ in range(10):
        out = ctl.step(leader, follower, rel, ff, 0.01, status=("tracked", "bridged"))
        assert out.status == "bridged" and out.twist[0] > ff[0]  # still corrects (P term)
    np.testing.assert_array_equal(ctl.integral, frozen)
    out = ctl.step(leader, np.full(3, np.nan), rel, ff, 0.01, status=("tracked", "lost"))
    assert out.status == "lost" and "lost" in out.reason
    np.testing.assert_array_equal(out.twist, 0.0)
    np.testing.assert_array_equal(ctl.integral, frozen)
    ctl.step(leader, follower, rel, ff, 0.01)
    assert ctl.integral[0] > frozen[0]  # integrates again once tracked


def test_integral_and_correction_are_bounded():
    g = FormationGains(kp_lin=1.0, ki_lin=1.0, i_limit_lin=0.05, max_correction_lin=0.3,
                       kp_yaw=1.0, ki_yaw=1.0, i_limit_yaw=0.1, max_correction_yaw=0.4)
    ctl = FormationController(g)
    rel = np.array([1.0, 0.0, 0.0])
    # a follower that never moves, 10 cm behind: the integral saturates at i_limit
    for _ in range(2000):
        out = ctl.step(np.zeros(3), (0.9, 0.0, 0.0), rel, np.zeros(3), 0.01)
    assert g.ki_lin * ctl.integral[0] == pytest.approx(g.i_limit_lin)
    assert out.twist[0] == pytest.approx(g.kp_lin * 0.1 + g.i_limit_lin)
    assert not out.saturated
    # 2 m and 90 deg off: the correction is clamped and the integrators do not wind up
    ctl.reset()
    for _ in range(200):
        out = ctl.step(np.zeros(3), (-1.0, 0.0, -math.pi / 2), rel, np.zeros(3), 0.01)
    assert out.saturated
    assert math.hypot(out.twist[0], out.twist[1]) == pytest.approx(g.max_correction_lin)
    assert abs(out.twist[2]) == pytest.approx(g.max_correction_yaw)
    np.testing.assert_array_equal(ctl.integral, 0.0)


def test_derivative_term_reacts_to_the_error_rate():
    g = FormationGains(kp_lin=0.0, ki_lin=0.0, kd_lin=0.5, d_filter_s=0.0, kp_yaw=0.0,
                       ki_yaw=0.0)
    ctl = FormationController(g)
    rel = np.array([1.0, 0.0, 0.0])
    assert ctl.step(np.zeros(3), (1.0, 0.0, 0.0), rel, np.zeros(3), 0.01).twist[0] == 0.0
    out = ctl.step(np.zeros(3), (0.999, 0.0, 0.0), rel, np.zeros(3), 0.01)  # e_x grows 0.1 m/s
    assert out.twist[0] == pytest.approx(0.5 * 0.1)


@pytest.mark.parametrize(("field", "value"), [
    ("kp_lin", -1.0), ("ki_yaw", math.nan), ("kd_lin", "1"), ("i_limit_lin", -0.1),
    ("max_correction_lin", 0.0), ("max_correction_yaw", -1.0), ("d_filter_s", -0.01),
    ("holonomic", 1), ("k_lat", -2.0), ("v_min", math.inf),
])
def test_bad_gains_are_typed_errors_naming_the_field(field, value):
    with pytest.raises(ConfigError, match=field):
        FormationGains(**{field: value})


def test_bad_inputs_are_typed_errors():
    ctl = FormationController()
    ok = dict(leader_pose=np.zeros(3), follower_pose=(1.0, 0.0, 0.0),
              desired_rel=(1.0, 0.0, 0.0), feedforward=np.zeros(3), dt=0.01)
    ctl.step(**ok)
    for field, bad in (("leader_pose", (0.0, 0.0)), ("follower_pose", (np.nan, 0.0, 0.0)),
                       ("desired_rel", (np.nan, 0.0, 0.0)), ("feedforward", (0.0,)),
                       ("dt", 0.0), ("dt", -0.01)):
        with pytest.raises(InvalidState, match=field):
            ctl.step(**{**ok, field: bad})
    with pytest.raises(UnknownNameError, match="'tracked', 'bridged', 'lost'"):
        ctl.step(**ok, status="stale")
    with pytest.raises(ConfigError, match="FormationGains"):
        FormationController(gains={"kp_lin": 1.0})
    assert worst_status("tracked", "bridged") == "bridged"
    assert worst_status("lost", "bridged", "tracked") == "lost"


# ---------------------------------------------------------------------------------------------
# with the tracker, on MuJoCo bodies

XML = """
<mujoco>
  <option timestep="0.002" gravity="0 0 0"/>
  <worldbody>
    <body name="lead" pos="-1.2 0 0.3"><freejoint name="lead"/>
      <geom size="0.2 0.1 0.05" type="box" mass="10" contype="0" conaffinity="0"/></body>
    <body name="foll" pos="0.4 0 0.3" euler="0 0 180"><freejoint name="foll"/>
      <geom size="0.2 0.1 0.05" type="box" mass="10" contype="0" conaffinity="0"/></body>
  </worldbody>
</mujoco>
"""


def _planar(model, data, joint):
    adr = model.joint(joint).qposadr[0]
    w, x, y, z = data.qpos[adr + 3:adr + 7]
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.array([data.qpos[adr], data.qpos[adr + 1], yaw])


def _drive(model, data, joint, twist):
    # a kinematic base: the free joint takes the planar twist (body frame) as its velocity
    yaw = _planar(model, data, joint)[2]
    adr = model.joint(joint).dofadr[0]
    c, s = math.cos(yaw), math.sin(yaw)
    data.qvel[adr:adr + 6] = [c * twist[0] - s * twist[1], s * twist[0] + c * twist[1], 0.0,
                              0.0, 0.0, twist[2]]


def _tracked_formation(dropout_s):
    """Group 5 on two kinematic bases localised by the default tracker: 6 s forward at 0.2 m/s,
    then 6 s turning; the follower's locomotion is 10 % slow and slips sideways; the follower
    is hidden for ``dropout_s`` from t = 8 s."""
    model = mujoco.MjModel.from_xml_string(XML)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    cfg = TrackerConfig(volume=((-4.0, 4.0), (-4.0, 4.0), (0.0, 2.5)),
                        dropouts=(Dropout("foll", 8.0, dropout_s),))
    tracker = OptiTrack(model, ["lead", "foll"], cfg, seed=11)
    tracker.reset(data)
    ctl = FormationController()
    rel = relative(tracker.estimate("lead").planar, tracker.estimate("foll").planar)
    lead_v, foll_v, cmd = np.zeros(3), np.zeros(3), np.zeros(3)
    log = []
    steps_per_control = 5  # 100 Hz control over 500 Hz physics
    for k in range(round(12.0 / model.opt.timestep)):
        t = data.time
        cmd_lead = np.array([0.2, 0.0, 0.0 if t < 6.0 else 0.3])
        if k % steps_per_control == 0:
            le, fe = tracker.estimate("lead"), tracker.estimate("foll")
            out = ctl.step(le.planar, fe.planar, rel, feedforward_twist(cmd_lead, rel),
                           steps_per_control * model.opt.timestep,
                           status=(le.status, fe.status))
            cmd = out.twist
            true_err = relative(_planar(model, data, "foll"),
                                compose(_planar(model, data, "lead"), rel))
            log.append((t, fe.status, out.reason, cmd.copy(), true_err))
        a = model.opt.timestep / 0.15  # both bases lag their command by 0.15 s
        lead_v += (cmd_lead - lead_v) * a
        foll_v += (cmd - foll_v) * a
        _drive(model, data, "lead", lead_v)
        _drive(model, data, "foll", (0.9 * foll_v[0], 0.9 * foll_v[1] + 0.02, foll_v[2]))
        mujoco.mj_step(model, data)
        tracker.update(data)
    return cfg, log


def test_formation_rides_through_a_short_tracking_loss():
    _, log = _tracked_formation(0.5)
    statuses = [s for _, s, *_ in log]
    assert "bridged" in statuses and "lost" not in statuses
    # the errors are the ground truth (the bodies' poses in MjData), not the estimates
    errs = np.array([np.hypot(e[0], e[1]) for *_, e in log])
    yaw_errs = np.degrees([abs(e[2]) for *_, e in log])
    times = np.array([t for t, *_ in log])
    assert errs.max() < 0.04  # measured 2.8 cm
    unseen = (times >= 8.0) & (times <= 8.5)
    assert errs[unseen].max() < 0.03  # while bridged: measured 2.4 cm
    assert np.sqrt(np.mean(errs[times > 1.0] ** 2)) < 0.03
    assert np.sqrt(np.mean(yaw_errs[times > 1.0] ** 2)) < 2.0


def test_formation_stops_when_a_loss_outlasts_the_limit():
    cfg, log = _tracked_formation(3.0)
    lost = [(t, reason, cmd) for t, s, reason, cmd, _ in log if s == "lost"]
    assert lost, "a 3 s loss must exceed max_loss_s"
    first_lost = lost[0][0]
    # lost max_loss_s after the last frame seen (taken up to a period before the dropout)
    assert 8.0 + cfg.max_loss_s - 1 / 120 - 0.002 < first_lost < 8.0 + cfg.max_loss_s + 0.05
    for _, reason, cmd in lost:
        np.testing.assert_array_equal(cmd, 0.0)
        assert "lost" in reason
    # before the limit it was bridged, and once tracked again it closes the gap the stop
    # opened (ground truth): 1.05 m at its peak, 0.93 m at the end (a 1 m gap at up to
    # max_correction_lin, behind a leader that keeps walking and turning, takes longer than
    # the 1 s left)
    assert any(s == "bridged" for t, s, *_ in log if 8.0 < t < first_lost)
    assert log[-1][1] == "tracked"
    errs = np.array([np.hypot(e[0], e[1]) for *_, e in log])
    times = np.array([t for t, *_ in log])
    again = times > 8.0 + 3.0
    assert errs[again].max() > 0.5  # the stop opened a real gap
    assert errs[-1] < errs[again].max() - 0.08
