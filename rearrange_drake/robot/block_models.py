"""Generated block models: one SDFormat model per block, with a tag36h11 texture top and bottom.

Each block ``k`` becomes model ``block_k`` with one body ``block_k`` (frame at the cube's
centre), a compliant-hydroelastic box collision, and a textured OBJ visual: the top and bottom
faces carry tag ``k`` (orientation as documented in :mod:`rearrange_drake.robot.tags`); on a cube
the four sides carry it too, inside a thin frame of the class colour (a cube that rolled onto a
side stays visible to the cameras), otherwise the sides are the class colour. Files are written
under a cache folder (never into the package), in a sub-folder named by a hash of everything
that goes into them, so runs with different physics or problems never overwrite each other and
a second run reuses the files.

:func:`AddBlock` puts the same model into a MultibodyPlant through the plant API rather than
the Parser: in Drake 1.51 merely constructing a ``Parser`` raises when
``DRAKE_ALLOW_NETWORK=none`` (its default PackageMap registers the remote ``drake_models``
package), and the tests run that way. The SDF file describes the identical model for other
tools (tests/test_models.py parses it and compares).
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..core.files import write_bytes_atomic
from .tags import SIDE_FACE_AXES, check_tag_id, tag_image

GENERATOR_VERSION = 3
TEXTURE_PIXELS = 200  # per face side: a multiple of 10, so the tag's black square is exactly 80 %
SIDE_FRAME_FRACTION = 0.03
"""Width of the class-colour frame round a side face's tag, as a fraction of the face side (the
rest of the tag's white margin, 7 %, stays white: the detector needs it)."""
RATTLE_ASYMMETRY_M = 1e-4
"""Default ``collision_height_trim_m``: Drake issue #22213 reports that a perfect hydroelastic cube
resting on a plane can rattle and that shortening one side by 1e-4 m removes it."""
COLLISION_SHAPES = ("box", "convex")


@dataclass(frozen=True)
class BlockSpec:
    """What one block model is made of (SI units)."""

    block_id: int
    size_m: tuple[float, float, float]  # x, y, z edge lengths
    color_rgb: tuple[float, float, float]  # 0..1
    mass_kg: float
    static_friction: float
    dynamic_friction: float
    hydroelastic_modulus_pa: float
    hunt_crossley_dissipation_s_per_m: float
    relaxation_time_s: float | None = None  # for the SAP-family approximations; None: Drake's default
    collision_shape: str = "box"
    """``box``: a Drake Box (compliant mesh along its medial axis); ``convex``: the cube as a
    Convex hull mesh (compliant mesh: 12 tetrahedra to the centroid, the same pressure field for a
    cube, fewer contact polygons)."""
    collision_height_trim_m: float = RATTLE_ASYMMETRY_M
    """The collision geometry is this much shorter than the cube (z); the visual is the full cube."""

    @property
    def collision_size_m(self) -> tuple[float, float, float]:
        sx, sy, sz = self.size_m
        return (sx, sy, sz - self.collision_height_trim_m)


def default_cache_dir() -> Path:
    """``$REARRANGE_CACHE`` or ``$XDG_CACHE_HOME/rearrange_drake`` (``~/.cache/rearrange_drake``)."""
    env = os.environ.get("REARRANGE_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "rearrange_drake"


def _is_cube(spec: BlockSpec) -> bool:
    return max(spec.size_m) - min(spec.size_m) <= 1e-9 * max(spec.size_m)


def _atlas_png(spec: BlockSpec) -> bytes:
    """Texture atlas (RGB PNG, 2P x P): left half the top tag; right half the side faces' texture,
    on a cube the tag in a class-colour frame (``SIDE_FRAME_FRACTION``), else the class colour."""
    import cv2

    p = TEXTURE_PIXELS
    tag = tag_image(spec.block_id, p)
    colour = np.round(np.asarray(spec.color_rgb) * 255).astype(np.uint8)
    atlas = np.empty((p, 2 * p, 3), dtype=np.uint8)
    atlas[:, :p, :] = tag[:, :, None]
    atlas[:, p:, :] = colour
    if _is_cube(spec):
        f = int(round(SIDE_FRAME_FRACTION * p))
        atlas[f:p - f, p + f:2 * p - f, :] = tag[f:p - f, f:p - f, None]
    ok, buf = cv2.imencode(".png", atlas[:, :, ::-1])  # OpenCV writes BGR
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def _obj_text(spec: BlockSpec, mtl_name: str) -> str:
    """A cuboid OBJ with UVs: top face tag (right = +x, up = +y), bottom tag (right = +x, up = -y);
    on a cube the side tags as ``tags.SIDE_FACE_AXES`` says, otherwise plain colour sides."""
    half = np.array(spec.size_m, dtype=float) / 2
    sx, sy, sz = half
    eps = 0.5 / (2 * TEXTURE_PIXELS)  # keep each face's texture inside its half of the atlas
    lines = [f"mtllib {mtl_name}", "usemtl block"]
    verts: list[tuple[float, float, float]] = []
    uvs: list[tuple[float, float]] = []
    faces: list[tuple[int, int]] = []  # (first vertex index, normal index)
    normals = [(0, 0, 1), (0, 0, -1), (1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0)]
    side_tags = _is_cube(spec)

    def face_uv(p, right, up, atlas_half: int) -> tuple[float, float]:
        """UV of corner ``p`` on a face textured with image right / up along block axes ``right`` / ``up``."""
        a = float(np.dot(p, right)) / (2 * float(np.dot(half, np.abs(right))))
        b = float(np.dot(p, up)) / (2 * float(np.dot(half, np.abs(up))))
        return ((a + 0.5) * (0.5 - 2 * eps) + eps + 0.5 * atlas_half, b + 0.5)

    # faces as counter-clockwise (seen from outside) quads, with (image right, image up) axes
    quads = [
        ([(-sx, -sy, sz), (sx, -sy, sz), (sx, sy, sz), (-sx, sy, sz)], 0, ((1, 0, 0), (0, 1, 0))),  # top
        ([(-sx, sy, -sz), (sx, sy, -sz), (sx, -sy, -sz), (-sx, -sy, -sz)], 1, ((1, 0, 0), (0, -1, 0))),  # bottom
        ([(sx, -sy, -sz), (sx, sy, -sz), (sx, sy, sz), (sx, -sy, sz)], 2, SIDE_FACE_AXES["+x"]),
        ([(-sx, sy, -sz), (-sx, -sy, -sz), (-sx, -sy, sz), (-sx, sy, sz)], 3, SIDE_FACE_AXES["-x"]),
        ([(sx, sy, -sz), (-sx, sy, -sz), (-sx, sy, sz), (sx, sy, sz)], 4, SIDE_FACE_AXES["+y"]),
        ([(-sx, -sy, -sz), (sx, -sy, -sz), (sx, -sy, sz), (-sx, -sy, sz)], 5, SIDE_FACE_AXES["-y"]),
    ]
    for corners, normal, (right, up) in quads:
        faces.append((len(verts), normal))
        for x, y, z in corners:
            verts.append((x, y, z))
            if normal < 2:
                uvs.append(face_uv((x, y, z), right, up, 0))
            elif side_tags:
                uvs.append(face_uv((x, y, z), right, up, 1))
            else:
                uvs.append((0.75, 0.5))
    lines += [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in verts]
    lines += [f"vt {u:.9g} {v:.9g}" for u, v in uvs]
    lines += [f"vn {a} {b} {c}" for a, b, c in normals]
    for first, n in faces:
        idx = [first + i + 1 for i in range(4)]
        lines.append("f " + " ".join(f"{i}/{i}/{n + 1}" for i in idx))
    return "\n".join(lines) + "\n"


def _mtl_text(png_name: str) -> str:
    return ("newmtl block\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\nNs 1\nd 1\nillum 1\n"
            f"map_Kd {png_name}\n")


def _inertia(spec: BlockSpec) -> tuple[float, float, float]:
    x, y, z = spec.size_m
    m = spec.mass_kg
    return (m * (y * y + z * z) / 12, m * (x * x + z * z) / 12, m * (x * x + y * y) / 12)


def _collision_obj_text(spec: BlockSpec) -> str:
    """The collision cube (``collision_size_m``) as a closed triangle mesh, outward normals."""
    x, y, z = (s / 2 for s in spec.collision_size_m)
    verts = [(-x, -y, -z), (x, -y, -z), (x, y, -z), (-x, y, -z), (-x, -y, z), (x, -y, z), (x, y, z), (-x, y, z)]
    tris = [(1, 3, 2), (1, 4, 3), (5, 6, 7), (5, 7, 8), (1, 2, 6), (1, 6, 5), (2, 3, 7), (2, 7, 6),
            (3, 4, 8), (3, 8, 7), (4, 1, 5), (4, 5, 8)]
    return ("".join(f"v {a:.9g} {b:.9g} {c:.9g}\n" for a, b, c in verts)
            + "".join(f"f {a} {b} {c}\n" for a, b, c in tris))


def _sdf_text(spec: BlockSpec, obj_name: str) -> str:
    name = f"block_{spec.block_id}"
    cx, cy, cz = spec.collision_size_m
    if spec.collision_shape == "convex":
        geometry = (f"<mesh><uri>{name}_collision.obj</uri><drake:declare_convex/></mesh>")
    else:
        geometry = f"<box><size>{cx:.9g} {cy:.9g} {cz:.9g}</size></box>"
    ixx, iyy, izz = _inertia(spec)
    relax = ("" if spec.relaxation_time_s is None
             else f"\n          <drake:relaxation_time>{spec.relaxation_time_s:.9g}</drake:relaxation_time>")
    return f"""<?xml version="1.0"?>
<!-- Generated by rearrange_drake.robot.block_models (version {GENERATOR_VERSION}); do not edit. -->
<sdf version="1.9" xmlns:drake="http://drake.mit.edu">
  <model name="{name}">
    <link name="{name}">
      <inertial>
        <mass>{spec.mass_kg:.9g}</mass>
        <inertia>
          <ixx>{ixx:.9g}</ixx><iyy>{iyy:.9g}</iyy><izz>{izz:.9g}</izz>
          <ixy>0</ixy><ixz>0</ixz><iyz>0</iyz>
        </inertia>
      </inertial>
      <collision name="collision">
        <geometry>
          {geometry}
        </geometry>
        <drake:proximity_properties>
          <drake:compliant_hydroelastic/>
          <drake:hydroelastic_modulus>{spec.hydroelastic_modulus_pa:.9g}</drake:hydroelastic_modulus>
          <drake:hunt_crossley_dissipation>{spec.hunt_crossley_dissipation_s_per_m:.9g}</drake:hunt_crossley_dissipation>{relax}
          <drake:mu_static>{spec.static_friction:.9g}</drake:mu_static>
          <drake:mu_dynamic>{spec.dynamic_friction:.9g}</drake:mu_dynamic>
        </drake:proximity_properties>
      </collision>
      <visual name="visual">
        <geometry>
          <mesh><uri>{obj_name}</uri></mesh>
        </geometry>
      </visual>
    </link>
  </model>
</sdf>
"""


def block_spec_key(spec: BlockSpec) -> str:
    """A short hash of everything in the generated files (the cache folder's name)."""
    payload = json.dumps({"v": GENERATOR_VERSION, "px": TEXTURE_PIXELS, "spec": asdict(spec)}, sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


def write_block_model(spec: BlockSpec, cache_dir: str | os.PathLike | None = None) -> Path:
    """Write (or reuse) block ``spec.block_id``'s SDF, OBJ, MTL and PNG; returns the SDF path."""
    check_tag_id(spec.block_id)
    if spec.collision_shape not in COLLISION_SHAPES:
        raise ValueError(f"collision_shape must be one of {COLLISION_SHAPES}, got {spec.collision_shape!r}")
    if not 0 <= spec.collision_height_trim_m < 0.1 * spec.size_m[2] or min(spec.size_m) <= 0:
        raise ValueError(f"need positive sizes and 0 <= collision_height_trim_m < 10 % of the height, got "
                         f"{spec.size_m}, {spec.collision_height_trim_m}")
    root = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    folder = root / "blocks" / f"block_{spec.block_id}_{block_spec_key(spec)}"
    sdf = folder / f"block_{spec.block_id}.sdf"
    if sdf.is_file():
        return sdf
    folder.mkdir(parents=True, exist_ok=True)
    stem = f"block_{spec.block_id}"
    write_bytes_atomic(_atlas_png(spec), folder / f"{stem}.png")
    write_bytes_atomic(_mtl_text(f"{stem}.png").encode(), folder / f"{stem}.mtl")
    write_bytes_atomic(_obj_text(spec, f"{stem}.mtl").encode(), folder / f"{stem}.obj")
    write_bytes_atomic(_collision_obj_text(spec).encode(), folder / f"{stem}_collision.obj")
    write_bytes_atomic(_sdf_text(spec, f"{stem}.obj").encode(), sdf)  # last: its presence marks completion
    return sdf


def write_block_models(specs, cache_dir: str | os.PathLike | None = None) -> list[Path]:
    """:func:`write_block_model` for each spec, in order."""
    return [write_block_model(s, cache_dir) for s in specs]


def block_proximity_properties(spec: BlockSpec):
    """Drake ProximityProperties of the block's collision box (compliant hydroelastic)."""
    from pydrake.geometry import AddCompliantHydroelasticProperties, AddContactMaterial, ProximityProperties
    from pydrake.multibody.plant import CoulombFriction

    props = ProximityProperties()
    # The resolution hint is ignored for boxes (Drake meshes a compliant box along its medial axis).
    AddCompliantHydroelasticProperties(resolution_hint=max(spec.size_m), hydroelastic_modulus=spec.hydroelastic_modulus_pa,
                                       properties=props)
    AddContactMaterial(dissipation=spec.hunt_crossley_dissipation_s_per_m,
                       friction=CoulombFriction(spec.static_friction, spec.dynamic_friction), properties=props)
    if spec.relaxation_time_s is not None:
        props.AddProperty("material", "relaxation_time", float(spec.relaxation_time_s))
    return props


def AddBlock(plant, spec: BlockSpec, cache_dir: str | os.PathLike | None = None):
    """Add block ``spec`` to ``plant`` (before Finalize) as model instance and free body ``block_k``.

    Writes (or reuses) the block's files, then registers: the mass and inertia of a solid box,
    the collision geometry (``spec.collision_shape``, ``collision_size_m``: shortened by
    ``collision_height_trim_m``, Drake issue #22213), and the textured OBJ visual with
    illustration and perception roles. Returns the RigidBody.
    """
    from pydrake.geometry import Box, Convex, GeometryInstance, IllustrationProperties, Mesh, PerceptionProperties
    from pydrake.math import RigidTransform
    from pydrake.multibody.tree import SpatialInertia

    sdf = write_block_model(spec, cache_dir)
    name = f"block_{spec.block_id}"
    instance = plant.AddModelInstance(name)
    sx, sy, sz = spec.size_m
    body = plant.AddRigidBody(name, instance, SpatialInertia.SolidBoxWithMass(spec.mass_kg, sx, sy, sz))
    shape = (Convex(str(sdf.parent / f"{name}_collision.obj")) if spec.collision_shape == "convex"
             else Box(*spec.collision_size_m))
    plant.RegisterCollisionGeometry(body, RigidTransform(), shape, "collision", block_proximity_properties(spec))
    visual = GeometryInstance(RigidTransform(), Mesh(str(sdf.with_suffix(".obj"))), f"{name}_visual")
    visual.set_illustration_properties(IllustrationProperties())
    visual.set_perception_properties(PerceptionProperties())
    plant.RegisterVisualGeometry(body, visual)
    return body


__all__ = ["AddBlock", "BlockSpec", "COLLISION_SHAPES", "block_proximity_properties", "GENERATOR_VERSION", "RATTLE_ASYMMETRY_M",
           "SIDE_FRAME_FRACTION", "TEXTURE_PIXELS",
           "default_cache_dir", "write_block_model", "write_block_models"]
