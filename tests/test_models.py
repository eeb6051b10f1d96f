"""Models: package.xml, table, tag images and generated block models (parse, texture, render)."""

import math
import os

import cv2
import numpy as np
import pytest

from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.systems.framework import DiagramBuilder

from rearrange_drake.core.colors import hex_to_rgb
from rearrange_drake.robot.block_models import (RATTLE_ASYMMETRY_M, TEXTURE_PIXELS, AddBlock, BlockSpec,
                                          default_cache_dir, write_block_model)
from rearrange_drake.core.data_paths import models_dir
from rearrange_drake.robot.tags import TAG_FRACTION, bottom_tag_image, tag_corners_block_frame, tag_image


def _spec(block_id=3, **kw):
    base = dict(block_id=block_id, size_m=(0.0254, 0.0254, 0.0254), color_rgb=(0.84, 0.15, 0.16), mass_kg=0.03,
                static_friction=0.3, dynamic_friction=0.3, hydroelastic_modulus_pa=5e6,
                hunt_crossley_dissipation_s_per_m=5.0)
    base.update(kw)
    return BlockSpec(**base)


def _detect(gray):
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    corners, ids, _ = cv2.aruco.ArucoDetector(dictionary, params).detectMarkers(gray)
    return ([] if ids is None else [int(i) for i in ids.ravel()]), corners


_PARSE_SCRIPT = r"""
import json, sys
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.systems.framework import DiagramBuilder
from pydrake.geometry import Role
from rearrange_drake.robot.station import AddRearrangementPackage
builder = DiagramBuilder()
plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.002), builder)
parser = Parser(plant)
AddRearrangementPackage(parser.package_map())
out = {}
(table,) = parser.AddModels(url="package://rearrange_drake/table.sdf")
body = plant.GetBodyByName("table_top", table)
inspector = scene_graph.model_inspector()
(vis,) = plant.GetVisualGeometriesForBody(body)
out["table"] = {"collisions": len(plant.GetCollisionGeometriesForBody(body)),
                "box": list(inspector.GetShape(vis).size()), "frame": plant.HasFrameNamed("table_top_center", table),
                "accepting": inspector.GetPerceptionProperties(vis).HasProperty("renderer", "accepting")}
(block,) = parser.AddModels(sys.argv[1])
body = plant.GetBodyByName(plant.GetModelInstanceName(block), block)
(col,) = plant.GetCollisionGeometriesForBody(body)
props = inspector.GetProximityProperties(col)
friction = props.GetProperty("material", "coulomb_friction")
out["block"] = {"name": plant.GetModelInstanceName(block), "mass": body.default_mass(),
                "box": list(inspector.GetShape(col).size()),
                "modulus": props.GetProperty("hydroelastic", "hydroelastic_modulus"),
                "dissipation": props.GetProperty("material", "hunt_crossley_dissipation"),
                "mu": [friction.static_friction(), friction.dynamic_friction()],
                "visuals": len(plant.GetVisualGeometriesForBody(body))}
print(json.dumps(out))
"""


def test_model_files_parse_and_match_the_station_models(tmp_path):
    """models/table.sdf (via package://rearrange_drake) and a generated block SDF parse, and
    describe what the station builds through the plant API.

    Parsed in a subprocess with DRAKE_ALLOW_NETWORK=package_map: Drake 1.51 cannot construct a
    Parser at all under DRAKE_ALLOW_NETWORK=none (its default PackageMap declares the remote
    drake_models). No file here refers to drake_models, so nothing is downloaded."""
    import json
    import subprocess
    import sys

    assert os.environ.get("DRAKE_ALLOW_NETWORK") == "none"
    assert (models_dir() / "package.xml").is_file()
    for path in models_dir().rglob("*"):
        if path.suffix in (".sdf", ".urdf", ".yaml", ".xml", ".obj", ".mtl"):
            assert "drake_models" not in path.read_text(), path
    spec = _spec(block_id=5, static_friction=0.35, dynamic_friction=0.25)
    sdf = write_block_model(spec, tmp_path)
    env = dict(os.environ, DRAKE_ALLOW_NETWORK="package_map")
    run = subprocess.run([sys.executable, "-c", _PARSE_SCRIPT, str(sdf)], env=env, capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, run.stderr
    parsed = json.loads(run.stdout.strip().splitlines()[-1])

    from rearrange_drake.robot.scenario import TableConfig

    table = TableConfig()
    assert parsed["table"]["collisions"] == 0 and parsed["table"]["frame"]
    np.testing.assert_allclose(parsed["table"]["box"], table.size_m)
    assert parsed["table"]["accepting"]  # rendered only by a renderer that no camera uses

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.002), builder)
    body = AddBlock(plant, spec, tmp_path)
    inspector = scene_graph.model_inspector()
    (col,) = plant.GetCollisionGeometriesForBody(body)
    props = inspector.GetProximityProperties(col)
    friction = props.GetProperty("material", "coulomb_friction")
    mine = {"name": plant.GetModelInstanceName(body.model_instance()), "mass": body.default_mass(),
            "box": list(inspector.GetShape(col).size()),
            "modulus": props.GetProperty("hydroelastic", "hydroelastic_modulus"),
            "dissipation": props.GetProperty("material", "hunt_crossley_dissipation"),
            "mu": [friction.static_friction(), friction.dynamic_friction()],
            "visuals": len(plant.GetVisualGeometriesForBody(body))}
    assert mine["name"] == parsed["block"]["name"] == "block_5"
    for key in ("mass", "box", "modulus", "dissipation", "mu", "visuals"):
        np.testing.assert_allclose(mine[key], parsed["block"][key], rtol=1e-9, err_msg=key)
    np.testing.assert_allclose(mine["box"], [0.0254, 0.0254, 0.0254 - RATTLE_ASYMMETRY_M])
    assert mine["mu"] == [0.35, 0.25]


def test_tag_image_layout_and_decoding():
    img = tag_image(17, 200)
    assert img.shape == (200, 200) and img.dtype == np.uint8
    dark = np.argwhere(img < 128)
    side = dark.max(axis=0) - dark.min(axis=0) + 1
    np.testing.assert_array_equal(side, [TAG_FRACTION * 200] * 2)  # black square is 80 % of the face
    assert dark.min() == 20 and img[:20].min() == 255  # centred in a white margin
    ids, _ = _detect(cv2.copyMakeBorder(img, 40, 40, 40, 40, cv2.BORDER_CONSTANT, value=255))
    assert ids == [17]
    np.testing.assert_array_equal(bottom_tag_image(17, 200), img[::-1])
    with pytest.raises(ValueError, match="tag id"):
        tag_image(587, 200)
    with pytest.raises(ValueError, match="pixels"):
        tag_image(1, 10)


def test_block_model_files_cache_and_parse(tmp_path):
    spec = _spec()
    sdf = write_block_model(spec, tmp_path)
    folder = sdf.parent
    assert sorted(p.name for p in folder.iterdir()) == ["block_3.mtl", "block_3.obj", "block_3.png", "block_3.sdf",
                                                        "block_3_collision.obj"]
    atlas = cv2.imread(str(folder / "block_3.png"))
    assert atlas.shape == (TEXTURE_PIXELS, 2 * TEXTURE_PIXELS, 3)
    np.testing.assert_array_equal(atlas[5, -5][::-1], np.round(np.array(spec.color_rgb) * 255))  # colour half
    mtime = sdf.stat().st_mtime_ns
    assert write_block_model(spec, tmp_path) == sdf and sdf.stat().st_mtime_ns == mtime  # reused
    other = write_block_model(_spec(dynamic_friction=0.2), tmp_path)
    assert other != sdf and other.parent.parent == folder.parent  # different physics, own folder
    text = sdf.read_text()
    assert "compliant_hydroelastic" in text and "<mass>0.03</mass>" in text
    assert f"{0.0254 - RATTLE_ASYMMETRY_M:.9g}" in text  # the anti-rattle asymmetry (drake#22213)

    with pytest.raises(ValueError, match="tag id"):
        write_block_model(_spec(block_id=600), tmp_path)
    with pytest.raises(ValueError, match="collision_shape"):
        write_block_model(_spec(collision_shape="sphere"), tmp_path)
    convex = _spec(block_id=4, collision_shape="convex", collision_height_trim_m=0.0)
    text = write_block_model(convex, tmp_path).read_text()
    assert "<drake:declare_convex/>" in text and "block_4_collision.obj" in text

    from pydrake.geometry import Convex

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.002), builder)
    body = AddBlock(plant, convex, tmp_path)
    (col,) = plant.GetCollisionGeometriesForBody(body)
    shape = scene_graph.model_inspector().GetShape(col)
    assert isinstance(shape, Convex)
    hull = shape.GetConvexHull()
    vertices = np.array([hull.vertex(i) for i in range(hull.num_vertices())])
    assert len(vertices) == 8
    np.testing.assert_allclose(vertices.max(axis=0) - vertices.min(axis=0), [0.0254] * 3)
    assert hex_to_rgb("#ff0000") == (1.0, 0.0, 0.0)
    assert "rearrange_drake" in str(default_cache_dir())


def test_rendered_tags_read_upright_from_above_and_below(tmp_path):
    """Render one yawed block from above and below: tag id = block id, corners where tags.py says."""
    from pydrake.systems.sensors import ApplyCameraConfig, CameraConfig
    from pydrake.common.schema import Transform
    from pydrake.geometry import RenderEngineVtkParams
    from pydrake.systems.lcm import LcmBuses
    from pydrake.lcm import DrakeLcm

    spec = _spec(block_id=42, size_m=(0.04, 0.04, 0.04))
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.0), builder)
    body = AddBlock(plant, spec, tmp_path)
    yaw = math.radians(30)
    X_WB = RigidTransform(RotationMatrix.MakeZRotation(yaw), [0.01, -0.02, 0.02])
    plant.WeldFrames(plant.world_frame(), body.body_frame(), X_WB)
    plant.Finalize()
    buses = LcmBuses()
    buses.Add("default", DrakeLcm("memq://"))
    cams = {"above": RollPitchYaw(math.pi, 0, 0), "below": RollPitchYaw(0, 0, 0)}
    configs = {}
    for name, rpy in cams.items():
        c = CameraConfig(name=name, width=320, height=240, renderer_name="vtk",
                         renderer_class=RenderEngineVtkParams(), background=CameraConfig().background)
        c.X_PB = Transform(RigidTransform(rpy, [0, 0, 0.4 if name == "above" else -0.4]))
        ApplyCameraConfig(config=c, builder=builder, lcm_buses=buses)
        configs[name] = c
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    for name, face in (("above", "top"), ("below", "bottom")):
        sensor = diagram.GetSubsystemByName(f"rgbd_sensor_{name}")
        img = sensor.GetOutputPort("color_image").Eval(sensor.GetMyContextFromRoot(context)).data[:, :, :3]
        gray = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2GRAY)
        ids, corners = _detect(gray)
        assert ids == [42], (name, ids)
        # project the expected corners (block frame, on the face) into the image
        color_camera, _ = configs[name].MakeCameras()
        K = color_camera.core().intrinsics().intrinsic_matrix()
        X_WC = configs[name].X_PB.GetDeterministicValue()
        z_face = 0.02 if face == "top" else -0.02
        expected = []
        for x, y in tag_corners_block_frame(face, 0.04):
            p_C = X_WC.inverse() @ (X_WB @ np.array([x, y, z_face]))
            uvw = K @ p_C
            expected.append(uvw[:2] / uvw[2])
        np.testing.assert_allclose(corners[0].reshape(4, 2), np.array(expected), atol=1.5, err_msg=name)


def test_every_model_file_is_installed_with_the_package():
    """pyproject's data-files ship models/ as <prefix>/share/rearrange_drake/models (so
    package://rearrange_drake/... resolves from an installed wheel) and the problem
    library as <prefix>/share/rearrange_drake/problems: every file is listed."""
    import fnmatch
    import tomllib

    root = models_dir().parent
    config = tomllib.loads((root / "pyproject.toml").read_text())
    data_files = config["tool"]["setuptools"]["data-files"]
    shipped = {}
    for target, patterns in data_files.items():
        assert target.startswith(("share/rearrange_drake/models", "share/rearrange_drake/problems")), target
        for pattern in patterns:
            shipped[pattern] = target
    files = [p for p in models_dir().rglob("*") if p.is_file() and "__pycache__" not in p.parts]
    files += sorted((root / "problems").glob("*.yaml"))
    for path in files:
        rel = path.relative_to(root).as_posix()
        hits = [t for p, t in shipped.items() if fnmatch.fnmatch(rel, p)]
        assert hits, f"{rel} is not in [tool.setuptools.data-files]"
        expected = "share/rearrange_drake/" + path.parent.relative_to(root).as_posix()
        assert hits[0] == expected, rel
