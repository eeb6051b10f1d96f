"""The iiwa-style arm model: parses, has iiwa14 joints and limits, reaches the workspaces."""

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest


from pydrake.math import RollPitchYaw  # noqa: E402
from pydrake.multibody.plant import MultibodyPlant  # noqa: E402

from rearrange_drake.robot import arm_model as am  # noqa: E402
from rearrange_drake.core.problem_file import load_problem  # noqa: E402


def _arm_plant(**kw):
    plant = MultibodyPlant(0.0)
    inst = am.AddArm(plant, **kw)
    plant.Finalize()
    return plant, inst


def test_sdf_is_wellformed_and_sized_from_arguments():
    text = am.arm_sdf(fence_width_m=0.03, fence_thickness_m=0.004, fence_height_m=0.02)
    root = ET.fromstring(text)
    boxes = [b.text.split() for b in root.iter("size")]
    assert boxes and all([float(v) for v in b] == [0.004, 0.03, 0.02] for b in boxes)
    with pytest.raises(ValueError, match="fence_width_m"):
        am.arm_sdf(fence_width_m=0.0)


def test_joints_limits_and_pusher_tip():
    plant, inst = _arm_plant()
    assert plant.GetModelInstanceName(inst) == "iiwa"
    assert plant.num_positions() == 7 and plant.num_actuators() == 7
    for i, name in enumerate(am.JOINT_NAMES):
        j = plant.GetJointByName(name, inst)
        assert j.position_upper_limits()[0] == pytest.approx(am.POSITION_LIMITS_RAD[i])
        assert j.position_lower_limits()[0] == pytest.approx(-am.POSITION_LIMITS_RAD[i])
        assert j.velocity_upper_limits()[0] == pytest.approx(am.VELOCITY_LIMITS_RAD_PER_S[i])
        assert np.allclose(j.revolute_axis(), am.JOINT_AXES[i])
    assert list(plant.GetEffortUpperLimits()) == pytest.approx(am.EFFORT_LIMITS_NM)
    assert math.radians(170) == pytest.approx(am.POSITION_LIMITS_RAD[0])
    total = sum(plant.get_body(b).default_mass() for b in plant.GetBodyIndices(inst))
    assert 25 < total < 40  # iiwa 14: about 30 kg
    ctx = plant.CreateDefaultContext()
    assert list(plant.GetPositions(ctx)) == pytest.approx(am.DEFAULT_HOME_POSITIONS_RAD)
    # zero posture: the arm stands straight up; link 7 at 1.261 m above the base
    plant.SetPositions(ctx, np.zeros(7))
    X7 = plant.GetFrameByName("iiwa_link_7").CalcPoseInWorld(ctx)
    assert X7.translation() == pytest.approx(np.array(am.DEFAULT_BASE_XYZ_M) + [0, 0, 1.261], abs=1e-9)
    # home: tool points down (pusher_tip z up) and the tip is above the table
    plant.SetPositions(ctx, am.DEFAULT_HOME_POSITIONS_RAD)
    X = plant.GetFrameByName(am.PUSHER_TIP_FRAME).CalcPoseInWorld(ctx)
    assert X.rotation().matrix()[2, 2] > 0.999
    assert 0.1 < X.translation()[2] < 0.4


def test_fence_proximity_is_rigid_hydroelastic():
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    builder = DiagramBuilder()
    plant, sg = AddMultibodyPlantSceneGraph(builder, 0.001)
    inst = am.AddArm(plant)
    plant.Finalize()
    insp = sg.model_inspector()
    ids = []
    for b in plant.GetBodyIndices(inst):
        ids += plant.GetCollisionGeometriesForBody(plant.get_body(b))
    assert len(ids) == 1
    assert plant.GetBodyFromFrameId(insp.GetFrameId(ids[0])).name() == am.PUSHER_BODY
    props = insp.GetProximityProperties(ids[0])
    assert props.HasProperty("hydroelastic", "compliance_type")
    assert props.HasProperty("material", "coulomb_friction")
    assert insp.GetShape(ids[0]).size() == pytest.approx([am.DEFAULT_FENCE_THICKNESS_M,
                                                          am.DEFAULT_FENCE_WIDTH_M,
                                                          am.DEFAULT_FENCE_HEIGHT_M])


@pytest.mark.parametrize("problem", ["sorting-32", "word-icra"])
def test_reaches_workspace_at_push_and_safe_height(problem):
    """IK succeeds on a grid over the workspace plus its out-of-bounds margin (pre-push poses
    lie up to a block behind the blocks), for pushes N/E/S/W, at push and transit height."""
    prob = load_problem(problem)
    mpu = prob.units.meters_per_unit
    x0, x1, y0, y1 = (v * mpu for v in prob.workspace.bounds)
    m = prob.workspace.out_of_bounds * mpu
    plant, inst = _arm_plant()
    ctx = plant.CreateDefaultContext()
    tip = plant.GetFrameByName(am.PUSHER_TIP_FRAME)
    fails = []
    for x in np.linspace(x0 - m, x1 + m, 5):
        for y in np.linspace(y0 - m, y1 + m, 4):
            for z in (0.003, 0.06):
                for k in range(4):
                    yaw = k * math.pi / 2
                    q = am.SolvePusherIK(plant, [x, y, z], yaw, q_nominal=am.DEFAULT_HOME_POSITIONS_RAD,
                                         context=ctx)
                    if q is None:
                        fails.append((x, y, z, k))
                        continue
                    plant.SetPositions(ctx, q)
                    X = tip.CalcPoseInWorld(ctx)
                    assert X.translation() == pytest.approx([x, y, z], abs=1e-4)
                    rpy = RollPitchYaw(X.rotation())
                    assert abs(rpy.roll_angle()) < 2e-3 and abs(rpy.pitch_angle()) < 2e-3
                    assert math.cos(rpy.yaw_angle() - yaw) > math.cos(2e-3)
                    assert np.all(np.abs(q) <= np.array(am.POSITION_LIMITS_RAD) + 1e-6)
    assert not fails, f"unreachable pre-push poses (x, y, z, direction): {fails}"


def test_far_point_is_unreachable():
    plant, _ = _arm_plant()
    assert am.SolvePusherIK(plant, [0.0, 0.6, 0.003], 0.0, q_nominal=am.DEFAULT_HOME_POSITIONS_RAD) is None


_SDF_SCRIPT = """
import json, sys, numpy as np
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from rearrange_drake.robot import arm_model as am
plant = MultibodyPlant(0.0)
(inst,) = Parser(plant).AddModelsFromString(am.arm_sdf(), "sdf")
plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("iiwa_link_0"))
plant.Finalize()
ctx = plant.CreateDefaultContext()
out = []
for q in json.loads(sys.argv[1]):
    plant.SetPositions(ctx, q)
    out.append(plant.GetFrameByName("pusher_tip").CalcPoseInWorld(ctx).GetAsMatrix4().tolist())
print(json.dumps({"poses": out, "effort": list(plant.GetEffortUpperLimits()),
                  "mass": sum(plant.get_body(b).default_mass() for b in plant.GetBodyIndices(inst))}))
"""


def test_sdf_text_matches_programmatic_model():
    """arm_sdf() parses (in a child process: Drake 1.51 cannot construct a Parser while
    DRAKE_ALLOW_NETWORK=none) and has the same kinematics, limits and mass as AddArm."""
    import json
    import os
    import subprocess
    import sys

    rng = np.random.default_rng(4)
    qs = rng.uniform(-1.5, 1.5, size=(4, 7)).tolist()
    env = dict(os.environ, DRAKE_ALLOW_NETWORK="package_map")  # the SDF has no package:// URIs
    res = subprocess.run([sys.executable, "-c", _SDF_SCRIPT, json.dumps(qs)], env=env,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr[-2000:]
    parsed = json.loads(res.stdout.strip().splitlines()[-1])
    plant, inst = _arm_plant(base_xyz_m=[0, 0, 0], base_yaw_rad=0.0)
    ctx = plant.CreateDefaultContext()
    for q, X in zip(qs, parsed["poses"]):
        plant.SetPositions(ctx, q)
        mine = plant.GetFrameByName(am.PUSHER_TIP_FRAME).CalcPoseInWorld(ctx).GetAsMatrix4()
        assert np.allclose(mine, np.array(X), atol=1e-9)
    assert parsed["effort"] == pytest.approx(am.EFFORT_LIMITS_NM)
    total = sum(plant.get_body(b).default_mass() for b in plant.GetBodyIndices(inst))
    assert parsed["mass"] == pytest.approx(total)
