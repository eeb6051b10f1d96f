"""The scenario and its problem resolved once into the numbers the station is built from.

"The problem's value unless the scenario sets it" is answered here and only here:
:func:`ResolveStationSpec` loads the problem (once), draws the task with the scenario's seed,
and turns every optional scenario field into a number in SI units (metres per problem unit,
block sizes and friction, fence size, table bounds). Model builders (:mod:`.arm_model`,
:mod:`.block_models`) take plain numbers or a BlockSpec; the station, the push controller and
the diagram builder take a :class:`StationSpec`, so none of them reads an optional scenario
field or loads the problem again. Example::

    spec = ResolveStationSpec(LoadScenario(filename="smoke"))
    station = MakeRearrangementStation(spec.scenario, spec=spec)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.colors import hex_to_rgb
from ..core.errors import InputError
from ..core.problem import Problem, Task
from ..core.problem_file import load_problem
from .arm_model import DEFAULT_FENCE_FRICTION, DEFAULT_TOOL_LENGTH_M
from .block_models import BlockSpec
from .scenario import Scenario

FALLBACK_BLOCK_RGB = (0.6, 0.6, 0.6)
"""Colour of a block whose problem colour is not ``#rrggbb``."""
DEFAULT_SAFE_CLEARANCE_M = 0.0096
"""Clearance (m) of the fence's bottom edge above the tallest block at the default safe
height (``pusher.safe_height_m: null``): 0.035 m for one-inch blocks."""
SAFE_HEIGHT_MARGIN_M = 0.008
"""The least clearance (m) of the fence's bottom edge above the tallest block at the
pusher's safe height (transits may dip ``transit_dip_m``, 5 mm, below it)."""


@dataclass(frozen=True)
class StationSpec:
    """Everything the station is built from, resolved (SI: metres, radians, kilograms).

    - ``scenario``: the source Scenario (plant, camera, visualization and LCM configs are used
      as they are); ``problem`` and ``task`` (initial state and goals in problem units).
    - ``meters_per_unit``: metres per problem length unit.
    - ``blocks``: one BlockSpec per problem block, in id order; ``initial_block_poses_m``:
      (n, 3) x_m, y_m, yaw_rad of the task's initial state in the world.
    - ``table_size_m`` (x, y, thickness) and ``table_xy_bounds_m`` (xmin, xmax, ymin, ymax) of
      the table top, centred at the world origin.
    - fence: ``fence_width_m`` (across the push), ``fence_thickness_m`` (along it),
      ``fence_height_m``, ``fence_friction``, ``tool_length_m``.
    - arm: ``arm_base_xyz_m``, ``arm_base_yaw_rad``, ``home_positions_rad`` (7).
    - ``initial_block_transforms_m``: None (every block rests flat on the table at its
      ``initial_block_poses_m``), or (n, 7) rows x, y, z (m) and quaternion w, x, y, z of each
      block's full initial pose in the world: a run resumed from its log
      (:mod:`rearrange_drake.robot.resume`) starts the blocks where they were, tipped or not.
    """

    scenario: Scenario
    problem: Problem
    task: Task
    meters_per_unit: float
    blocks: tuple[BlockSpec, ...]
    initial_block_poses_m: np.ndarray
    table_size_m: tuple[float, float, float]
    table_xy_bounds_m: tuple[float, float, float, float]
    fence_width_m: float
    fence_thickness_m: float
    fence_height_m: float
    fence_friction: float
    tool_length_m: float
    arm_base_xyz_m: tuple[float, float, float]
    arm_base_yaw_rad: float
    home_positions_rad: tuple[float, ...]
    safe_height_m: float = 0.035
    initial_block_transforms_m: np.ndarray | None = None

    @property
    def source(self) -> str:
        """Where the scenario came from (for error messages)."""
        return self.scenario.source or "<scenario>"

    @property
    def block_ids(self) -> list[int]:
        """The problem's block ids, in the order of ``blocks`` (and of ``block_poses``)."""
        return [b.block_id for b in self.blocks]

    @property
    def arm_kwargs(self) -> dict:
        """Keyword arguments of :func:`rearrange_drake.robot.arm_model.AddArm` for this arm:
        base pose, home posture and fence/tool dimensions (SI)."""
        return dict(base_xyz_m=self.arm_base_xyz_m, base_yaw_rad=self.arm_base_yaw_rad,
                    home_positions_rad=self.home_positions_rad, fence_width_m=self.fence_width_m,
                    fence_thickness_m=self.fence_thickness_m, fence_height_m=self.fence_height_m,
                    tool_length_m=self.tool_length_m, fence_friction=self.fence_friction)

    def to_world(self, state: np.ndarray) -> np.ndarray:
        """(n, 3) problem-unit poses -> x_m, y_m, yaw_rad."""
        s = np.asarray(state, dtype=np.float64)
        return np.column_stack([s[:, 0] * self.meters_per_unit, s[:, 1] * self.meters_per_unit, s[:, 2]])

    def to_problem(self, poses_m: np.ndarray) -> np.ndarray:
        """(n, 3) x_m, y_m, yaw_rad -> problem-unit poses."""
        p = np.asarray(poses_m, dtype=np.float64)
        return np.column_stack([p[:, 0] / self.meters_per_unit, p[:, 1] / self.meters_per_unit, p[:, 2]])


def _fail(scenario: Scenario, key: str, message: str) -> InputError:
    return InputError(scenario.source or "<scenario>", key, message)


def ResolveStationSpec(scenario: Scenario, *, problem: Problem | None = None, task: Task | None = None) -> StationSpec:
    """Resolve ``scenario`` into a StationSpec.

    ``problem``: the scenario's Problem if already loaded (default ``load_problem(scenario.problem)``);
    ``task``: the Task whose initial state places the blocks (default
    ``problem.make_task(scenario.seed)``; its problem is used when ``problem`` is not given).
    Raises InputError naming the scenario field at fault, ValueError when the task's block count
    differs from the problem's.
    """
    if task is not None and problem is None:
        problem = task.problem
    if problem is None:
        problem = load_problem(scenario.problem)
    if task is None:
        task = problem.make_task(scenario.seed)
    mpu = float(scenario.meters_per_unit if scenario.meters_per_unit is not None else problem.units.meters_per_unit)

    bp = scenario.block
    blocks = []
    for b in problem.blocks:
        sx, sy = (bp.size_m, bp.size_m) if bp.size_m is not None else (b.size[0] * mpu, b.size[1] * mpu)
        sz = bp.height_m if bp.height_m is not None else min(sx, sy)
        mu_s = bp.static_friction if bp.static_friction is not None else problem.surrogate.block_friction
        mu_d = bp.dynamic_friction if bp.dynamic_friction is not None else mu_s
        if mu_d > mu_s:
            raise _fail(scenario, "block.dynamic_friction", f"must be <= static friction ({mu_s}), got {mu_d}")
        try:
            color = hex_to_rgb(b.color)
        except ValueError:
            color = FALLBACK_BLOCK_RGB
        blocks.append(BlockSpec(block_id=b.id, size_m=(float(sx), float(sy), float(sz)), color_rgb=color,
                                mass_kg=bp.mass_kg, static_friction=float(mu_s), dynamic_friction=float(mu_d),
                                hydroelastic_modulus_pa=bp.hydroelastic_modulus_pa,
                                hunt_crossley_dissipation_s_per_m=bp.hunt_crossley_dissipation_s_per_m,
                                relaxation_time_s=bp.relaxation_time_s, collision_shape=bp.collision_shape,
                                collision_height_trim_m=bp.collision_height_trim_m))

    state = np.asarray(task.initial_state, dtype=np.float64)
    if state.shape != (len(blocks), 3):
        raise ValueError(f"task has {state.shape[0]} blocks, the scenario's problem {len(blocks)}")
    poses = np.column_stack([state[:, 0] * mpu, state[:, 1] * mpu, state[:, 2]])

    tx, ty, tz = (float(v) for v in scenario.table.size_m)
    p = scenario.pusher
    tallest = max((b.size_m[2] for b in blocks), default=0.0)
    safe = tallest + DEFAULT_SAFE_CLEARANCE_M if p.safe_height_m is None else float(p.safe_height_m)
    if safe < tallest + SAFE_HEIGHT_MARGIN_M:
        raise _fail(scenario, "pusher.safe_height_m",
                    f"must clear the tallest block ({tallest:.4f} m) by at least {SAFE_HEIGHT_MARGIN_M * 1e3:.0f} mm "
                    f"(>= {tallest + SAFE_HEIGHT_MARGIN_M:.4f} m), got {p.safe_height_m}")
    width = float(p.width_m) if p.width_m is not None else float(problem.pusher.length) * mpu
    thickness = float(p.thickness_m) if p.thickness_m is not None else float(problem.pusher.thickness) * mpu
    a = scenario.arm
    return StationSpec(
        scenario=scenario, problem=problem, task=task, meters_per_unit=mpu, blocks=tuple(blocks),
        initial_block_poses_m=poses, table_size_m=(tx, ty, tz), table_xy_bounds_m=(-tx / 2, tx / 2, -ty / 2, ty / 2),
        fence_width_m=width, fence_thickness_m=thickness, fence_height_m=float(p.height_m),
        fence_friction=DEFAULT_FENCE_FRICTION, tool_length_m=DEFAULT_TOOL_LENGTH_M,
        arm_base_xyz_m=tuple(float(v) for v in a.base_xyz_m), arm_base_yaw_rad=float(a.base_yaw_rad),
        home_positions_rad=tuple(float(v) for v in a.home_positions_rad), safe_height_m=safe)


__all__ = ["FALLBACK_BLOCK_RGB", "ResolveStationSpec", "SAFE_HEIGHT_MARGIN_M", "StationSpec"]
