"""Flocking arenas made by a function: MJCF from a few numbers, built with ``mujoco.MjSpec``.

    >>> from mjflock import arenas
    >>> xml = arenas.build(agents=16, rays=9, start_radius=4.0)
    >>> env = mjflock.make(xml)                      # MJCF text, a path or a shipped name

    python -m mjflock.arenas --agents 16 --rays 9 --start-radius 4 --out big.xml

``build()`` with its defaults is the paper's arena, ``assets/flocking.xml``: the same model, number for number
(``tests/mjflock/test_arenas.py``). Every arena it returns passes the arena contract (``mjflock.arena``).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

import mujoco
import numpy as np

_AGENT_RGBA = [0.15, 0.45, 0.85, 1]
_OBSTACLE_RGBA = [0.45, 0.45, 0.48, 1]
_WALL_RGBA = [0.30, 0.30, 0.32, 1]
_FLOOR_RGBA = [0.92, 0.92, 0.90, 1]
_TARGET_RGBA = [0.85, 0.15, 0.15, 1]


@dataclasses.dataclass(frozen=True)
class ArenaSpec:
    """The numbers of a flocking arena; the defaults are the paper's (Qiu et al. 2022, Table I)."""

    agents: int = 3
    rays: int = 7
    """Rangefinders per agent, spread evenly over ``ray_fov`` about the heading."""
    ray_fov: float = 180.0
    """Degrees from the first ray to the last (the paper: 7 rays every 30 degrees)."""
    ray_range: float = 5.0
    agent_radius: float = 0.2
    agent_mass: float = 1.0
    round_obstacles: int = 5
    square_obstacles: int = 5
    obstacle_size_range: tuple[float, float] | None = (3.0, 5.0)
    """Diameters and side lengths, re-drawn every episode; None: the sizes below, kept."""
    obstacle_size: float = 4.0
    """The obstacles' size in the file (and in every episode where ``obstacle_size_range`` is None)."""
    obstacle_area: float | None = 12.0
    """Obstacles are re-drawn every episode within [-area, area]^2; None: where the file places them."""
    map_size: float = 36.0
    walls: bool = True
    start_area: float = 2.0
    start_radius: float = 1.5
    target_margin: float = 2.0
    target_radius: float = 0.2

    def __post_init__(self):
        problems = [msg for bad, msg in (
            (self.agents < 1, "agents must be at least 1"),
            (self.rays < 1, "rays must be at least 1"),
            (not 0 < self.ray_fov <= 360, "ray_fov must lie in (0, 360]"),
            (self.round_obstacles < 0 or self.square_obstacles < 0, "obstacle counts must be at least 0"),
            (self.agent_radius <= 0 or self.map_size <= 0 or self.ray_range <= 0,
             "agent_radius, map_size and ray_range must be positive"),
            (self.obstacle_size_range is not None and not 0 < self.obstacle_size_range[0] <= self.obstacle_size_range[1],
             "obstacle_size_range must be (low, high) with 0 < low <= high"),
        ) if bad]
        if problems:
            raise ValueError("; ".join(problems) + ".")


def _ray_directions(spec: ArenaSpec) -> list[tuple[float, float]]:
    if spec.rays == 1:
        return [(1.0, 0.0)]
    span = math.radians(spec.ray_fov)
    # A full circle would put the last ray on the first: spread over 360 degrees less one step.
    step = span / (spec.rays if spec.ray_fov >= 360 else spec.rays - 1)
    first = -span / 2 if spec.ray_fov < 360 else -math.pi + step / 2
    return [(math.cos(first + k * step), math.sin(first + k * step)) for k in range(spec.rays)]


def _homes(spec: ArenaSpec) -> np.ndarray:
    """Where the agents sit in the file (each episode moves them): a row for a few, a square grid for a flock."""
    gap = 4 * spec.agent_radius
    if spec.agents <= 3:
        return np.array([[(i - (spec.agents - 1) / 2) * gap, 0.0] for i in range(spec.agents)])
    side = math.ceil(math.sqrt(spec.agents))
    return np.array([[(i % side - (side - 1) / 2) * gap, (i // side - (side - 1) / 2) * gap]
                     for i in range(spec.agents)])


def _obstacle_homes(count: int, span: float) -> list[float]:
    if count == 1:
        return [0.0]
    return [-span + 2 * span * i / (count - 1) for i in range(count)]


def build_spec(spec: ArenaSpec = ArenaSpec()) -> mujoco.MjSpec:
    """The arena as an ``mujoco.MjSpec`` (add to it before ``to_xml()``, or compile it)."""
    s = mujoco.MjSpec()
    s.modelname = "flocking" if spec == ArenaSpec() else f"flocking_{spec.agents}_agents"
    s.compiler.degree = True
    s.option.timestep = 1.0
    s.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
    s.option.gravity = [0, 0, 0]
    s.option.disableflags = mujoco.mjtDisableBit.mjDSBL_CONTACT | mujoco.mjtDisableBit.mjDSBL_GRAVITY
    s.add_numeric(name="map_size", data=[spec.map_size])
    if spec.obstacle_area is not None:
        s.add_numeric(name="obstacle_area", data=[spec.obstacle_area])
    if spec.obstacle_size_range is not None:
        s.add_numeric(name="obstacle_size_range", data=list(spec.obstacle_size_range))
    s.add_numeric(name="start_area", data=[spec.start_area])
    s.add_numeric(name="start_radius", data=[spec.start_radius])
    s.add_numeric(name="target_margin", data=[spec.target_margin])
    for name, rgba in (("floor", _FLOOR_RGBA), ("obstacle", _OBSTACLE_RGBA), ("wall", _WALL_RGBA),
                       ("agent", _AGENT_RGBA), ("target", _TARGET_RGBA)):
        s.add_material(name=name, rgba=rgba)

    wb = s.worldbody
    half = spec.map_size / 2
    wb.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[half + 1, half + 1, 0.1], material="floor",
                group=2)
    if spec.walls:
        for name, pos, size in (("wall_east", [half + 0.5, 0, 1], [0.5, half + 1, 1]),
                                ("wall_west", [-half - 0.5, 0, 1], [0.5, half + 1, 1]),
                                ("wall_north", [0, half + 0.5, 1], [half + 1, 0.5, 1]),
                                ("wall_south", [0, -half - 0.5, 1], [half + 1, 0.5, 1])):
            wb.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, pos=pos, size=size, material="wall", group=0)
    wb.add_site(name="target", type=mujoco.mjtGeom.mjGEOM_CYLINDER, pos=[0, half - spec.target_margin, 0.01],
                size=[spec.target_radius, 0.01, 0], material="target")
    r = spec.obstacle_size / 2
    area = spec.obstacle_area if spec.obstacle_area is not None else half - spec.obstacle_size
    span, row = min(10.0, 0.85 * area), min(6.0, 0.5 * area)
    for kind, count, y in (("round", spec.round_obstacles, row), ("square", spec.square_obstacles, -row)):
        for i, x in enumerate(_obstacle_homes(count, span)):
            body = wb.add_body(name=f"obstacle_{kind}{i}", pos=[x, y, 1])
            if kind == "round":
                body.add_geom(name=f"obstacle_{kind}{i}", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[r, 1, 0],
                              material="obstacle", group=0)
            else:
                body.add_geom(name=f"obstacle_{kind}{i}", type=mujoco.mjtGeom.mjGEOM_BOX, size=[r, r, 1],
                              material="obstacle", group=0)

    for i, (x, y) in enumerate(_homes(spec)):
        body = wb.add_body(name=f"agent{i}", pos=[x, y, spec.agent_radius])
        for axis, vec in (("x", [1, 0, 0]), ("y", [0, 1, 0])):
            body.add_joint(name=f"agent{i}_{axis}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=vec, damping=0,
                           limited=mujoco.mjtLimited.mjLIMITED_FALSE)
        body.add_geom(name=f"agent{i}", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[spec.agent_radius, 0, 0],
                      mass=spec.agent_mass, material="agent", group=1)
        for k in range(spec.rays):  # each ray's direction is written by build(): see there
            body.add_site(name=f"agent{i}_rf{k}", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.02, 0, 0],
                          rgba=[1, 1, 0, 0.5], group=3)
    for i in range(spec.agents):
        for axis in ("x", "y"):
            s.add_actuator(name=f"agent{i}_{axis}", target=f"agent{i}_{axis}", trntype=mujoco.mjtTrn.mjTRN_JOINT,
                           gear=[1, 0, 0, 0, 0, 0], ctrlrange=[-1, 1], ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE)
    for i in range(spec.agents):
        for k in range(spec.rays):
            s.add_sensor(name=f"agent{i}_rf{k}", type=mujoco.mjtSensor.mjSENS_RANGEFINDER,
                         objtype=mujoco.mjtObj.mjOBJ_SITE, objname=f"agent{i}_rf{k}", cutoff=spec.ray_range,
                         intprm=[1, 0, 0])
    return s


def build(spec: ArenaSpec | None = None, **numbers) -> str:
    """MJCF text of a flocking arena: ``build(agents=16, rays=9)``, or ``build(ArenaSpec(...))``."""
    if spec is None:
        spec = ArenaSpec(**numbers)
    elif numbers:
        spec = dataclasses.replace(spec, **numbers)
    xml = build_spec(spec).to_xml()
    # Each ray's direction as MJCF's zaxis, written here: MjSpec.to_xml writes orientations as quaternions to 6
    # digits, which tilt a horizontal ray by 1e-6 out of the plane.
    for k, (cx, cy) in enumerate(_ray_directions(spec)):
        for i in range(spec.agents):
            xml = xml.replace(f'<site name="agent{i}_rf{k}"', f'<site name="agent{i}_rf{k}" zaxis="{cx!r} {cy!r} 0"', 1)
    return xml


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mjflock.arenas", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    default = ArenaSpec()
    for f in dataclasses.fields(ArenaSpec):
        flag = "--" + f.name.replace("_", "-")
        value = getattr(default, f.name)
        if isinstance(value, bool):
            ap.add_argument(flag, action=argparse.BooleanOptionalAction, default=value)
        elif f.name == "obstacle_size_range":
            ap.add_argument(flag, type=float, nargs=2, default=value, metavar=("LOW", "HIGH"),
                            help="re-drawn sizes (give --fixed-sizes to keep --obstacle-size)")
        elif f.name == "obstacle_area":
            ap.add_argument(flag, type=float, default=value, help="half-width of the obstacles' draw")
        else:
            ap.add_argument(flag, type=type(value), default=value)
    ap.add_argument("--fixed-sizes", action="store_true", help="obstacles keep --obstacle-size in every episode")
    ap.add_argument("--fixed-obstacles", action="store_true", help="obstacles stay where the file places them")
    ap.add_argument("--out", type=Path, help="where to write the MJCF (default: print it)")
    args = vars(ap.parse_args(argv))
    out, fixed_sizes, fixed_obstacles = args.pop("out"), args.pop("fixed_sizes"), args.pop("fixed_obstacles")
    if fixed_sizes:
        args["obstacle_size_range"] = None
    elif args["obstacle_size_range"] is not None:
        args["obstacle_size_range"] = tuple(args["obstacle_size_range"])
    if fixed_obstacles:
        args["obstacle_area"] = None
    try:
        xml = build(**args)
        from mjflock.arena import load_arena  # noqa: PLC0415 (the contract, checked before anything is written)

        load_arena(xml)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if out is None:
        sys.stdout.write(xml)
    else:
        if out.exists():
            print(f"error: {out} exists; give another --out or remove it first.", file=sys.stderr)
            return 2
        out.write_text(xml)
        print(f"wrote {out}: {args['agents']} agents, {args['rays']} rays per agent")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
