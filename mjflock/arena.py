"""Read an MJCF flocking arena and check it against the arena contract.

The contract (documented in ``assets/README.md``) in short:

* agents are bodies ``agent0 .. agent{n-1}``, each moved by two slide joints ``agent{i}_x`` (axis
  +x) and ``agent{i}_y`` (axis +y), each joint driven by one ``motor``; its geom is a sphere;
* each agent carries rangefinder sites ``agent{i}_rf{k}`` with a ``<rangefinder>`` sensor and a
  ``cutoff`` (the maximum range); the site's z-axis, in the agent's frame, gives the ray's direction
  relative to the agent's heading (+x is straight ahead). Every agent has the same rays;
* obstacles are geoms (one per body, in geom group 0) in bodies whose name starts with ``obstacle``; they are re-drawn every
  episode when the arena says how (``<custom>`` numerics below). Every other geom that is not part
  of an agent is static scenery (walls) that agents must not touch. Round obstacles are spheres or
  vertical capsules, square ones boxes turned only about z. Horizontal planes (the floor) are ignored;
* the target is a site named ``target``;
* ``<custom><numeric>`` entries: ``map_size`` (side of the square map, required),
  ``obstacle_area`` (half side of the square where obstacle centres are drawn),
  ``obstacle_size_range`` (diameter / side drawn uniformly), ``start_area`` (half side of the square
  where the flock centre starts), ``start_radius`` (agents start within this distance of the flock
  centre), ``target_margin`` (the target is drawn this far inside a map edge).

``load_arena`` raises :class:`ArenaError` with one sentence naming the problem and its fix.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import os
import re
from pathlib import Path

import mujoco
import numpy as np


def _shipped_arenas() -> Path:
    """The folder of the shipped arenas: the package's own ``assets`` folder inside an installed wheel (package
    data, read through ``importlib.resources``), else the repository's ``assets/`` beside the package (a checkout,
    an editable install)."""
    from importlib import resources

    try:
        packaged = resources.files("mjflock") / "assets"
        if packaged.is_dir() and any(p.name.endswith(".xml") for p in packaged.iterdir()):
            return Path(str(packaged))
    except (ModuleNotFoundError, NotADirectoryError):
        pass
    return Path(__file__).resolve().parent.parent / "assets"


ASSETS = _shipped_arenas()
"""The folder of the shipped arenas (``flocking.xml``, the gallery) and their guide, ``README.md``."""

_ROUND = (mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_CAPSULE)
_BOX = mujoco.mjtGeom.mjGEOM_BOX
_PLANE = mujoco.mjtGeom.mjGEOM_PLANE
NUMERICS = ("map_size", "obstacle_area", "obstacle_size_range", "start_area", "start_radius", "target_margin")
"""The ``<custom><numeric>`` names an arena may give (assets/README.md); any other is refused as a likely typo."""


class ArenaError(ValueError):
    """An MJCF file that breaks the arena contract."""


@dataclasses.dataclass(frozen=True)
class Arena:
    """Everything the environment needs from an MJCF arena, as plain numpy arrays.

    Geometry is planar: every shape is described by its cross-section at the rays' height.
    Round shapes are circles (centre, radius), square shapes boxes (centre, half sizes, yaw).
    """

    path: str
    """Where the MJCF came from (a file path, or ``<string>``)."""
    xml: str
    """The MJCF text, kept so that MuJoCo C and MJX models can be rebuilt from it."""
    sha256: str
    """Hash of the MJCF text: datasets and checkpoints record it to catch a different arena."""
    model: mujoco.MjModel = dataclasses.field(repr=False)
    """The compiled MuJoCo C model."""
    num_agents: int
    num_rays: int
    agent_body: np.ndarray
    """(n,) body ids of the agents."""
    agent_radius: np.ndarray
    """(n,) radius of each agent's sphere."""
    agent_height: float
    """z of the agents' centres (rays are cast at this height)."""
    agent_home: np.ndarray
    """(n, 2) the agents' body positions in the MJCF (slide joints move them from there)."""
    qpos_adr: np.ndarray
    """(n, 2) qpos address of each agent's x and y joint."""
    dof_adr: np.ndarray
    """(n, 2) dof address of each agent's x and y joint."""
    ctrl_adr: np.ndarray
    """(n, 2) actuator index driving each agent's x and y joint."""
    gear: np.ndarray
    """(n, 2) gear of those actuators."""
    ctrl_limit: np.ndarray
    """(n, 2) largest |ctrl| each actuator accepts (inf where not limited)."""
    agent_mass: np.ndarray
    """(n,) inertia each slide joint sees (body mass plus armature)."""
    ray_angle: np.ndarray
    """(K,) direction of each ray relative to the heading, radians."""
    ray_offset: np.ndarray
    """(K, 2) ray origin relative to the agent centre, in the agent's heading frame."""
    ray_range: float
    """Maximum range: readings are clipped to it, and a ray that hits nothing reads it."""
    sensor_adr: np.ndarray
    """(n, K) sensordata address of each rangefinder in the MuJoCo C model."""
    timestep: float
    map_size: float
    # Randomised obstacles (re-drawn per episode) in the MJCF's own placement.
    round_geom: np.ndarray
    """(m_round,) geom ids of the round obstacles."""
    round_pos: np.ndarray
    round_radius: np.ndarray
    square_geom: np.ndarray
    """(m_square,) geom ids of the square obstacles."""
    square_pos: np.ndarray
    square_half: np.ndarray
    square_yaw: np.ndarray
    # Static scenery (walls), never moved.
    static_round_pos: np.ndarray
    static_round_radius: np.ndarray
    static_square_pos: np.ndarray
    static_square_half: np.ndarray
    static_square_yaw: np.ndarray
    static_geom: np.ndarray
    """Geom ids of the static scenery, round ones first."""
    target_site: int
    target_pos: np.ndarray
    obstacle_area: float | None
    obstacle_size_range: tuple[float, float] | None
    start_area: float
    start_radius: float
    target_margin: float

    @property
    def num_obstacles(self) -> int:
        return len(self.round_geom) + len(self.square_geom)

    @property
    def obs_size(self) -> int:
        """Per-agent observation length: target (2), other agents (2(n-1)), rays (K), velocity (2)."""
        return 2 + 2 * (self.num_agents - 1) + self.num_rays + 2

    @property
    def name(self) -> str:
        return Path(self.path).stem if self.path != "<string>" else "<string>"


def _name(m: mujoco.MjModel, obj: mujoco.mjtObj, i: int) -> str:
    return mujoco.mj_id2name(m, obj, i) or ""


def _numeric(m: mujoco.MjModel, name: str, size: int, default=None, src: str = ""):
    i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_NUMERIC, name)
    if i < 0:
        if default is None:
            raise ArenaError(
                f"arena {src} has no <numeric name=\"{name}\">: add it inside <custom> "
                f"({size} number{'s' if size > 1 else ''}, see assets/README.md)."
            )
        return default
    adr, n = m.numeric_adr[i], m.numeric_size[i]
    if n != size:
        raise ArenaError(
            f"arena {src}: <numeric name=\"{name}\"> has {n} numbers, expected {size}."
        )
    vals = np.asarray(m.numeric_data[adr:adr + n], dtype=np.float64)
    return float(vals[0]) if size == 1 else tuple(float(v) for v in vals)


def _yaw_of(quat: np.ndarray, what: str, src: str) -> float:
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, quat)
    mat = mat.reshape(3, 3)
    if abs(mat[2, 2] - 1.0) > 1e-6:
        raise ArenaError(
            f"arena {src}: {what} is tilted; obstacles may only be turned about the vertical axis."
        )
    return float(np.arctan2(mat[1, 0], mat[0, 0]))


def _cross_section(m: mujoco.MjModel, g: int, z: float, src: str):
    """Radius (round) or half sizes (box) of geom g's horizontal cross-section at height z."""
    name = _name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f"#{g}"
    gtype = m.geom_type[g]
    size = m.geom_size[g]
    dz = z - geom_world_pos(m, g)[2]
    if gtype == mujoco.mjtGeom.mjGEOM_SPHERE:
        r2 = size[0] ** 2 - dz**2
        return "round", float(np.sqrt(max(r2, 0.0)))
    if gtype == mujoco.mjtGeom.mjGEOM_CAPSULE:
        _yaw_of(geom_world_quat(m, g), f"capsule '{name}' (round obstacles stand upright)", src)
        over = max(abs(dz) - size[1], 0.0)
        return "round", float(np.sqrt(max(size[0] ** 2 - over**2, 0.0)))
    if gtype == _BOX:
        _yaw_of(geom_world_quat(m, g), f"box '{name}'", src)
        visible = abs(dz) <= size[2]
        return "square", (np.array(size[:2]) if visible else np.zeros(2))
    if gtype == mujoco.mjtGeom.mjGEOM_CYLINDER:
        raise ArenaError(
            f"arena {src}: geom '{name}' is a cylinder, which MJX's ray casting cannot see (rays pass "
            "through it); make a round obstacle a vertical capsule or a sphere instead."
        )
    kind = mujoco.mjtGeom(gtype).name.removeprefix("mjGEOM_").lower()
    raise ArenaError(
        f"arena {src}: geom '{name}' has type {kind}, which mjflock's rangefinders do not support; "
        "use a sphere or vertical capsule (round) or a box (square)."
    )


def geom_world_pos(m: mujoco.MjModel, g: int) -> np.ndarray:
    """World position of geom g in the MJCF's own placement (no joint displacement)."""
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    return d.geom_xpos[g].copy()


def geom_world_quat(m: mujoco.MjModel, g: int) -> np.ndarray:
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, d.geom_xmat[g])
    return q


def _compile(xml: str, src: str, assets_dir: str | None) -> mujoco.MjModel:
    try:
        if assets_dir is not None:
            cwd = os.getcwd()
            os.chdir(assets_dir)
            try:
                return mujoco.MjModel.from_xml_string(xml)
            finally:
                os.chdir(cwd)
        return mujoco.MjModel.from_xml_string(xml)
    except ValueError as e:
        msg = " ".join(str(e).split())
        raise ArenaError(f"arena {src} is not valid MJCF ({msg}); fix the XML and load it again.") from None


def load_arena(source: str | os.PathLike) -> Arena:
    """Load an arena: a name from ``assets/`` (``"flocking"``), a path to an MJCF file, or MJCF text."""
    src, xml, folder = _read_source(source)
    m = _compile(xml, src, folder)
    return _check(m, xml, src)


def _read_source(source) -> tuple[str, str, str | None]:
    text = str(source)
    if text.lstrip().startswith("<"):
        return "<string>", text, None
    path = Path(text)
    if not path.suffix and not path.exists():
        path = ASSETS / f"{text}.xml"
    if not path.exists():
        known = sorted(p.stem for p in ASSETS.glob("*.xml"))
        raise ArenaError(
            f"no arena file '{source}': give a path to an MJCF file or one of {', '.join(known)}."
        )
    return str(path), path.read_text(), str(path.resolve().parent)


def _agent_bodies(m: mujoco.MjModel, src: str) -> list[int]:
    """The agent bodies agent0, agent1, ..., numbered without gaps."""
    body = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n)  # noqa: E731
    agents = []
    while body(f"agent{len(agents)}") >= 0:
        agents.append(body(f"agent{len(agents)}"))
    if not agents:
        raise ArenaError(f"arena {src} has no agents: add bodies named agent0, agent1, ... (see assets/README.md).")
    n = len(agents)
    stray = [name for name in (_name(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(m.nbody))
             if re.fullmatch(r"agent\d+", name) and int(name[5:]) >= n]
    if stray:
        raise ArenaError(f"arena {src}: body '{stray[0]}' comes after agent0..agent{n - 1} with a gap; number the "
                         f"agents agent0, agent1, ... without gaps.")
    return agents


def _check_options(m: mujoco.MjModel, src: str) -> None:
    """The <numeric> names, the integrator and gravity."""
    unknown = sorted(set(_name(m, mujoco.mjtObj.mjOBJ_NUMERIC, i) for i in range(m.nnumeric)) - set(NUMERICS))
    if unknown:
        close = difflib.get_close_matches(unknown[0], NUMERICS, n=1)
        hint = f"did you mean '{close[0]}'? " if close else ""
        raise ArenaError(f"arena {src}: <numeric name=\"{unknown[0]}\"> is not one mjflock reads; {hint}the names "
                         f"are {', '.join(NUMERICS)} (assets/README.md).")
    if m.opt.integrator != mujoco.mjtIntegrator.mjINT_EULER:
        raise ArenaError(f"arena {src}: set <option integrator=\"Euler\"/>: the env's motor forces reach the capped "
                         "velocity in one step only under MuJoCo's semi-implicit Euler (assets/README.md).")
    if m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_GRAVITY == 0 and np.any(m.opt.gravity[:2] != 0):
        raise ArenaError(f"arena {src} has horizontal gravity; set <option gravity=\"0 0 0\"/> or disable gravity.")
    if m.nmat == 0:  # MJX's rangefinder reads a geom's material colour, and indexes an empty table without one
        raise ArenaError(f"arena {src} has no <material>, which MJX's rangefinders need; add one to <asset>, e.g. "
                         '<asset><material name="grey" rgba="0.5 0.5 0.5 1"/></asset> (it need not be used).')


def _agent_joints(m: mujoco.MjModel, d: mujoco.MjData, agents: list[int], src: str) -> dict:
    """Each agent's two slide joints and their motors, its mass and radius: the fields :class:`Arena` holds."""
    n = len(agents)
    qpos_adr = np.zeros((n, 2), np.int32)
    dof_adr = np.zeros((n, 2), np.int32)
    ctrl_adr = np.zeros((n, 2), np.int32)
    gear = np.zeros((n, 2))
    ctrl_limit = np.zeros((n, 2))
    mass = np.zeros(n)
    radius = np.zeros(n)
    for i, b in enumerate(agents):
        for a, (axis_name, axis) in enumerate((("x", (1, 0, 0)), ("y", (0, 1, 0)))):
            jname = f"agent{i}_{axis_name}"
            j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, jname)
            if j < 0 or m.jnt_bodyid[j] != b or m.jnt_type[j] != mujoco.mjtJoint.mjJNT_SLIDE:
                raise ArenaError(
                    f"arena {src}: agent{i} has no slide joint '{jname}'; give each agent body two slide "
                    f"joints agent{i}_x (axis 1 0 0) and agent{i}_y (axis 0 1 0)."
                )
            if not np.allclose(d.xaxis[j], axis):  # in the world: a turned body turns its joints' axes
                raise ArenaError(f"arena {src}: joint '{jname}' must slide along the world's {axis_name} axis: give it "
                                 f"axis=\"{' '.join(map(str, axis))}\" and leave body agent{i} unturned (no euler, quat "
                                 "or axisangle).")
            dof = m.jnt_dofadr[j]
            if m.dof_damping[dof] != 0 or m.jnt_stiffness[j] != 0 or m.dof_frictionloss[dof] != 0:
                raise ArenaError(
                    f"arena {src}: joint '{jname}' has damping, stiffness or friction loss; remove them "
                    "(the speed and acceleration caps are the agents' only dynamics)."
                )
            acts = [u for u in range(m.nu) if m.actuator_trntype[u] == mujoco.mjtTrn.mjTRN_JOINT
                    and m.actuator_trnid[u, 0] == j]
            if len(acts) != 1:
                fix = f"add <motor joint=\"{jname}\"/> to <actuator>" if not acts else "remove all but one"
                raise ArenaError(f"arena {src}: joint '{jname}' needs exactly one motor (found {len(acts)}); {fix}.")
            u = acts[0]
            if m.actuator_biastype[u] != 0 or m.actuator_gaintype[u] != 0 or m.actuator_dyntype[u] != 0:
                raise ArenaError(f"arena {src}: actuator on '{jname}' must be a plain <motor>.")
            qpos_adr[i, a], dof_adr[i, a], ctrl_adr[i, a] = m.jnt_qposadr[j], dof, u
            gear[i, a] = m.actuator_gear[u, 0]
            lim = np.abs(m.actuator_ctrlrange[u]).min() if m.actuator_ctrllimited[u] else np.inf
            ctrl_limit[i, a] = lim
        if m.body_jntnum[b] != 2:
            raise ArenaError(f"arena {src}: agent{i} has {m.body_jntnum[b]} joints; give it only the slide joints "
                             f"agent{i}_x and agent{i}_y.")
        mass[i] = m.body_subtreemass[b] + m.dof_armature[dof_adr[i, 0]]
        geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == b]
        if len(geoms) != 1 or m.geom_type[geoms[0]] != mujoco.mjtGeom.mjGEOM_SPHERE:
            raise ArenaError(f"arena {src}: agent{i} must have exactly one geom, a sphere.")
        radius[i] = m.geom_size[geoms[0], 0]
    if np.any(m.body_parentid[agents] != 0):
        raise ArenaError(f"arena {src}: agent bodies must be children of <worldbody>.")
    if np.ptp(d.xpos[agents][:, 2]) > 1e-9:
        raise ArenaError(f"arena {src}: all agents must be at the same height (body pos z).")
    return dict(qpos_adr=qpos_adr, dof_adr=dof_adr, ctrl_adr=ctrl_adr, gear=gear, ctrl_limit=ctrl_limit,
                agent_mass=mass, agent_radius=radius)


def _rangefinders(m: mujoco.MjModel, d: mujoco.MjData, agents: list[int], src: str) -> dict:
    """Every agent's rays: the same angles, offsets and cutoff for all, sites agent{i}_rf0, agent{i}_rf1, ..."""
    n = len(agents)
    rf = mujoco.mjtSensor.mjSENS_RANGEFINDER
    site_id = lambda name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name)  # noqa: E731
    for site in sorted({int(m.sensor_objid[j]) for j in range(m.nsensor) if m.sensor_type[j] == rf}):
        name = _name(m, mujoco.mjtObj.mjOBJ_SITE, site)
        ik = re.fullmatch(r"agent(\d+)_rf(\d+)", name)
        if not ik or int(ik[1]) >= n or (int(ik[2]) > 0 and site_id(f"agent{ik[1]}_rf{int(ik[2]) - 1}") < 0):
            raise ArenaError(f"arena {src}: the rangefinder on site '{name or site}' would be ignored: an agent's rays "
                             "are its sites agent{i}_rf0, agent{i}_rf1, ... numbered without gaps; rename the site.")
    ray_angle, ray_offset, sensor_adr, cutoffs = None, None, np.zeros((n, 0), np.int32), []
    for i, b in enumerate(agents):
        ks = []
        k = 0
        while (s := site_id(f"agent{i}_rf{k}")) >= 0:
            ks.append(s)
            k += 1
        if not ks:
            raise ArenaError(
                f"arena {src}: agent{i} has no rangefinders; add sites agent{i}_rf0, agent{i}_rf1, ... on the "
                "agent body, each with a <rangefinder site=...> sensor."
            )
        angles, offsets, adrs = [], [], []
        for k, s in enumerate(ks):
            if m.site_bodyid[s] != b:
                raise ArenaError(f"arena {src}: site 'agent{i}_rf{k}' must be on body agent{i}.")
            sens = [j for j in range(m.nsensor) if m.sensor_type[j] == rf and m.sensor_objid[j] == s]
            if len(sens) != 1:
                raise ArenaError(
                    f"arena {src}: site 'agent{i}_rf{k}' has no rangefinder; add "
                    f"<rangefinder site=\"agent{i}_rf{k}\" cutoff=\"...\"/> to <sensor>."
                )
            if m.sensor_cutoff[sens[0]] <= 0:
                raise ArenaError(
                    f"arena {src}: rangefinder on 'agent{i}_rf{k}' has no cutoff; set cutoff to its maximum range."
                )
            cutoffs.append(m.sensor_cutoff[sens[0]])
            zaxis = d.site_xmat[s].reshape(3, 3)[:, 2]
            if abs(zaxis[2]) > 1e-6:
                raise ArenaError(f"arena {src}: rangefinder site 'agent{i}_rf{k}' must point horizontally (zaxis z = 0).")
            angles.append(np.arctan2(zaxis[1], zaxis[0]))
            offsets.append(d.site_xpos[s][:2] - d.xpos[b][:2])
            if abs(d.site_xpos[s][2] - d.xpos[b][2]) > 1e-9:
                raise ArenaError(f"arena {src}: rangefinder site 'agent{i}_rf{k}' must be at the agent's height.")
            adrs.append(m.sensor_adr[sens[0]])
        angles, offsets = np.array(angles), np.array(offsets)
        if ray_angle is None:
            ray_angle, ray_offset = angles, offsets
            sensor_adr = np.zeros((n, len(ks)), np.int32)
        elif len(angles) != len(ray_angle) or not np.allclose(angles, ray_angle) or not np.allclose(offsets, ray_offset):
            raise ArenaError(f"arena {src}: agent{i}'s rangefinders differ from agent0's; give every agent the same rays.")
        sensor_adr[i] = adrs
    if np.ptp(cutoffs) > 1e-9:
        raise ArenaError(f"arena {src}: all rangefinders must have the same cutoff.")
    return dict(num_rays=len(ray_angle), ray_angle=ray_angle, ray_offset=ray_offset, ray_range=float(cutoffs[0]),
                sensor_adr=sensor_adr)


def _shapes(m: mujoco.MjModel, d: mujoco.MjData, agents: list[int], z: float, src: str) -> dict:
    """The obstacles (bodies named obstacle*, re-drawn per episode) and the static scenery (walls) in the agents'
    plane, each round or square: the fields :class:`Arena` holds."""
    rounds, squares, static_r, static_s = [], [], [], []
    obstacle_bodies: dict[int, str] = {}  # body id -> its geom in the plane
    for g in range(m.ngeom):
        b = m.geom_bodyid[g]
        if b in agents:
            continue
        gname = _name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f"#{g}"
        if m.geom_type[g] == _PLANE:
            normal = d.geom_xmat[g].reshape(3, 3)[:, 2]
            if abs(normal[2] - 1) > 1e-6:
                raise ArenaError(f"arena {src}: plane '{gname}' is not horizontal; build walls from boxes.")
            continue
        if m.body_parentid[b] != 0 and b != 0:
            bname = _name(m, mujoco.mjtObj.mjOBJ_BODY, b)
            raise ArenaError(f"arena {src}: body '{bname}' is nested; obstacles must be children of <worldbody>.")
        if m.body_jntnum[b] > 0:
            bname = _name(m, mujoco.mjtObj.mjOBJ_BODY, b)
            raise ArenaError(f"arena {src}: obstacle body '{bname}' has joints; obstacles do not move by physics.")
        kind, size = _cross_section(m, g, z, src)
        is_obstacle = b != 0 and _name(m, mujoco.mjtObj.mjOBJ_BODY, b).startswith("obstacle")
        if np.all(np.asarray(size) <= 0):  # above or below the agents' plane: rays cannot see it
            if not is_obstacle:
                continue  # scenery out of the plane (a ceiling, say) takes no part in the task
            raise ArenaError(f"arena {src}: obstacle geom '{gname}' does not reach the agents' height (z = {z:g}), so "
                             "rays cannot see it and agents cannot touch it; move it to that height or remove it.")
        if m.geom_group[g] != 0:  # the env's rays would see it, MuJoCo's (mjflock.reference, viewers) would not
            raise ArenaError(f"arena {src}: geom '{gname}' stands in the agents' plane but is in geom group "
                             f"{m.geom_group[g]}; put obstacles and walls in group 0 (agents are group 1), or move "
                             "it out of the plane if it is decoration.")
        if is_obstacle and b in obstacle_bodies:
            bname = _name(m, mujoco.mjtObj.mjOBJ_BODY, b)
            raise ArenaError(f"arena {src}: obstacle body '{bname}' has more than one geom in the agents' plane "
                             f"('{obstacle_bodies[b]}' and '{gname}'), and each would be drawn as an obstacle of its "
                             "own; give every obstacle its own body.")
        if is_obstacle:
            obstacle_bodies[b] = gname
        pos = d.geom_xpos[g][:2].copy()
        yaw = _yaw_of(geom_world_quat(m, g), "geom", src) if kind == "square" else 0.0
        entry = (g, pos, size, yaw)
        if kind == "round":
            (rounds if is_obstacle else static_r).append(entry)
        else:
            (squares if is_obstacle else static_s).append(entry)

    def pack(entries, square):
        ids = np.array([e[0] for e in entries], np.int32)
        pos = np.array([e[1] for e in entries]).reshape(-1, 2)
        if square:
            return ids, pos, np.array([e[2] for e in entries]).reshape(-1, 2), np.array([e[3] for e in entries])
        return ids, pos, np.array([e[2] for e in entries]).reshape(-1)

    r_ids, r_pos, r_rad = pack(rounds, False)
    s_ids, s_pos, s_half, s_yaw = pack(squares, True)
    sr_ids, sr_pos, sr_rad = pack(static_r, False)
    ss_ids, ss_pos, ss_half, ss_yaw = pack(static_s, True)
    return dict(round_geom=r_ids, round_pos=r_pos, round_radius=r_rad, square_geom=s_ids, square_pos=s_pos,
                square_half=s_half, square_yaw=s_yaw, static_round_pos=sr_pos, static_round_radius=sr_rad,
                static_square_pos=ss_pos, static_square_half=ss_half, static_square_yaw=ss_yaw,
                static_geom=np.concatenate([sr_ids, ss_ids]).astype(np.int32))


def _target(m: mujoco.MjModel, d: mujoco.MjData, src: str) -> dict:
    """The target site."""
    t = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "target")
    if t < 0:
        raise ArenaError(f"arena {src} has no target; add <site name=\"target\" .../> to <worldbody>.")
    return dict(target_site=t, target_pos=d.site_xpos[t][:2].copy())


def _numbers(m: mujoco.MjModel, src: str) -> dict:
    """The <custom><numeric> numbers: the map, where obstacles, starts and the target are drawn."""
    map_size = _numeric(m, "map_size", 1, src=src)
    area = _numeric(m, "obstacle_area", 1, default=-1.0, src=src)
    size_range = _numeric(m, "obstacle_size_range", 2, default=(), src=src) or None
    if size_range is not None and not 0 < size_range[0] <= size_range[1]:
        raise ArenaError(f"arena {src}: obstacle_size_range must be two numbers 0 < low <= high.")
    if map_size <= 0:
        raise ArenaError(f"arena {src}: map_size must be positive.")
    if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_NUMERIC, "obstacle_area") >= 0 and not 0 < area <= map_size / 2:
        raise ArenaError(f"arena {src}: obstacle_area must lie in (0, map_size / 2] (it is {area:g}); remove it to "
                         "keep the obstacles where the file places them.")
    start_area = _numeric(m, "start_area", 1, default=2.0, src=src)
    start_radius = _numeric(m, "start_radius", 1, default=1.0, src=src)
    target_margin = _numeric(m, "target_margin", 1, default=2.0, src=src)
    if not 0 < target_margin < map_size / 2:
        raise ArenaError(f"arena {src}: target_margin must lie between 0 and map_size / 2.")
    if not 0 <= start_area < map_size / 2 or start_radius <= 0:
        raise ArenaError(f"arena {src}: start_area must lie in [0, map_size / 2) and start_radius be positive.")
    return dict(map_size=map_size, obstacle_area=None if area < 0 else area, obstacle_size_range=size_range,
                start_area=start_area, start_radius=start_radius, target_margin=target_margin)


def _check(m: mujoco.MjModel, xml: str, src: str) -> Arena:
    """The arena contract (``assets/README.md``), element by element, in the order a reader meets them."""
    agents = _agent_bodies(m, src)
    _check_options(m, src)
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    joints = _agent_joints(m, d, agents, src)
    rays = _rangefinders(m, d, agents, src)
    target = _target(m, d, src)
    z = float(d.xpos[agents][0, 2])
    shapes = _shapes(m, d, agents, z, src)
    return Arena(path=src, xml=xml, sha256=hashlib.sha256(xml.encode()).hexdigest(), model=m, num_agents=len(agents),
                 agent_body=np.array(agents, np.int32), agent_height=z, agent_home=d.xpos[agents][:, :2].copy(),
                 timestep=float(m.opt.timestep), **joints, **rays, **target, **shapes, **_numbers(m, src))
