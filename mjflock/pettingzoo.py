"""PettingZoo's Parallel API over one mjflock environment: numpy in, numpy out.

>>> from mjflock.pettingzoo import ParallelFlockEnv
>>> env = ParallelFlockEnv("flocking", seed=0)
>>> obs, infos = env.reset()
>>> while env.agents:
...     actions = {agent: env.action_space(agent).sample() for agent in env.agents}
...     obs, rewards, terminations, truncations, infos = env.step(actions)

Agents are ``"agent_0" ... "agent_{n-1}"``, in the environment's agent order. The flock ends its
episode together (success, any collision, or the step limit), so every agent is terminated or
truncated at the same step and ``agents`` then becomes empty; call ``reset`` to begin the next one.
``reset`` and ``step`` are compiled once per arena and parameters and shared by every wrapper.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

import jax
import numpy as np

try:
    from gymnasium.spaces import Box
    from pettingzoo import ParallelEnv
except ImportError as e:
    raise ImportError("mjflock.pettingzoo needs PettingZoo and Gymnasium: pip install 'mjflock[pettingzoo]'.") from e

from mjflock import resolve_arena
from mjflock.arena import Arena
from mjflock.env import FlockEnv, Params
from mjflock.render import positions, render_state
from mjflock.spaces import observation_bounds

_ENVS: dict[tuple, FlockEnv] = {}
_JITTED: dict[tuple, tuple[Callable, Callable]] = {}


def compiled(arena: Arena, params: Params | None = None) -> tuple[FlockEnv, Callable, Callable]:
    """``(env, reset, step)`` for an arena and parameters, shared by every wrapper in the process.

    ``reset(key, params)`` and ``step(state, action, params)`` are jitted once per arena (its sha256
    and path) with the parameters traced, so other parameters need no recompilation; the env (which
    checks the parameters against the arena) is built once per arena and parameter values.
    """
    params = (params or Params()).validate()
    arena_key = (arena.sha256, arena.path)
    env_key = (*arena_key, params.key())
    if env_key not in _ENVS:
        _ENVS[env_key] = FlockEnv(arena, params)
    env = _ENVS[env_key]
    if arena_key not in _JITTED:
        # Any env of this arena will do: with params passed explicitly they differ in nothing else.
        _JITTED[arena_key] = (env.reset, env.step)  # FlockEnv's entry points come jitted
    return env, *_JITTED[arena_key]


def _seed_key(seed: int | None) -> jax.Array:
    if seed is None:
        # As Gymnasium does for seed=None: fresh entropy from the operating system.
        seed = int(np.random.SeedSequence().generate_state(1)[0])
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"ParallelFlockEnv: seed must be a non-negative integer or None, got {seed!r}.")
    return jax.random.PRNGKey(int(seed))


class ParallelFlockEnv(ParallelEnv):
    """A ``pettingzoo.ParallelEnv`` over one flocking environment.

    Args:
        arena: a registered or shipped arena name (``"flocking"``), a path to an MJCF file, or an Arena.
        params: task parameters (:class:`mjflock.Params`); the arena's defaults when None.
        seed: seeds the wrapper's JAX key; None draws one from the operating system. ``reset(seed=s)``
            sets the key to ``PRNGKey(s)``; every reset splits the key and draws the layout from one half.
        render_mode: None, or ``"rgb_array"``: ``render()`` then returns the current state as a top-down frame
            (:mod:`mjflock.render`: (480, 480, 3) uint8, the agents' paths since the reset drawn), with no OpenGL
            context needed. For files, ``python -m viz.replay --out x.gif`` (``.mp4``, ``.png``, ``.rrd``).

    Observations and actions are float32 arrays of shapes ``(obs_size,)`` and ``(2,)``; the spaces are
    gymnasium Boxes whose bounds come from the arena and params (:func:`observation_bounds`). Each
    agent's info holds the environment's step info: per-agent entries (``reward/<term>``, ``force``,
    ``collided``) indexed for that agent, flock-wide ones (``success``, ``collision``, ``episode/...``)
    as they are.
    """

    metadata = {"name": "mjflock_v0", "render_modes": ["rgb_array"], "render_fps": 10, "is_parallelizable": True}

    def __init__(self, arena: str | os.PathLike | Arena = "flocking", params: Params | None = None,
                 seed: int | None = None, render_mode: str | None = None):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(
                f"ParallelFlockEnv renders frames as arrays (render_mode='rgb_array') and opens no window "
                f"(render_mode={render_mode!r} given): show the frames yourself, or write a GIF, MP4 or rerun "
                "recording with `python -m viz.replay`."
            )
        self.render_mode = render_mode
        resolved = resolve_arena(arena)
        self.env, self._jit_reset, self._jit_step = compiled(resolved, params)
        self.params = self.env.default_params
        self.metadata = dict(self.metadata, name=f"mjflock_{resolved.name}_v0")
        n = self.env.num_agents
        self.possible_agents = [f"agent_{i}" for i in range(n)]
        self.agents: list[str] = []
        self._index = {agent: i for i, agent in enumerate(self.possible_agents)}
        low, high = observation_bounds(resolved, self.params)
        self.observation_spaces = {a: Box(low, high, dtype=np.float32) for a in self.possible_agents}
        self.action_spaces = {a: Box(-1.0, 1.0, shape=(self.env.action_size,), dtype=np.float32)
                              for a in self.possible_agents}
        self.state_space = Box(np.tile(low, n), np.tile(high, n), dtype=np.float32)
        self._key = _seed_key(seed)
        self._state = None
        self._obs: np.ndarray | None = None
        self._trail: list[np.ndarray] = []  # positions since the reset, for render()

    def observation_space(self, agent: str) -> Box:
        """The observation space of ``agent`` (the same object on every call)."""
        return self.observation_spaces[self._check_agent(agent)]

    def action_space(self, agent: str) -> Box:
        """The action space of ``agent``: force magnitude and world angle, each in [-1, 1]."""
        return self.action_spaces[self._check_agent(agent)]

    def _check_agent(self, agent: str) -> str:
        if agent not in self._index:
            raise KeyError(f"ParallelFlockEnv: no agent named {agent!r}; the agents are {self.possible_agents}.")
        return agent

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
        """Begin an episode (a new layout); ``seed`` re-seeds the wrapper's key first. ``options`` is unused."""
        if seed is not None:
            self._key = _seed_key(seed)
        self._key, key = jax.random.split(self._key)
        self._state = self._jit_reset(key, self.params)
        self._obs = np.array(self._state.obs, np.float32)
        self.agents = list(self.possible_agents)
        self._trail = [self._positions()] if self.render_mode else []
        return self._split(self._obs), {agent: {} for agent in self.agents}

    def step(self, actions: dict[str, Any]):
        """Apply one action per live agent; returns ``(obs, rewards, terminations, truncations, infos)``."""
        if not self.agents:
            raise RuntimeError("ParallelFlockEnv.step: no episode is running (it ended, or never began); call reset().")
        unknown = sorted(set(actions) - set(self._index))
        missing = [agent for agent in self.agents if agent not in actions]
        if unknown or missing:
            raise ValueError(f"ParallelFlockEnv.step: actions must have one entry per agent in {self.agents}; "
                             f"missing {missing}, unknown {unknown}.")
        action = np.zeros((len(self.possible_agents), self.env.action_size), np.float32)
        for agent in self.agents:
            a = np.asarray(actions[agent], np.float32)
            if a.shape != (self.env.action_size,) or not np.all(np.isfinite(a)):
                raise ValueError(f"ParallelFlockEnv.step: the action of {agent} must be {self.env.action_size} finite "
                                 f"numbers (force, angle; values outside [-1, 1] are clipped to it), got "
                                 f"{actions[agent]!r}.")
            action[self._index[agent]] = a
        self._state, out = self._jit_step(self._state, action, self.params)
        out = jax.device_get(out)
        self._obs = np.array(out.obs, np.float32)
        if self.render_mode:
            self._trail.append(self._positions())
        terminated, truncated = bool(out.terminated), bool(out.truncated)
        obs = self._split(self._obs)
        rewards = {agent: float(out.reward[i]) for agent, i in self._index.items()}
        terminations = dict.fromkeys(self.possible_agents, terminated)
        truncations = dict.fromkeys(self.possible_agents, truncated)
        infos = {agent: self._agent_info(out.info, i) for agent, i in self._index.items()}
        if terminated or truncated:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def _split(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        return {agent: obs[i] for agent, i in self._index.items()}

    def _agent_info(self, info: dict, i: int) -> dict[str, Any]:
        n = len(self.possible_agents)
        out = {}
        for name, value in info.items():
            v = np.asarray(value)
            v = v[i] if v.ndim >= 1 and v.shape[0] == n else v
            out[name] = v.item() if v.ndim == 0 else np.array(v)
        return out

    def state(self) -> np.ndarray:
        """Global state for centralised critics: every agent's observation, concatenated in agent order."""
        if self._obs is None:
            raise RuntimeError("ParallelFlockEnv.state: no episode has begun; call reset() first.")
        return self._obs.reshape(-1).copy()

    def _positions(self) -> np.ndarray:
        return positions(self.env, jax.device_get(self._state.qpos))

    def render(self) -> np.ndarray:
        """The current state as a top-down frame, (480, 480, 3) uint8 (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
            raise RuntimeError("ParallelFlockEnv.render: this env was made with render_mode=None; make it with "
                               "ParallelFlockEnv(..., render_mode='rgb_array') to get frames.")
        if self._state is None:
            raise RuntimeError("ParallelFlockEnv.render: no episode has begun; call reset() first.")
        return render_state(self.env, self._state, trail=np.stack(self._trail))

    def close(self) -> None:
        """Nothing to release: compiled functions are shared with other wrappers."""
