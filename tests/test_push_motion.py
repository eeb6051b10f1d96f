"""Push motion timing: transits within the arm's joint velocity and acceleration limits, and
the default push cycle (no return home, descent from just above the blocks)."""

import math

import numpy as np
import pytest

from rearrange_drake.robot import arm_model as am
from rearrange_drake.robot.systems.push_controller import MakeArmControllerPlant, PushControllerParams
from rearrange_drake.robot.systems import push_motion
from rearrange_drake.robot.systems.push_motion import (AssembleTrajectory, JointTrapezoidMove, PushMotionPlanner,
                                                     PushPlanError)

VLIM = np.asarray(am.VELOCITY_LIMITS_RAD_PER_S)
ALIM = np.asarray(am.ACCELERATION_LIMITS_RAD_PER_S2)


def _segment_rates(ts, qs):
    """Per-joint speeds of the linear segments (rad/s) and the accelerations between them
    (rad/s^2, speed change over the time between segment midpoints), at rest before the
    first knot and after the last."""
    ts, qs = np.asarray(ts), np.asarray(qs)
    h = np.diff(ts)
    v = np.diff(qs, axis=0) / h[:, None]
    v = np.vstack([np.zeros(qs.shape[1]), v, np.zeros(qs.shape[1])])
    mid = np.concatenate([[ts[0]], 0.5 * (ts[:-1] + ts[1:]), [ts[-1]]])
    a = np.diff(v, axis=0) / np.diff(mid)[:, None]
    return v, a


def _knots(t0, q0, dts, knots):
    return np.concatenate([[t0], t0 + np.asarray(dts)]), np.vstack([q0, knots])


@pytest.mark.parametrize("dq", [[0.8, -0.3, 0.1, 0.5, -1.2, 0.2, 1.57], [0.02, 0.0, 0.0, 0.0, 0.0, 0.0, 0.01],
                                [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -3.0]])
def test_joint_trapezoid_respects_velocity_and_acceleration_limits(dq):
    q0 = np.asarray(am.DEFAULT_HOME_POSITIONS_RAD)
    q1 = q0 + np.asarray(dq)
    vlim, alim = 0.9 * VLIM, ALIM
    dts, knots = JointTrapezoidMove(q0, q1, vlim, alim)
    ts, qs = _knots(0.0, q0, dts, knots)
    np.testing.assert_allclose(qs[-1], q1, atol=1e-12)
    v, a = _segment_rates(ts, qs)
    assert np.all(np.abs(v) <= vlim * (1 + 1e-9))
    assert np.all(np.abs(a) <= alim * (1 + 1e-6))
    # no slower than the straight-line profile must be: no joint could do it faster alone, and
    # the path parameter reaches its speed or acceleration bound
    T = ts[-1]
    joint_T = [abs(d) / vv + vv / aa if abs(d) > vv * vv / aa else 2 * math.sqrt(abs(d) / aa)
               for d, vv, aa in zip(dq, vlim, alim) if d != 0]
    d = np.abs(np.asarray(dq))
    V, A = np.min(vlim[d > 0] / d[d > 0]), np.min(alim[d > 0] / d[d > 0])
    assert T >= max(joint_T) * (1 - 1e-9)
    assert T == pytest.approx(1 / V + V / A if V * V < A else 2 / math.sqrt(A), rel=1e-9)
    # the same through Drake's first-order hold, sampled densely: the interpolated positions
    # never move faster than the limits
    traj = AssembleTrajectory(0.0, q0, [("approach", dts, knots)])
    tt = np.linspace(0.0, T, 2001)
    qq = np.array([traj.value(t) for t in tt])
    assert np.all(np.abs(np.diff(qq, axis=0)) / np.diff(tt)[:, None] <= vlim * (1 + 1e-6))


def test_joint_trapezoid_min_duration_slows_without_exceeding_limits():
    q0 = np.zeros(7)
    q1 = np.full(7, 0.3)
    fast, _ = JointTrapezoidMove(q0, q1, VLIM, ALIM)
    dts, knots = JointTrapezoidMove(q0, q1, VLIM, ALIM, min_duration_s=3 * fast[-1])
    assert dts[-1] == pytest.approx(3 * fast[-1])
    v, a = _segment_rates(*_knots(0.0, q0, dts, knots))
    assert np.all(np.abs(v) <= VLIM) and np.all(np.abs(a) <= ALIM * (1 + 1e-6))
    assert np.all(np.diff(dts) <= 0.02 + 1e-12)  # knots at most 20 ms apart


@pytest.fixture(scope="module")
def planner():
    return PushMotionPlanner(MakeArmControllerPlant(), PushControllerParams())


def test_default_cycle_goes_straight_to_the_next_push_within_the_limits(planner):
    """Two pushes in a row with the defaults: no home phase, the second push's approach starts
    where the first one's lift ended, the descent starts at the 35 mm safe height, and the
    commanded joint trajectory of each approach stays within 0.9 x the velocity and the
    acceleration limits, and so does each descent and lift."""
    p = planner.params
    assert p.return_home is False and p.safe_height_m == pytest.approx(0.035)
    q = np.asarray(p.home_positions_rad)
    first = planner.plan_push(0.0, q, (0.0, -0.05), (1.0, 0.0), 0.05)
    second = planner.plan_push(first.end_time_s, first.end_positions_rad, (0.05, 0.05), (0.0, -1.0), 0.03)
    for traj in (first, second):
        assert [n for n, _, _ in traj.phases] == ["approach", "descend", "dwell", "push", "settle", "lift"]
        for phase in ("approach", "descend", "lift"):
            t0, t1 = traj.phase_interval(phase)
            ts = np.asarray(traj.positions.get_segment_times())
            ts = ts[(ts >= t0 - 1e-12) & (ts <= t1 + 1e-12)]
            v, a = _segment_rates(ts, np.array([traj.value(t) for t in ts]))
            assert np.all(np.abs(v) <= p.joint_speed_fraction * VLIM * (1 + 1e-6))
            assert np.all(np.abs(a) <= p.joint_accel_fraction * ALIM * (1 + 1e-6))
        d0, _ = traj.phase_interval("descend")
        assert planner.tip_pose(traj.value(d0)).translation()[2] == pytest.approx(0.035, abs=1e-4)
    np.testing.assert_array_equal(second.value(second.start_time_s), first.end_positions_rad)
    # the first push (a 90 degree turn of the fence away from home) takes under 2 s, all phases
    assert first.end_time_s < 2.0


def test_return_home_is_still_selectable():
    planner = PushMotionPlanner(MakeArmControllerPlant(), PushControllerParams(return_home=True))
    traj = planner.plan_push(0.0, np.asarray(am.DEFAULT_HOME_POSITIONS_RAD), (0.0, -0.05), (1.0, 0.0), 0.05)
    assert traj.phases[-1][0] == "home"
    np.testing.assert_allclose(traj.end_positions_rad, am.DEFAULT_HOME_POSITIONS_RAD, atol=1e-12)


def test_a_push_line_that_would_leave_the_ik_branch_is_refused_and_the_other_face_pushes():
    """Sorting-32, seed 0, push 9 of a closed-loop run: from this posture (joint 7 at its
    175 deg limit) the face with the quicker transit cannot follow the push line on its IK
    branch; the IK solved the knot on another branch, the command jumped 4 rad in joint 7 in
    one knot, and the fence swept the table at metres per second, throwing a block 10 m. That
    line is refused now, and the other face pushes, continuously."""
    from rearrange_drake.commands.targets import load_target
    from rearrange_drake.robot.station_spec import ResolveStationSpec
    from rearrange_drake.robot.systems.push_motion import MAX_KNOT_STEP_RAD, PushPlanError

    spec = ResolveStationSpec(load_target("sorting-32"))
    mp = PushMotionPlanner(MakeArmControllerPlant(spec), PushControllerParams.from_spec(spec))
    p = mp.params
    q = np.array([0.608, 1.2642, -1.8487, -1.3938, 1.3039, 1.8866, 3.0543])
    start, d, distance = np.array([0.144875, 0.043603]), np.array([-1.0, 0.0]), 0.1
    far = start - p.fence_thickness_m / 2 * d  # the tip frame on the far face, facing yaw 0
    q_above = mp.solve_ik([far[0], far[1], p.safe_height_m], 0.0, q, "test")
    assert mp.joint_move(q, q_above)[0][-1] < 0.5  # the quicker transit (the other face: 1.4 s)
    with pytest.raises(PushPlanError, match="leaves the arm's IK branch") as e:
        mp._push_lines(far, 0.0, q_above, d, distance)
    assert e.value.fault == "unreachable"
    # the other face pushes: continuous lines, and a transit that
    # keeps the fence above the safe height less transit_dip_m
    traj = mp.plan_push(0.0, q, start, d, distance)
    for phase in ("descend", "push", "lift"):
        t0, t1 = traj.phase_interval(phase)
        ts = np.asarray(traj.positions.get_segment_times())
        qs = np.array([traj.value(t).ravel() for t in ts[(ts >= t0 - 1e-12) & (ts <= t1 + 1e-12)]])
        assert np.abs(np.diff(qs, axis=0)).max() <= MAX_KNOT_STEP_RAD, phase
    t0, t1 = traj.phase_interval("approach")
    assert min(mp.tip_pose(traj.value(t)).translation()[2] for t in np.linspace(t0, t1, 400)) >= \
        p.safe_height_m - p.transit_dip_m - 1e-3
    t0, _ = traj.phase_interval("push")
    np.testing.assert_allclose(mp.tip_pose(traj.value(t0)).translation()[:2], start + p.fence_thickness_m / 2 * d,
                               atol=1e-4)  # the near face


def test_a_transit_never_takes_the_fence_down_into_the_blocks():
    """Sorting-32, seed 2, push 95 of a closed-loop run: from this posture the direct transit dips,
    and the one via point midway that used to fix that was never checked: its first leg took the
    fence tip 22 mm below the table top across the cluster (a cube rolled). Now every leg of the
    transit is checked and the whole approach stays above the safe height less transit_dip_m."""
    from rearrange_drake.commands.targets import load_target
    from rearrange_drake.robot.station_spec import ResolveStationSpec

    spec = ResolveStationSpec(load_target("sorting-32"))
    mp = PushMotionPlanner(MakeArmControllerPlant(spec), PushControllerParams.from_spec(spec))
    p = mp.params
    q = np.array([-0.4844, 0.3354, 0.3261, -1.6266, -0.1142, 1.1985, -2.4891])
    traj = mp.plan_push(0.0, q, (-0.133428, 0.028613), (0.0, -1.0), 0.049985)
    t0, t1 = traj.phase_interval("approach")
    lowest = min(mp.tip_pose(traj.value(t)).translation()[2] for t in np.linspace(t0, t1, 400))
    assert lowest >= p.safe_height_m - p.transit_dip_m - 1e-3  # (linear interpolation between knots)
    # the transit check itself: to the pre-push posture of the face the old code took (the planner
    # now takes the other, whose lines keep clear of the joint limits), the direct move dips;
    # the transit found instead stays above the floor
    floor = p.safe_height_m - p.transit_dip_m
    above = np.r_[mp.tip_pose(traj.value(t1).ravel()).translation()[:2], p.safe_height_m]
    dipping = []
    for yaw in (-math.pi / 2, math.pi / 2):
        try:
            q1 = mp.solve_ik(above, yaw, q, "test")
        except PushPlanError:
            continue
        if mp._lowest_tip(mp.joint_move(q, q1)[1]) < floor:
            dipping.append(q1)
    assert dipping, "neither face's direct move dips from this posture: the case no longer tests the transit check"
    for q1 in dipping:
        try:
            _, knots = mp.transit(q, q1, p.transit_speed_m_per_s)
        except PushPlanError:
            continue  # refusing is safe too
        assert mp._lowest_tip(knots) >= floor - 1e-9


def test_a_push_that_would_end_on_a_joint_limit_takes_the_other_face(monkeypatch):
    """Sorting-32, seed 0, push 21 of a closed-loop run: the quicker face's lines run joint 7
    onto its limit and fold the elbow; from that end posture no transit kept the fence above
    the blocks, and the next seven pushes were all aborted. The limit margin refuses that face."""
    from rearrange_drake.commands.targets import load_target
    from rearrange_drake.robot.station_spec import ResolveStationSpec

    spec = ResolveStationSpec(load_target("sorting-32"))
    mp = PushMotionPlanner(MakeArmControllerPlant(spec), PushControllerParams.from_spec(spec))
    q20 = np.array([0.511, 0.3246, -0.3035, -1.6384, 0.1034, 1.1946, 2.5398])
    lo, hi = mp.position_limits_rad
    traj = mp.plan_push(0.0, q20, (0.142314, 0.045886), (-1.0, 0.0), 0.05)
    knots = np.asarray(traj.positions.vector_values(traj.positions.get_segment_times())).T
    assert np.min(np.minimum(knots - lo, hi - knots)) >= push_motion.JOINT_LIMIT_MARGIN_RAD - 1e-9
    q_end = traj.end_positions_rad
    # without the margin the same push ends on joint 7's limit, stuck: the next push has no transit
    monkeypatch.setattr(push_motion, "JOINT_LIMIT_MARGIN_RAD", 0.0)
    stuck = mp.plan_push(0.0, q20, (0.142314, 0.045886), (-1.0, 0.0), 0.05).end_positions_rad
    assert hi[6] - stuck[6] < 1e-3
    with pytest.raises(PushPlanError, match="no transit"):
        mp.plan_push(0.0, stuck, (0.124886, 0.044879), (-1.0, 0.0), 0.05)  # push 22 as logged
    monkeypatch.setattr(push_motion, "JOINT_LIMIT_MARGIN_RAD", 0.1)
    mp.plan_push(0.0, q_end, (0.124886, 0.044879), (-1.0, 0.0), 0.05)  # from where the margin left it: fine


def test_the_transits_acceleration_limits_leave_most_of_the_effort_limits(planner):
    """Gravity plus every joint at joint_accel_fraction of its acceleration limit at once, in
    every sign combination, needs under 40 % of the effort limits at home and at reachable
    pre-push postures over the table (arm_model's docstring: 37 % at most)."""
    import itertools

    plant = MakeArmControllerPlant()
    ctx = plant.CreateDefaultContext()
    home = np.asarray(am.DEFAULT_HOME_POSITIONS_RAD)
    postures = [home] + [planner.solve_ik(np.array([x, y, 0.02]), 0.0, home, "posture")
                         for x, y in ((-0.4, -0.32), (0.0, 0.0), (0.4, -0.32))]
    accel = planner.params.joint_accel_fraction * ALIM
    signs = np.array(list(itertools.product((-1.0, 1.0), repeat=7)))
    worst = 0.0
    for q in postures:
        plant.SetPositions(ctx, q)
        plant.SetVelocities(ctx, np.zeros(7))
        tau = (plant.CalcMassMatrix(ctx) @ (signs * accel).T).T - plant.CalcGravityGeneralizedForces(ctx)
        worst = max(worst, float(np.max(np.abs(tau) / np.asarray(am.EFFORT_LIMITS_NM))))
    assert 0.2 < worst < 0.4
