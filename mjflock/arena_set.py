"""One environment over several arenas of equal shapes: each episode plays one of them.

    env = mjflock.make(["flocking", "dense", "walls.xml"])    # or make("flocking,dense,walls.xml")

Every reset draws its arena (uniformly, from the reset's key) together with that arena's layout, so one batch
of envs, one training program and one replay buffer hold episodes of every member. What the members may differ
in is what an episode's layout and task read: obstacles (their number, kinds, sizes, area), walls, the map's
size, the start and target areas. What they must share is what the policies and the physics see: the number of
agents and rays, the rays' angles, offsets and range, and the agents' bodies, joints and motors (one MJX model
steps every episode). :class:`ArenaSetEnv` refuses a set that differs there, naming the first difference.

An episode's shapes (its drawn obstacles and its arena's walls) travel in its layout
(:class:`SetLayout`), padded to the largest member's counts with shapes of size zero far outside every map,
which no ray hits and no agent comes near; its map size travels with them. A draw computes every member's
layout and keeps the drawn one, so a reset costs the sum of the members' draws: with
:meth:`~mjflock.env.FlockEnv.step_pooled` (and in training, whose chunks draw ahead) that cost falls on one step
in many.
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from mjflock.arena import Arena, ArenaError
from mjflock.env import FlockEnv, Params
from mjflock.layout import Layout, Scene

FAR = 1.0e4
"""Where a padding shape sits: farther than any map reaches (the map's size is checked against it)."""


@struct.dataclass
class SetLayout(Layout):
    """A :class:`~mjflock.layout.Layout` that carries its arena: ``obstacles`` holds every shape of the episode
    (drawn obstacles, then walls, padded), ``map_size`` the member's map and ``arena`` its index in the set."""

    map_size: jax.Array  # () float32
    arena: jax.Array  # () int32


# The fields every member must share, and what a difference means to a user.
_SHARED = {
    "num_agents": "agents", "num_rays": "rays", "agent_radius": "agent radii", "agent_mass": "agent masses",
    "agent_height": "agent heights", "agent_home": "agent body positions", "qpos_adr": "agent joints",
    "dof_adr": "agent joints", "ctrl_adr": "agent motors", "gear": "motor gears", "ctrl_limit": "motor ctrlranges",
    "timestep": "timesteps", "ray_angle": "ray angles", "ray_offset": "ray offsets", "ray_range": "ray ranges",
}


@dataclasses.dataclass(frozen=True)
class ArenaSet:
    """The arenas of an :class:`ArenaSetEnv`, standing where an env's :class:`~mjflock.arena.Arena` stands.

    It has the fields the members share (agents, rays, motors, timestep), ``map_size`` (the largest member's:
    observation bounds and input scales cover every member), and ``name``, ``path`` and ``sha256`` of the set
    (names joined by ``+``, paths by ``,``, the hash of the members' hashes in order). Per-arena fields (shapes,
    areas, the MJCF) are each member's: ``members[i]``."""

    members: tuple[Arena, ...]

    def __post_init__(self):
        if len(self.members) < 2:
            raise ArenaError("an arena set needs at least two arenas; make() one arena by its name or path.")
        first = self.members[0]
        for other in self.members[1:]:
            for field, what in _SHARED.items():
                a, b = np.asarray(getattr(first, field)), np.asarray(getattr(other, field))
                if a.shape != b.shape or not np.allclose(a, b, rtol=1e-6, atol=0.0):
                    raise ArenaError(
                        f"arena set: {other.path} differs from {first.path} in its {what} ({field}: "
                        f"{np.round(b, 4).tolist()} against {np.round(a, 4).tolist()}); the arenas of a set share "
                        "their agents, rays and motors and differ only in obstacles, walls, map and areas "
                        "(mjflock.arenas.build(..) makes arenas that share them).")
            if other.model.nq != first.model.nq or other.model.nv != first.model.nv or other.model.nu != first.model.nu:
                raise ArenaError(f"arena set: {other.path} has {other.model.nq} joints' coordinates and "
                                 f"{other.model.nu} actuators, {first.path} {first.model.nq} and {first.model.nu}; "
                                 "the members' only joints and actuators must be their agents'.")
        big = max(a.map_size for a in self.members)
        if big >= FAR / 2:
            raise ArenaError(f"arena set: a map of size {big:g} is too large for a set (at most {FAR / 2:g}).")

    def __getattr__(self, name: str):
        # Only reached for names the dataclass does not define: the shared fields come from the first member;
        # anything per arena is refused rather than answered with one member's value.
        if name in _SHARED:
            return getattr(self.members[0], name)
        if name.startswith("__"):
            raise AttributeError(name)
        raise AttributeError(f"'{name}' differs per arena of a set: read it from env.arena.members[i] "
                             f"({', '.join(a.name for a in self.members)}).")

    @property
    def name(self) -> str:
        return "+".join(a.name for a in self.members)

    @property
    def path(self) -> str:
        return ",".join(a.path for a in self.members)

    @property
    def sha256(self) -> str:
        return hashlib.sha256(" ".join(a.sha256 for a in self.members).encode()).hexdigest()

    @property
    def map_size(self) -> float:
        return max(a.map_size for a in self.members)

    @property
    def obs_size(self) -> int:
        return self.members[0].obs_size


class ArenaSetEnv(FlockEnv):
    """A :class:`~mjflock.env.FlockEnv` whose every episode plays one arena of a set (see the module's text).

    Build it with ``mjflock.make([...])``. ``members`` are the member arenas' own envs (an arena's evaluation,
    rendering and recording are theirs); ``episode_arena(state)`` says which member an episode plays."""

    def __init__(self, arenas: Sequence[Arena], params: Params | None = None):
        arena_set = ArenaSet(tuple(arenas))  # checks the set before any member compiles anything
        self.members = tuple(FlockEnv(a, params) for a in arena_set.members)
        super().__init__(arena_set.members[0], params)  # the physics, agents and rays: the same in every member
        self.arena = arena_set
        self.start_draw = tuple(m.start_draw for m in self.members)
        self.layout_valid_rate = min(m.layout_valid_rate for m in self.members)
        """The lowest of the members' (see :attr:`FlockEnv.layout_valid_rate`)."""
        counts = [self._shape_counts(m) for m in self.members]
        self._circles = max(c for c, _ in counts)
        self._boxes = max(b for _, b in counts)

    @staticmethod
    def _shape_counts(member: FlockEnv) -> tuple[int, int]:
        a = member.arena
        return len(a.round_pos) + len(a.static_round_pos), len(a.square_pos) + len(a.static_square_pos)

    def _padded(self, j: int, layout: Layout) -> SetLayout:
        """Member ``j``'s layout (of one episode) with its walls and padding in ``obstacles``, its map size and
        index."""
        scene = self.members[j].scene(layout)
        c, b = self._circles - scene.circle_pos.shape[0], self._boxes - scene.box_pos.shape[0]

        def pad(x, count, value):
            return jnp.concatenate([x, jnp.full((count,) + x.shape[1:], value, x.dtype)])

        scene = Scene(pad(scene.circle_pos, c, FAR), pad(scene.circle_radius, c, 0.0), pad(scene.box_pos, b, FAR),
                      pad(scene.box_half, b, 0.0), pad(scene.box_yaw, b, 0.0))
        return SetLayout(scene, layout.start, layout.target, jnp.float32(self.members[j].arena.map_size),
                         jnp.int32(j))

    def _pick(self, keys: jax.Array) -> tuple[jax.Array, jax.Array]:
        """Per key (..., 2): the member its episode plays and the key of the member's draw."""
        k = jax.vmap(jax.random.split)(keys.reshape(-1, keys.shape[-1]))
        which = jax.vmap(lambda kk: jax.random.randint(kk, (), 0, len(self.members)))(k[:, 0])
        return which.reshape(keys.shape[:-1]), k[:, 1].reshape(keys.shape)

    def draw(self, key: jax.Array, params: Params | None = None) -> SetLayout:
        """One episode's arena (uniform over the members) and its layout, from ``key``."""
        params = self.default_params if params is None else params
        which, k = self._pick(key[None])
        branches = [lambda k, j=j: self._padded(j, self.members[j].draw(k, params)) for j in range(len(self.members))]
        return jax.lax.switch(which[0], branches, k[0])

    def draw_batch(self, keys: jax.Array, params: Params | None = None) -> SetLayout:
        """``jax.vmap(draw)`` over ``keys``: each member's batched draw, and per key the drawn member's layout."""
        params = self.default_params if params is None else params
        which, k = self._pick(keys)
        every = [jax.vmap(lambda lay, j=j: self._padded(j, lay))(m.draw_batch(k, params))
                 for j, m in enumerate(self.members)]
        return jax.tree.map(lambda *xs: jnp.stack(xs)[which, jnp.arange(keys.shape[0])], *every)

    def scene(self, layout: SetLayout) -> Scene:
        """Every shape of the episode: its layout carries them (obstacles, walls and padding)."""
        return layout.obstacles

    def map_size_of(self, layout: SetLayout) -> jax.Array:
        return layout.map_size

    def episode_arena(self, state) -> jax.Array:
        """The index in ``members`` of the arena each episode of ``state`` plays."""
        return state.layout.arena
