"""The Drake station's scenario: a dataclass loaded from YAML with Drake's typed loader.

In the style of Drake's ``examples/hardware_sim`` and the manipulation course: every field has a
documented default, a YAML file overrides only what it names, and unknown keys are errors.
Example (``models/scenarios/smoke.yaml``)::

    problem: sorting-32
    seed: 0
    block: {mass_kg: 0.03}
    plant_config: {time_step: 0.004, discrete_contact_approximation: lagged}
    cameras:
      under_table: {width: 640, height: 480, ...}

Units are SI (metres, seconds, radians, kilograms, pascals) except ``problem``, whose poses are
in the problem's own units; ``meters_per_unit`` maps them to the world (world origin at the
table-top centre, z up). Optional fields (None: "the problem's value") are resolved into numbers
once, by :func:`rearrange_drake.robot.station_spec.ResolveStationSpec`.
"""

# No ``from __future__ import annotations`` here: Drake's yaml_load_typed reads the dataclass
# field types at run time and misreads string annotations.
import copy
import dataclasses as dc
import math
import os
from pathlib import Path
from typing import Optional

from pydrake.lcm import DrakeLcmParams
from pydrake.manipulation import IiwaDriver
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.analysis import SimulatorConfig
from pydrake.systems.sensors import CameraConfig
from pydrake.visualization import VisualizationConfig

from ..core.errors import InputError
from ..core.files import check_yaml_text, read_yaml_text
from ..core.yaml_nodes import excerpt
from .closed_loop_config import ClosedLoopConfig, closed_loop_errors
from .hardware.config import HardwareConfig, hardware_errors
from .arm_model import DEFAULT_BASE_XYZ_M, DEFAULT_BASE_YAW_RAD, DEFAULT_HOME_POSITIONS_RAD

ESTIMATORS = ("ground_truth", "apriltag")
"""The values of ``Scenario.estimator`` (built by
:func:`rearrange_drake.robot.perception.wiring.AddPoseEstimator`)."""

IIWA_CONTROL_MODE = "position_and_torque"
"""The only iiwa driver control mode the station supports: its inputs are ``iiwa.position``
and ``iiwa.feedforward_torque``."""


@dc.dataclass
class BlockPhysics:
    """Physical properties shared by every block (SI).

    ``size_m`` None: each block's problem size (x, y) times ``meters_per_unit``; otherwise the
    edge length of every block's x and y. ``height_m`` None: the smaller of the block's x and y
    (a cube). Friction None: the problem's surrogate ``block_friction`` (block against block;
    Drake combines two materials' coefficients as 2 mu1 mu2 / (mu1 + mu2)).
    ``hydroelastic_modulus_pa`` and ``hunt_crossley_dissipation_s_per_m`` are the compliant
    hydroelastic box's properties; ``relaxation_time_s`` (None: Drake's default) is used by the
    SAP-family approximations (sap, similar, lagged). ``collision_shape``: ``box`` (a Drake
    Box) or ``convex`` (the cube as a Convex mesh: the same pressure field with fewer contact
    polygons); the collision geometry is ``collision_height_trim_m`` shorter than the cube
    (Drake issue #22213: a perfect cube can rattle on a plane, and 1e-4 m is the issue's remedy;
    no rattle was seen here at 2 or 4 ms, so the default is 0: ``benchmarks/sim_speed.md``).
    """

    mass_kg: float = 0.03
    size_m: Optional[float] = None
    height_m: Optional[float] = None
    static_friction: Optional[float] = None
    dynamic_friction: Optional[float] = None
    hydroelastic_modulus_pa: float = 5e6
    hunt_crossley_dissipation_s_per_m: float = 5.0
    relaxation_time_s: Optional[float] = None
    collision_shape: str = "box"
    collision_height_trim_m: float = 0.0


@dc.dataclass
class TableConfig:
    """The table (SI): a slab ``size_m`` (x, y, thickness) whose top face is the world's z = 0.

    Contact (``contact_shape``): a rigid hydroelastic half space z <= 0 on the world body with
    static and dynamic friction ``friction`` (so a block pushed past the slab's edge does not
    fall), or the slab as a rigid hydroelastic box. The slab is
    visual only (Meshcat); cameras do not render it, so a camera under the table sees the
    blocks' bottom tags. ``models/table.sdf`` describes the default table.
    """

    size_m: list[float] = dc.field(default_factory=lambda: [1.0, 0.8, 0.05])
    friction: float = 0.3
    contact_shape: str = "half_space"
    """``half_space`` (default, about half the cost per step with many blocks) or ``box`` (the
    slab itself as a rigid hydroelastic box, so blocks can fall off its edges)."""
    color_rgba: list[float] = dc.field(default_factory=lambda: [0.82, 0.74, 0.6, 1.0])


def _default_driver() -> IiwaDriver:
    return IiwaDriver(control_mode=IIWA_CONTROL_MODE)


@dc.dataclass
class ArmConfig:
    """Arm base pose in the world, home posture and the simulated joint controller.

    Base pose and home posture default to :mod:`rearrange_drake.robot.arm_model`'s.
    ``driver`` is Drake's ``IiwaDriver`` config, passed as it is to ``SimIiwaDriver`` in
    simulation: ``desired_kp_gains`` (7, 1/s^2, None: Drake's iiwa defaults) are the position
    gains of its inverse-dynamics controller, ``ext_joint_filter_tau`` (s) the time constant of
    its external-torque filter; ``control_mode`` must be ``position_and_torque``. Example:
    ``arm: {driver: {desired_kp_gains: [100, 100, 100, 100, 100, 100, 100]}}``.
    """

    base_xyz_m: list[float] = dc.field(default_factory=lambda: list(DEFAULT_BASE_XYZ_M))
    base_yaw_rad: float = DEFAULT_BASE_YAW_RAD
    home_positions_rad: list[float] = dc.field(default_factory=lambda: list(DEFAULT_HOME_POSITIONS_RAD))
    driver: IiwaDriver = dc.field(default_factory=_default_driver)


@dc.dataclass
class PusherConfig:
    """The fence pusher and how pushes are executed (SI).

    ``width_m`` (across the push) / ``thickness_m`` (along it) None: the problem's pusher
    length / thickness times ``meters_per_unit``. Heights are of the fence's bottom edge above
    the table top. ``return_home``: after each push the arm returns to its home posture (True)
    or waits above the push's end and goes straight to the next pre-push pose (False, the
    default). ``transit_speed_m_per_s``: the most the fence may average between two poses in a
    transit (the joint velocity and acceleration limits usually bind first). ``safe_height_m``:
    None (the default) is the tallest block's height plus 9.6 mm (0.035 m for one-inch
    blocks); the station refuses one that does not clear the tallest block by 8 mm.
    """

    width_m: Optional[float] = None
    thickness_m: Optional[float] = None
    height_m: float = 0.03
    push_height_m: float = 0.003
    safe_height_m: Optional[float] = None
    speed_m_per_s: float = 0.15
    transit_speed_m_per_s: float = 0.75
    return_home: bool = False


def _default_plant_config() -> MultibodyPlantConfig:
    return MultibodyPlantConfig(time_step=0.004, discrete_contact_approximation="lagged",
                                contact_model="hydroelastic_with_fallback")


def _default_lcm_buses() -> dict:
    return {"default": DrakeLcmParams(lcm_url="memq://")}


@dc.dataclass
class Scenario:
    """Everything the station needs (see the module docstring).

    - ``problem``: a library problem name or a problem file path; ``seed``: the seed the task's
      initial state is drawn with (``problem.make_task(seed)``).
    - ``meters_per_unit``: metres per problem length unit (None: the problem's own
      ``units.meters_per_unit``; 0.001 for mm problems, 0.00635 for paper-unit problems).
    - ``block``, ``table``, ``arm``, ``pusher``: see their classes.
    - ``plant_config``: Drake's MultibodyPlantConfig (time step 4 ms, ``lagged``, hydroelastic
      with fallback by default: 2.2 times less CPU than 2 ms with 32 blocks, and push by push
      from identical states within 0.82 mm mean of it with no push's outcome changed; the
      alternatives' speed and accuracy are compared in ``benchmarks/sim_speed.md`` and
      ``benchmarks/time_step_check.md``).
    - ``cameras``: name -> CameraConfig (applied with ApplyCameraConfig; the config's ``name``
      is set to the key).
    - ``estimator``: ``ground_truth`` or ``apriltag`` (the station's ``estimated_poses``).
    - ``visualization``: used when the station gets a Meshcat.
    - ``lcm_buses``: bus name -> DrakeLcmParams. The hardware station talks to the robot on
      ``arm.driver.lcm_bus`` (``default``); the default is the process-local ``memq://`` so nothing leaves the process
      unless a scenario names a real URL (e.g. ``udpm://239.255.76.67:7667?ttl=0``).
    - ``simulator_config``: Drake's SimulatorConfig for whoever simulates the station (target
      real-time rate 0: as fast as possible; apply it with
      ``ApplySimulatorConfig(scenario.simulator_config, simulator)``); ``rearrange sim`` reads
      its ``target_realtime_rate``.
    - ``closed_loop``: how the planner system runs the loop (``rearrange run``; see
      :class:`~rearrange_drake.robot.closed_loop_config.ClosedLoopConfig`).
    - ``hardware``: the real cameras and safety limits of ``rearrange run --hardware`` (see
      :class:`~rearrange_drake.robot.hardware.config.HardwareConfig`; unused in simulation).
    """

    problem: str = "sorting-32"
    seed: int = 0
    meters_per_unit: Optional[float] = None
    block: BlockPhysics = dc.field(default_factory=BlockPhysics)
    table: TableConfig = dc.field(default_factory=TableConfig)
    arm: ArmConfig = dc.field(default_factory=ArmConfig)
    pusher: PusherConfig = dc.field(default_factory=PusherConfig)
    plant_config: MultibodyPlantConfig = dc.field(default_factory=_default_plant_config)
    cameras: dict[str, CameraConfig] = dc.field(default_factory=dict)
    estimator: str = "ground_truth"
    visualization: VisualizationConfig = dc.field(default_factory=VisualizationConfig)
    lcm_buses: dict[str, DrakeLcmParams] = dc.field(default_factory=_default_lcm_buses)
    simulator_config: SimulatorConfig = dc.field(default_factory=SimulatorConfig)
    closed_loop: ClosedLoopConfig = dc.field(default_factory=ClosedLoopConfig)
    hardware: HardwareConfig = dc.field(default_factory=HardwareConfig)
    publish_camera_images_lcm: bool = False
    """Also publish each camera's images on LCM (``DRAKE_RGBD_CAMERA_IMAGES_<name>``, on the
    camera's ``lcm_bus`` of ``lcm_buses``) at its ``fps``, as ApplyCameraConfig does. Off by
    default: the station then gives ApplyCameraConfig Drake's opt-out bus (``memq://null``), so
    the images are only the station's output ports, rendered when something reads them."""
    source: str = ""
    """Where the scenario came from (set by LoadScenario; for error messages)."""


def scenarios_dir() -> Path:
    """The folder of the shipped scenario files (``models/scenarios``)."""
    from ..core.data_paths import models_dir

    return models_dir() / "scenarios"


def resolve_scenario_path(name_or_path: str | os.PathLike) -> Path:
    """A file path as given, or the shipped scenario of that name (``models/scenarios/NAME.yaml``)."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.exists():
        if not p.is_file():
            raise InputError(str(p), "", "no such scenario file")
        return p
    candidate = scenarios_dir() / f"{name_or_path}.yaml"
    if candidate.is_file():
        return candidate
    names = sorted(q.stem for q in scenarios_dir().glob("*.yaml"))
    raise InputError(str(name_or_path), "", f"no such scenario file or shipped scenario (shipped: {', '.join(names)})")


def LoadScenario(*, filename: str | os.PathLike | None = None, data: str | None = None,
                 scenario_name: str | None = None, defaults: Scenario | None = None) -> Scenario:
    """Load a Scenario from a YAML file or string (exactly one), optionally from the top-level
    key ``scenario_name``; fields not given keep ``defaults`` (or the dataclass defaults).

    ``filename`` may also be the name of a shipped scenario (``smoke``, ``sorting-32``,
    ``word-icra``). Raises InputError (file, key, message) for bad YAML, unknown keys, wrong
    types or invalid values.
    """
    from pydrake.common.yaml import yaml_load_typed

    if (filename is None) == (data is None):
        raise ValueError("LoadScenario needs exactly one of filename= or data=")
    source = "<scenario>"
    kwargs = {}
    if filename is not None:
        path = resolve_scenario_path(filename)
        source = str(path)
        kwargs["data"] = read_yaml_text(path)
    else:
        kwargs["data"] = data
    # the resource budget and duplicate-key check of every YAML read, before Drake's loader
    check_yaml_text(kwargs["data"], source)
    try:
        scenario = yaml_load_typed(schema=Scenario, child_name=scenario_name,
                                   defaults=copy.deepcopy(defaults) if defaults is not None else Scenario(),
                                   **kwargs)
    except Exception as exc:  # the loader raises RuntimeError/TypeError/ValueError/yaml errors
        message = " ".join(str(exc).split())
        message = message if len(message) <= 300 else message[:297] + "..."
        key = _locate_bad_key(kwargs["data"], scenario_name)
        raise InputError(source, key if key is not None else (scenario_name or ""),
                         f"invalid scenario: {message}") from None
    scenario.source = source
    if filename is not None:
        _resolve_relative_problem(scenario, Path(source).parent)
    validate_scenario(scenario)
    return scenario


def _locate_bad_key(text: str, child_name: str | None) -> str | None:
    """The dotted key path of the first field the typed loader rejects, or None if unknown."""
    import typing

    from pydrake.common.yaml import yaml_dump, yaml_load_data, yaml_load_typed

    try:
        data = yaml_load_data(text)
        if child_name is not None:
            data = data[child_name]
    except Exception:
        return None

    def locate(schema, node, prefix):
        if not isinstance(node, dict):
            return None
        try:
            hints = typing.get_type_hints(schema) if dc.is_dataclass(schema) else {}
        except Exception:
            hints = {}
        for key, value in node.items():
            if key == "_tag":
                continue
            try:
                yaml_load_typed(schema=schema, data=yaml_dump({key: value}))
                continue
            except Exception:
                pass
            sub = hints.get(key)
            if sub is not None and dc.is_dataclass(sub):
                deeper = locate(sub, value, f"{prefix}{key}.")
                if deeper is not None:
                    return deeper
            return f"{prefix}{key}"
        return None

    return locate(Scenario, data, f"{child_name}." if child_name else "")


def _resolve_relative_problem(scenario: Scenario, folder: Path) -> None:
    """A problem given as a relative file path is taken relative to the scenario file."""
    p = Path(scenario.problem)
    if p.suffix in (".yaml", ".yml") and not p.is_absolute():
        scenario.problem = str((folder / p).resolve())


def _fail(scenario: Scenario, key: str, message: str) -> InputError:
    return InputError(scenario.source or "<scenario>", key, message)


def _positive(scenario: Scenario, key: str, value, *, allow_none: bool = False, nonneg: bool = False) -> None:
    if value is None and allow_none:
        return
    ok = isinstance(value, (int, float)) and math.isfinite(value) and (value >= 0 if nonneg else value > 0)
    if not ok:
        raise _fail(scenario, key, f"must be {'>= 0' if nonneg else '> 0'}, got {excerpt(value)}")


def validate_scenario(scenario: Scenario) -> None:
    """Check values the typed loader cannot (ranges, lengths, names); raises InputError."""
    b = scenario.block
    _positive(scenario, "meters_per_unit", scenario.meters_per_unit, allow_none=True)
    _positive(scenario, "block.mass_kg", b.mass_kg)
    _positive(scenario, "block.size_m", b.size_m, allow_none=True)
    _positive(scenario, "block.height_m", b.height_m, allow_none=True)
    _positive(scenario, "block.static_friction", b.static_friction, allow_none=True, nonneg=True)
    _positive(scenario, "block.dynamic_friction", b.dynamic_friction, allow_none=True, nonneg=True)
    _positive(scenario, "block.hydroelastic_modulus_pa", b.hydroelastic_modulus_pa)
    _positive(scenario, "block.hunt_crossley_dissipation_s_per_m", b.hunt_crossley_dissipation_s_per_m, nonneg=True)
    _positive(scenario, "block.relaxation_time_s", b.relaxation_time_s, allow_none=True, nonneg=True)
    if b.collision_shape not in ("box", "convex"):
        raise _fail(scenario, "block.collision_shape", f"must be box or convex, got {excerpt(b.collision_shape)}")
    _positive(scenario, "block.collision_height_trim_m", b.collision_height_trim_m, nonneg=True)
    _positive(scenario, "table.friction", scenario.table.friction, nonneg=True)
    if scenario.table.contact_shape not in ("half_space", "box"):
        raise _fail(scenario, "table.contact_shape", f"must be half_space or box, got {excerpt(scenario.table.contact_shape)}")
    if len(scenario.table.size_m) != 3:
        raise _fail(scenario, "table.size_m", f"needs 3 values (x, y, thickness), got {len(scenario.table.size_m)}")
    for i, v in enumerate(scenario.table.size_m):
        _positive(scenario, f"table.size_m[{i}]", v)
    if len(scenario.table.color_rgba) != 4 or not all(0 <= c <= 1 for c in scenario.table.color_rgba):
        raise _fail(scenario, "table.color_rgba", f"needs 4 values in [0, 1], got {scenario.table.color_rgba}")
    a = scenario.arm
    if len(a.base_xyz_m) != 3:
        raise _fail(scenario, "arm.base_xyz_m", f"needs 3 values, got {len(a.base_xyz_m)}")
    if len(a.home_positions_rad) != 7:
        raise _fail(scenario, "arm.home_positions_rad", f"needs 7 values, got {len(a.home_positions_rad)}")
    d = a.driver
    if d.control_mode != IIWA_CONTROL_MODE:
        raise _fail(scenario, "arm.driver.control_mode", f"must be {IIWA_CONTROL_MODE}, got {excerpt(d.control_mode)}")
    if d.desired_kp_gains is not None:
        if len(d.desired_kp_gains) != 7:
            raise _fail(scenario, "arm.driver.desired_kp_gains", f"needs 7 values, got {len(d.desired_kp_gains)}")
        for i, k in enumerate(d.desired_kp_gains):
            _positive(scenario, f"arm.driver.desired_kp_gains[{i}]", float(k))
    _positive(scenario, "arm.driver.ext_joint_filter_tau", d.ext_joint_filter_tau)
    p = scenario.pusher
    for key in ("width_m", "thickness_m"):
        _positive(scenario, f"pusher.{key}", getattr(p, key), allow_none=True)
    for key in ("height_m", "speed_m_per_s", "transit_speed_m_per_s"):
        _positive(scenario, f"pusher.{key}", getattr(p, key))
    _positive(scenario, "pusher.safe_height_m", p.safe_height_m, allow_none=True)
    _positive(scenario, "pusher.push_height_m", p.push_height_m, nonneg=True)
    if p.safe_height_m is not None and p.safe_height_m <= p.push_height_m:
        raise _fail(scenario, "pusher.safe_height_m",
                    f"must be above push_height_m ({p.push_height_m}), got {p.safe_height_m}")
    _positive(scenario, "plant_config.time_step", scenario.plant_config.time_step)
    if scenario.estimator not in ESTIMATORS:
        raise _fail(scenario, "estimator", f"must be one of {', '.join(ESTIMATORS)}, got {excerpt(scenario.estimator)}")
    for name, cam in scenario.cameras.items():
        if not name or any(c in name for c in "./ "):
            raise _fail(scenario, f"cameras.{name}", "camera names must be non-empty without '.', '/' or spaces")
        _positive(scenario, f"cameras.{name}.fps", cam.fps)
    _positive(scenario, "simulator_config.target_realtime_rate", scenario.simulator_config.target_realtime_rate,
              nonneg=True)
    for key, message in closed_loop_errors(scenario.closed_loop):
        raise _fail(scenario, f"closed_loop.{key}", message)
    for key, message in hardware_errors(scenario.hardware):
        raise _fail(scenario, f"hardware.{key}", message)


def camera_configs(scenario: Scenario) -> dict[str, CameraConfig]:
    """The scenario's cameras with each config's ``name`` set to its key (copies)."""
    out = {}
    for name, cam in scenario.cameras.items():
        c = copy.deepcopy(cam)
        c.name = name
        out[name] = c
    return out


__all__ = ["ArmConfig", "BlockPhysics", "ESTIMATORS", "IIWA_CONTROL_MODE", "LoadScenario", "PusherConfig", "Scenario",
           "TableConfig", "camera_configs", "resolve_scenario_path", "scenarios_dir", "validate_scenario"]
