"""The flocking environment: ``Params``, ``State``, ``reset`` and ``step``, pure JAX over MJX.

Physics is MuJoCo's, run by MJX (``mjx.step``): each agent is a point mass on two slide joints driven
by two motors. The action of agent i is ``a_i in [-1, 1]^2``: force magnitude ``|F| = (a_0 + 1) / 2``
(a fraction of the largest force) and world-frame angle ``pi * a_1``. The force the motors apply is
chosen so that one step changes the velocity by at most ``accel_max`` and leaves the speed at most
``speed_max`` (both in units per step, as the paper gives them), so the caps hold exactly inside MuJoCo's integrator.

Observation of agent i, shape ``(obs_size,)`` with ``obs_size = 2 + 2(n-1) + K + 2``:

====================  ======================================================================
``[0:2]``             target position minus own position (world frame)
``[2:2n]``            other agents' positions minus own, in agent order without i
``[2n:2n+K]``         rangefinder readings, rays turned with the heading, clipped to the cutoff
``[2n+K:2n+K+2]``     own velocity, units per step (world frame)
====================  ======================================================================

``terminated`` (success, collision with an obstacle, wall or agent, or leaving the map) is kept
apart from ``truncated`` (the step limit). Every reward term is in ``info["reward/<term>"]``.
"""

from __future__ import annotations

import copy
import dataclasses
import warnings
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from mujoco import mjx

from mjflock import rewards, sensors, spaces
from mjflock.arena import Arena, ArenaError
from mjflock.layout import (
    Layout,
    Scene,
    draw_layout,
    draw_layout_batch,
    draw_once,
    first_candidates,
    iid_start_fits,
    is_valid,
    lattice_floor,
    start_acceptance,
    target_blockers,
)


def force_vector(action: jax.Array) -> jax.Array:
    """The force an action means, in units of the largest force: (..., 2) -> (..., 2).

    ``|F| = (a_0 + 1) / 2`` along the world angle ``pi * a_1``; continuous across the angle's seam at
    +-pi, where two actions far apart in action space push the same way.
    """
    action = jnp.clip(action, -1.0, 1.0)
    magnitude = (action[..., 0] + 1.0) / 2.0
    angle = jnp.pi * action[..., 1]
    return magnitude[..., None] * jnp.stack([jnp.cos(angle), jnp.sin(angle)], axis=-1)


def action_from_force(force: jax.Array) -> jax.Array:
    """The action that means ``force`` (..., 2), in units of the largest force: the inverse of :func:`force_vector`.

    Forces longer than 1 are cut to length 1; a zero force gets the angle 0.
    """
    magnitude = jnp.minimum(sensors.length(force), 1.0)
    angle = jnp.arctan2(force[..., 1], force[..., 0])
    return jnp.stack([2.0 * magnitude - 1.0, angle / jnp.pi], axis=-1)


@struct.dataclass
class Params:
    """Task parameters, a pytree of numbers: change them per run (or trace them) without recompiling.

    Defaults are the paper's Table I; reward weights are multiplied by ``1 / map_size``.
    """

    max_steps: int = 100
    """T_episode: the step at which an episode is truncated."""
    d_arrive: float = 3.0
    """Success when every agent is closer than this to the target."""
    accel_max: float = 0.5
    """Largest velocity change in one step (units per step per step), at full force."""
    speed_max: float = 0.5
    """Largest speed (units per step)."""
    th_flock: float = 1.5
    """th_f: distance to the flock centre beyond which r_flock penalises."""
    th_col: float = 1.0
    """th_col: nearest rangefinder reading below which r_col penalises."""
    th_cross: float = 1.5
    """th_cross: distance to another agent below which r_cross penalises."""
    unit: float = 20.0
    """Pixels per unit (Table I, ``unit = 20``): r_nav and r_flock are distance changes in the paper's pixels.

    With ``unit = 1`` the time penalty outweighs everything navigation can earn (a 16-unit approach
    pays 0.11, 47 steps cost 1.31), and agents learn to end episodes early rather than to arrive;
    the paper's reported returns (about -0.76 for PwD-MARL at 47 steps) are only reachable with pixels."""
    w_nav: float = 0.25
    w_flock: float = 0.5
    w_col: float = 80.0
    w_cross: float = 40.0
    w_time: float = 1.0
    w_stab: float = 1.0
    start_clearance: float = 0.5
    """Smallest gap between an agent and any shape at the start of an episode."""
    start_separation: float = 1.1
    """Smallest gap between two agents at the start (1.1 keeps centres 1.5 apart: no r_cross at t=0)."""
    target_clearance: float = 0.5
    """Smallest gap between the target and any shape."""

    def weights(self) -> jax.Array:
        """Reward weights in :data:`mjflock.rewards.TERMS` order (before dividing by map_size)."""
        return jnp.array([self.w_nav, self.w_flock, self.w_col, self.w_cross, self.w_time, self.w_stab])

    def key(self) -> tuple:
        """Every field's concrete value, hashable: a key for caches of what depends on the parameters."""
        return tuple((f.name, np.asarray(getattr(self, f.name)).tolist()) for f in dataclasses.fields(self))

    def validate(self) -> Params:
        """Refuse nonsense values with one sentence each; returns self."""
        checks = [
            (self.max_steps >= 1, "max_steps must be at least 1"),
            (self.d_arrive > 0, "d_arrive must be positive"),
            (self.unit > 0, "unit must be positive"),
            (self.accel_max > 0, "accel_max must be positive"),
            (self.speed_max > 0, "speed_max must be positive"),
            (self.th_flock >= 0 and self.th_col >= 0 and self.th_cross >= 0, "thresholds must be >= 0"),
            (self.start_clearance >= 0 and self.start_separation >= 0 and self.target_clearance >= 0,
             "start_clearance, start_separation and target_clearance must be >= 0"),
        ]
        for ok, msg in checks:
            if not bool(ok):
                raise ValueError(f"invalid env Params: {msg}.")
        return self


@struct.dataclass
class State:
    """One environment's state. Batched envs stack every leaf along a leading env axis."""

    qpos: jax.Array
    qvel: jax.Array
    heading: jax.Array  # (n,) radians: direction of motion, or of the last force when at rest
    layout: Layout
    t: jax.Array  # steps taken in this episode
    obs: jax.Array  # (n, obs_size)
    readings: jax.Array  # (n, K)
    d_target: jax.Array  # (n,)
    d_flock: jax.Array  # (n,)
    ep_return: jax.Array  # (n,) undiscounted return so far
    ep_force: jax.Array  # (n,) sum of |F| so far
    ep_flock: jax.Array  # () sum over steps of the mean distance to the flock centre


@struct.dataclass
class Step:
    """What one step returns besides the new state."""

    obs: jax.Array  # (n, obs_size); after an auto-reset, the new episode's first observation
    reward: jax.Array  # (n,)
    terminated: jax.Array  # () success or collision: do not bootstrap
    truncated: jax.Array  # () the step limit without termination: bootstrap
    info: dict[str, jax.Array]


@struct.dataclass
class Pool:
    """A batch of envs with the first states of their next episodes made ahead: what
    :meth:`FlockEnv.step_pooled` steps (make one with :meth:`FlockEnv.reset_pooled`).

    ``fresh`` is a ring of ``2 * num_envs`` first states; an env whose episode ends takes the next one, and
    ``num_envs`` more are made in one batched call whenever fewer than ``num_envs`` are left, so that no step can
    run out. Every first state is an independent draw, as with :meth:`FlockEnv.step_autoreset_batch`; only which
    env gets which differs."""

    envs: State  # (num_envs, ...): the running episodes
    fresh: State  # (2 * num_envs, ...): first states not taken yet, a ring
    head: jax.Array  # () int32: the ring's next first state
    left: jax.Array  # () int32: first states not taken yet, from head on
    refills: jax.Array  # () int32: batches made so far (the key of the next is fold_in(key, refills))
    key: jax.Array


@dataclasses.dataclass(frozen=True)
class EnvConsts:
    """Arena numbers the layout draw needs, as constants of the compiled program."""

    agent_radius: jax.Array
    map_size: float
    start_area: float
    start_radius: float
    target_margin: float
    obstacle_area: float | None
    obstacle_size_range: tuple[float, float] | None
    lattice_floor: float  # the start lattice's closest spacing (layout.lattice_floor)
    first_candidates: int = 128  # the i.i.d. start candidates a batched draw tries first (layout.first_candidates)
    iid_start: bool = True  # starts are the paper's i.i.d. draw (else the lattice alone: layout.iid_start_fits)


def reset_room(num_envs: int) -> int:
    """How many envs :meth:`FlockEnv.step_autoreset_batch` resets per round: an eighth of the batch, at least 4.

    Episodes of 10-100 steps end about one env in 10 to 100 per step; a round's fixed cost (its few hundred
    small ops) outweighs its size on the CPU, so one round with room to spare beats several tight ones
    (``benchmarks/reset_cost_cpu.md``)."""
    return min(num_envs, max(4, num_envs // 8))


CHECK_COMPILE = {"xla_backend_optimization_level": 0}
"""XLA options of the arena check's program (:meth:`FlockEnv._check_layouts`)."""
_LAYOUT_RATES: dict[tuple, float] = {}  # FlockEnv._check_layouts: (MJCF sha256, params, samples) -> valid rate


class FlockEnv:
    """A flocking environment over one arena. Build it with :func:`mjflock.make`.

    ``reset`` and ``step`` are pure functions of their arguments (keys explicit); ``jax.jit`` and
    ``jax.vmap`` apply. The ``*_batch`` helpers vmap over a leading env axis. Every entry point comes
    jitted, so that calls outside any jit compile once instead of running MJX op by op.
    """

    def __init__(self, arena: Arena, params: Params | None = None):
        self.arena = arena
        self.default_params = (params or Params()).validate()
        self._check_motors(self.default_params)
        m = copy.copy(arena.model)
        # Collisions end the episode and are detected geometrically: contact forces are never needed.
        m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
        # A sparse mass matrix unless the MJCF asks otherwise: MJX's dense one (its default below 60 dofs)
        # factorises and solves M with LAPACK/cuSOLVER calls every step (a Cholesky and two triangular
        # solves), where the agents' slide-joint chains, two deep, need a few elementwise ops. The same
        # states to the bit (tests/mjflock/test_env.py); benchmarks/iteration_latency.py times both.
        if m.opt.jacobian == mujoco.mjtJacobian.mjJAC_AUTO:
            m.opt.jacobian = mujoco.mjtJacobian.mjJAC_SPARSE
        # On this process's first device: MJX's default, jax.devices()[0], is process 0's in a multi-process run.
        self._mjx_model = mjx.put_model(m, device=jax.local_devices()[0])
        self._data0 = mjx.make_data(self._mjx_model, device=jax.local_devices()[0])
        a = arena
        self.num_agents = a.num_agents
        self.num_rays = a.num_rays
        self.obs_size = a.obs_size
        self.action_size = 2
        self._home = jnp.asarray(a.agent_home, jnp.float32)
        self._qpos_adr = jnp.asarray(a.qpos_adr)
        self._dof_adr = jnp.asarray(a.dof_adr)
        self._ctrl_adr = jnp.asarray(a.ctrl_adr)
        # Where the agents' motors are all the actuators, a step's controls are its forces in the actuators'
        # order (a gather) rather than written into a vector of zeros, which on a GPU cost a constant, a copy
        # and a scatter per step (benchmarks/gpu_kernels.md). Other actuators: the write, as before.
        flat = np.asarray(a.ctrl_adr).reshape(-1)
        every = np.array_equal(np.sort(flat), np.arange(self._data0.ctrl.shape[0]))
        self._ctrl_from = jnp.asarray(np.argsort(flat)) if every else None
        self._gear = jnp.asarray(a.gear, jnp.float32)
        self._mass = jnp.asarray(a.agent_mass, jnp.float32)
        self._radius = jnp.asarray(a.agent_radius, jnp.float32)
        self._ray_angle = jnp.asarray(a.ray_angle, jnp.float32)
        self._ray_offset = jnp.asarray(a.ray_offset, jnp.float32)
        self._dt = a.timestep
        f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
        self._arena_scene = Scene(f32(a.round_pos), f32(a.round_radius), f32(a.square_pos),
                                  f32(a.square_half), f32(a.square_yaw))
        self._static = Scene(f32(a.static_round_pos), f32(a.static_round_radius), f32(a.static_square_pos),
                             f32(a.static_square_half), f32(a.static_square_yaw))
        self._target_blockers = target_blockers(self._static, a.map_size, a.target_margin,
                                                self.default_params.target_clearance)
        need = 2 * float(np.max(a.agent_radius)) + float(self.default_params.start_separation)
        self._consts = EnvConsts(self._radius, a.map_size, a.start_area, a.start_radius, a.target_margin,
                                 a.obstacle_area, a.obstacle_size_range,
                                 lattice_floor=lattice_floor(a.num_agents, a.start_radius, need))
        others = np.array([[j for j in range(a.num_agents) if j != i] for i in range(a.num_agents)],
                          np.int32).reshape(a.num_agents, a.num_agents - 1)
        self._others = jnp.asarray(others)
        self._check_layouts()
        # The entry points, compiled. Called outside any jit (a user's first steps, a notebook), MJX's step
        # would run op by op: 38 s for the first step and 13 s for the first reset on the 2-core CPU, against
        # 2.6 and 2.9 s compiled. Under an outer jit or vmap they are inlined: the same program as before.
        for name in ("draw", "draw_batch", "reset", "reset_from", "step", "step_autoreset", "step_autoreset_from",
                     "step_autoreset_to", "step_batch", "step_autoreset_batch", "step_pooled"):
            setattr(self, name, jax.jit(getattr(self, name)))
        self.reset_batch = jax.jit(self.reset_batch, static_argnums=1)  # num_envs sets the shapes
        self.reset_pooled = jax.jit(self.reset_pooled, static_argnums=1)

    # ------------------------------------------------------------------ construction checks
    def _check_motors(self, params: Params):
        a = self.arena
        need = a.agent_mass[:, None] * params.accel_max / a.timestep**2
        if np.any(a.gear * a.ctrl_limit < need * (1 - 1e-6)):
            raise ArenaError(
                f"arena {a.path}: the agents' motors cannot apply the force the acceleration cap needs "
                f"(mass x accel_max / timestep^2 = {need.max():.3g}); widen their ctrlrange or raise their gear."
            )

    def _start_consts(self, accept: float) -> EnvConsts:
        """The layout constants for an arena whose i.i.d. start candidates are apart with probability ``accept``
        (nan: an arena of more than 8 agents, whose starts are on the lattice)."""
        if accept != accept:
            return dataclasses.replace(self._consts, iid_start=False)
        return dataclasses.replace(self._consts, first_candidates=first_candidates(accept),
                                   iid_start=iid_start_fits(accept))

    def _check_layouts(self, samples: int = 256):
        params = self.default_params
        # The rate is a function of the MJCF's text and the params alone (fixed key): computed once per
        # process, so that making the same env again does not compile the draw again (3 s on a 2-core CPU).
        memo = (self.arena.sha256, params.key(), samples)
        self._consts = self._start_consts(start_acceptance(self.num_agents, self._consts.start_radius,
                                                           self.arena.agent_radius, float(params.start_separation)))
        if memo not in _LAYOUT_RATES:
            keys = jax.random.split(jax.random.PRNGKey(0), samples)

            def rate(keys):
                return jax.vmap(lambda k: is_valid(draw_once(k, self._arena_scene, self._consts, params,
                                                             self._target_blockers), self._static, self._consts,
                                                   params))(keys).mean()

            # A diagnostic run once per arena: compiled without LLVM's optimisation, which takes about a quarter
            # off make()'s time on a CPU (the paper's arena, 2-core AMD EPYC, medians of 5 whole processes side
            # by side: wall 0.78, CPU time 0.73 of XLA's default level); the draws are the same up to rounding,
            # and the rate counts whole draws (equal on the gallery and on arenas of 3 to 64 agents).
            _LAYOUT_RATES[memo] = float(jax.jit(rate, compiler_options=CHECK_COMPILE)(keys))
        rate = _LAYOUT_RATES[memo]
        self.start_draw = "iid" if self._consts.iid_start else "lattice"
        """How the arena's starts are drawn: ``"iid"``, the paper's draw (i.i.d. uniform candidates in the start
        disk, the first whose agents are apart), or ``"lattice"`` (a jittered lattice), where more than one start
        in 100 would find no i.i.d. candidate apart (``mjflock.layout``)."""
        self.layout_valid_rate = rate
        """The share of single layout draws that start without a collision (``samples`` draws, fixed key). A draw
        that does not is drawn again, and a batch of resets waits for its unluckiest env: below about 0.95
        resets cost several draws (``benchmarks/reset_cost_cpu.md``; the arena guide says how to avoid it)."""
        if rate < 0.5:
            need = 2 * float(jnp.max(self._radius)) + float(params.start_separation)
            room = need * (self.num_agents / 0.9069) ** 0.5 / 2  # the disk a triangular packing of the flock fills
            # The lattice needs about 1.2x the packing's disk; a few agents (the i.i.d. draw) fit in less.
            short = self._consts.start_radius < room * (1.2 if self.num_agents > 8 else 1.0)
            hint = (f" (a start_radius of at least {1.2 * room:.2g} holds {self.num_agents} agents {need:.2g} apart, "
                    f"it is {self._consts.start_radius:.2g})" if short else "")
            raise ArenaError(
                f"arena {self.arena.path}: only {rate:.1%} of drawn layouts start without a collision, so resets "
                f"would draw {1 / max(rate, 1e-3):.0f} layouts on average; give the agents room{hint}: a smaller "
                "obstacle_size_range, a larger obstacle_area or map_size, walls clear of the start and the map's edge."
            )
        if rate < 0.95:
            warnings.warn(f"arena {self.arena.path}: {rate:.1%} of drawn layouts start without a collision; a reset "
                          f"draws {1 / rate:.1f} layouts on average, and a batch waits for its unluckiest env (the arena "
                          "guide, assets/README.md, says how to make resets cheap)", stacklevel=3)

    # ------------------------------------------------------------------ helpers
    def positions(self, state: State) -> jax.Array:
        """Agents' world xy positions (n, 2)."""
        return self._home + state.qpos[self._qpos_adr]

    def velocities(self, state: State) -> jax.Array:
        """Agents' velocities in units per step (n, 2)."""
        return state.qvel[self._dof_adr] * self._dt

    def scene(self, layout: Layout) -> Scene:
        """All shapes of an episode: its randomised obstacles followed by the static walls."""
        return layout.obstacles.concat(self._static)

    def map_size_of(self, layout: Layout):
        """The size of the map an episode plays on: the arena's (an arena set's layouts carry their own)."""
        return self.arena.map_size

    def _observe(self, pos, vel, readings, target):
        rel_target = target - pos
        rel_others = (pos[self._others] - pos[:, None, :]).reshape(self.num_agents, -1)
        return jnp.concatenate([rel_target, rel_others, readings, vel], axis=-1)

    def _readings(self, pos, heading, scene):
        return sensors.rangefinders(pos, heading, scene, self._ray_angle, self._ray_offset, self.arena.ray_range)

    def collisions(self, pos, scene, map_size=None) -> jax.Array:
        """Per agent: touching a shape, another agent, or the edge of the map (the arena's unless ``map_size``).
        (n,) bool."""
        n = self.num_agents
        hit_shape = sensors.clearance(pos, scene) < self._radius
        gap = sensors.length(pos[:, None] - pos[None])
        hit_agent = jnp.any((gap < self._radius[:, None] + self._radius[None]) & ~jnp.eye(n, dtype=bool), axis=1)
        half = (self.arena.map_size if map_size is None else map_size) / 2
        outside = jnp.maximum(jnp.abs(pos[:, 0]), jnp.abs(pos[:, 1])) + self._radius > half
        return hit_shape | hit_agent | outside

    # ------------------------------------------------------------------ API
    def observation_space(self, params: Params | None = None) -> spaces.Box:
        """The space of ``reset``'s and ``step``'s observations: shape ``(num_agents, obs_size)``, bounds from the
        arena and ``params`` (:func:`mjflock.spaces.observation_bounds`)."""
        one = spaces.agent_observation_space(self.arena, self.default_params if params is None else params)
        return spaces.Box(np.tile(one.low, (self.num_agents, 1)), np.tile(one.high, (self.num_agents, 1)))

    def action_space(self, params: Params | None = None) -> spaces.Box:
        """The space of ``step``'s actions: shape ``(num_agents, 2)`` in ``[-1, 1]`` (force magnitude, world angle;
        values outside are clipped to it)."""
        return spaces.Box(-1.0, 1.0, (self.num_agents, self.action_size))

    def draw(self, key: jax.Array, params: Params | None = None) -> Layout:
        """Draw one episode's layout (obstacles, start, target) from ``key``: the costly part of a reset.

        Drawing is independent of the episode before it, so a training loop can draw the layouts of
        many future resets in one batched call and start episodes from them with :meth:`reset_from`.
        """
        params = self.default_params if params is None else params
        return draw_layout(key, self._arena_scene, self._static, self._consts, params, self._target_blockers)

    def draw_batch(self, keys: jax.Array, params: Params | None = None) -> Layout:
        """``jax.vmap(draw)`` over ``keys``, the same layouts: its rare costs (a lattice start, a redraw) are paid
        only when some layout of the batch needs them, which on the CPU makes it about a fifth cheaper."""
        params = self.default_params if params is None else params
        return draw_layout_batch(keys, self._arena_scene, self._static, self._consts, params, self._target_blockers)

    def reset(self, key: jax.Array, params: Params | None = None) -> State:
        """Draw a new layout from ``key`` and return the episode's first state."""
        return self.reset_from(self.draw(key, params), params)

    def reset_from(self, layout: Layout, params: Params | None = None) -> State:
        """The first state of an episode on a drawn ``layout`` (see :meth:`draw`)."""
        qpos = self._data0.qpos.at[self._qpos_adr].set(layout.start - self._home)
        qvel = jnp.zeros_like(self._data0.qvel)
        to_target = layout.target - layout.start
        heading = jnp.arctan2(to_target[:, 1], to_target[:, 0])
        readings = self._readings(layout.start, heading, self.scene(layout))
        zeros = jnp.zeros((self.num_agents,))
        pos = layout.start
        return State(
            qpos=qpos, qvel=qvel, heading=heading, layout=layout, t=jnp.int32(0),
            obs=self._observe(pos, jnp.zeros_like(pos), readings, layout.target),
            readings=readings, d_target=rewards.target_distance(pos, layout.target),
            d_flock=rewards.flock_distance(pos), ep_return=zeros, ep_force=zeros, ep_flock=jnp.float32(0),
        )

    def step(self, state: State, action: jax.Array, params: Params | None = None) -> tuple[State, Step]:
        """Apply ``action`` (n, 2) in [-1, 1] and advance one step (no reset at episode end)."""
        params = self.default_params if params is None else params
        action = jnp.clip(action, -1.0, 1.0)
        force = (action[:, 0] + 1.0) / 2.0
        angle = jnp.pi * action[:, 1]
        direction = jnp.stack([jnp.cos(angle), jnp.sin(angle)], axis=-1)
        vel = self.velocities(state)
        want = vel + (force * params.accel_max)[:, None] * direction
        speed = sensors.length(want)[:, None]
        new_vel = want * jnp.minimum(1.0, params.speed_max / jnp.maximum(speed, 1e-12))
        # Motor force that gives exactly new_vel after one (semi-implicit Euler) MuJoCo step.
        f = self._mass[:, None] * (new_vel - vel) / self._dt**2
        if self._ctrl_from is None:
            ctrl = self._data0.ctrl.at[self._ctrl_adr].set(f / self._gear)
        else:
            ctrl = (f / self._gear).reshape(-1)[self._ctrl_from]
        data = self._data0.replace(qpos=state.qpos, qvel=state.qvel, ctrl=ctrl)
        data = mjx.step(self._mjx_model, data)
        moved = state.replace(qpos=data.qpos, qvel=data.qvel)
        pos = self.positions(moved)
        vel = self.velocities(moved)
        speed = sensors.length(vel)
        heading = jnp.where(speed > 1e-6, jnp.arctan2(vel[:, 1], vel[:, 0]),
                            jnp.where(force > 0, angle, state.heading))
        scene = self.scene(state.layout)
        readings = self._readings(pos, heading, scene)
        d_target = rewards.target_distance(pos, state.layout.target)
        d_flock = rewards.flock_distance(pos)
        terms = jnp.stack([
            params.unit * rewards.nav(state.d_target, d_target),
            params.unit * rewards.flock(state.d_flock, d_flock, params.th_flock),
            rewards.col(readings, params.th_col),
            rewards.cross(pos, params.th_cross),
            rewards.time(self.num_agents),
            rewards.stab(force),
        ])
        map_size = self.map_size_of(state.layout)
        weights = params.weights() / map_size
        reward = weights @ terms
        collided = self.collisions(pos, scene, map_size)
        collision = jnp.any(collided)
        success = jnp.all(d_target < params.d_arrive) & ~collision
        terminated = success | collision
        t = state.t + 1
        truncated = (t >= params.max_steps) & ~terminated
        new = moved.replace(
            heading=heading, t=t, obs=self._observe(pos, vel, readings, state.layout.target), readings=readings,
            d_target=d_target, d_flock=d_flock, ep_return=state.ep_return + reward,
            ep_force=state.ep_force + force, ep_flock=state.ep_flock + d_flock.mean(),
        )
        info: dict[str, Any] = {f"reward/{name}": terms[i] for i, name in enumerate(rewards.TERMS)}
        info.update({
            "success": success, "collision": collision, "collided": collided, "force": force,
            "episode/length": t, "episode/return": new.ep_return.mean(),
            "episode/flock_distance": new.ep_flock / t, "episode/force": new.ep_force.mean(),
        })
        return new, Step(new.obs, reward, terminated, truncated, info)

    def step_autoreset(self, key: jax.Array, state: State, action: jax.Array,
                       params: Params | None = None) -> tuple[State, Step]:
        """``step``, then start a new episode (layout drawn from ``key``) where this one ended.

        ``info["final_obs"]`` keeps the true last observation, for bootstrapping at truncation.
        """
        return self.step_autoreset_from(self.draw(key, params), state, action, params)

    def step_autoreset_from(self, layout: Layout, state: State, action: jax.Array,
                            params: Params | None = None) -> tuple[State, Step]:
        """:meth:`step_autoreset` with the next episode's layout drawn beforehand (:meth:`draw`).

        Equal to ``step_autoreset(key, ...)`` when ``layout = draw(key)``. The layout draw is most of
        a reset's cost and needs nothing from the episode, so training draws a chunk's layouts in one
        batched call and keeps them out of its sequential loop.
        """
        return self.step_autoreset_to(self.reset_from(layout, params), state, action, params)

    def step_autoreset_to(self, fresh: State, state: State, action: jax.Array,
                          params: Params | None = None) -> tuple[State, Step]:
        """:meth:`step_autoreset` with the next episode's first state made beforehand (:meth:`reset_from`).

        Equal to ``step_autoreset_from(layout, ...)`` when ``fresh = reset_from(layout)``. The first
        state's rangefinder readings and observation need nothing from the episode either, so training
        makes a chunk's first states in one batched call, and its sequential loop keeps only the select.
        """
        new, out = self.step(state, action, params)
        done = out.terminated | out.truncated
        new = jax.tree.map(lambda a, b: jnp.where(done, a, b), fresh, new)
        info = dict(out.info, final_obs=out.obs)
        return new, out.replace(obs=new.obs, info=info)

    def _first_states_of(self, keys: jax.Array, params: Params | None) -> State:
        """``jax.vmap(reset)(keys)``, the same states, the layouts by :meth:`draw_batch`."""
        return jax.vmap(self.reset_from, in_axes=(0, None))(self.draw_batch(keys, params), params)

    def _first_states(self, key: jax.Array, num: int, params: Params | None) -> State:
        return self._first_states_of(jax.random.split(key, num), params)

    def reset_pooled(self, key: jax.Array, num_envs: int, params: Params | None = None) -> Pool:
        """``num_envs`` first states and a ring of ``2 * num_envs`` more made ahead, for :meth:`step_pooled`."""
        k_envs, k_pool = jax.random.split(key)
        fresh = jax.tree.map(lambda a, b: jnp.concatenate([a, b]),
                             *(self._first_states(jax.random.fold_in(k_pool, j), num_envs, params) for j in (0, 1)))
        return Pool(envs=self._first_states(k_envs, num_envs, params), fresh=fresh, head=jnp.int32(0),
                    left=jnp.int32(2 * num_envs), refills=jnp.int32(2), key=k_pool)

    def step_pooled(self, pool: Pool, action: jax.Array, params: Params | None = None) -> tuple[Pool, Step]:
        """``step_batch``, and the envs whose episode ended start the ring's next first states: an auto-reset that
        costs a gather per step, and the draw of ``num_envs`` layouts once in every ``1 / f`` steps, where ``f`` is
        the share of episodes that end per step (about 0.06 on the paper's arena with random actions): on the CPU
        0.83-0.98 of a plain step's speed on the gallery's arenas (``benchmarks/reset_cost_cpu.md``), where
        :meth:`step_autoreset_batch` draws every step. ``info["final_obs"]`` keeps the true last observations.

        The refill is a branch of the batch: under a further ``vmap`` (several batches of envs in one program)
        it runs at every step, with the same result."""
        num = action.shape[0]
        size = pool.fresh.t.shape[0]
        new, out = self.step_batch(pool.envs, action, params)
        done = out.terminated | out.truncated
        slot = (pool.head + jnp.cumsum(done) - 1) % size
        envs = jax.tree.map(lambda f, n: jnp.where(done.reshape((-1,) + (1,) * (n.ndim - 1)), f[slot], n),
                            pool.fresh, new)
        ended = done.sum().astype(jnp.int32)
        pool = pool.replace(envs=envs, head=(pool.head + ended) % size, left=pool.left - ended)

        def refill(pool):
            made = self._first_states(jax.random.fold_in(pool.key, pool.refills), num, params)
            at = (pool.head + pool.left + jnp.arange(num)) % size
            return pool.replace(fresh=jax.tree.map(lambda f, m: f.at[at].set(m), pool.fresh, made),
                                left=pool.left + num, refills=pool.refills + 1)

        pool = jax.lax.cond(pool.left < num, refill, lambda p: p, pool)
        return pool, out.replace(obs=envs.obs, info=dict(out.info, final_obs=out.obs))

    def reset_batch(self, key: jax.Array, num_envs: int, params: Params | None = None) -> State:
        """``num_envs`` independent first states, stacked along a leading axis."""
        return self._first_states(key, num_envs, params)

    def step_batch(self, state: State, action: jax.Array, params: Params | None = None) -> tuple[State, Step]:
        """``step`` over a leading env axis; action (num_envs, n, 2)."""
        return jax.vmap(self.step, in_axes=(0, 0, None))(state, action, params)

    def step_autoreset_batch(self, key: jax.Array, state: State, action: jax.Array,
                             params: Params | None = None) -> tuple[State, Step]:
        """``step_autoreset`` over a leading env axis; one key per call, split per env.

        Only the envs whose episode ended are reset: up to ``reset_room(num_envs)`` of them at a time, in as
        many rounds as there are ended envs (a reset draws a layout, which costs a few steps; computing one
        for every env and selecting would cost that at every step). The result is the one of resetting every
        env from its own key and selecting. Under an outer ``vmap`` the rounds run for the env batch with
        the most ended envs.
        """
        num = action.shape[0]
        keys = jax.random.split(key, num)
        new, out = self.step_batch(state, action, params)
        done = out.terminated | out.truncated
        room = reset_room(num)

        def one_round(carry):
            new, todo = carry
            idx = jnp.nonzero(todo, size=room, fill_value=num)[0]
            fresh = self._first_states_of(keys[jnp.minimum(idx, num - 1)], params)
            new = jax.tree.map(lambda n, f: n.at[idx].set(f, mode="drop"), new, fresh)
            return new, todo.at[idx].set(False, mode="drop")

        # The first round always runs; more only where more than ``room`` envs ended in this step.
        new, _ = jax.lax.while_loop(lambda c: c[1].any(), one_round, one_round((new, done)))
        return new, out.replace(obs=new.obs, info=dict(out.info, final_obs=out.obs))
