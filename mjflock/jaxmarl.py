"""JaxMARL's conventions over one mjflock environment: agent names, dicts keyed by agent, pure JAX.

>>> import jax
>>> from mjflock.jaxmarl import JaxMARLFlockEnv
>>> env = JaxMARLFlockEnv("flocking")
>>> key, k_reset, k_act, k_step = jax.random.split(jax.random.PRNGKey(0), 4)
>>> obs, state = env.reset(k_reset)
>>> actions = {a: env.action_space(a).sample(k) for a, k in zip(env.agents, jax.random.split(k_act, env.num_agents))}
>>> obs, state, rewards, dones, infos = env.step(k_step, state, actions)

What a JaxMARL (or gymnax) user writes runs as written: ``reset(key) -> (obs, state)``, ``step(key, state,
actions) -> (obs, state, rewards, dones, infos)`` with a new episode begun (its layout drawn from ``key``) where
``dones["__all__"]``, ``step_env`` for the step without that reset, and ``observation_space(agent)`` /
``action_space(agent)`` as jittable Boxes (:mod:`mjflock.spaces`). No JaxMARL install is needed; JaxMARL's own
wrappers (``jaxmarl.wrappers.baselines.LogWrapper``) take this env as they take theirs.

The flock ends its episodes together, so every agent's done is ``dones["__all__"]``. ``dones`` merges the two ways
an episode ends, as JaxMARL's do; ``infos["terminated"]`` and ``infos["truncated"]`` keep them apart (bootstrap
at truncation). Every leaf of ``infos`` has a leading agent axis, as JaxMARL's baselines expect (they reshape infos
to one value per actor): the environment's per-agent entries (``reward/<term>``, ``force``, ``collided``) as they
are, the flock-wide ones (``success``, ``collision``, ``episode/...``) repeated per agent. The true last observation
of an episode that ended is ``step_env``'s; ``step`` returns the new episode's first.
"""

from __future__ import annotations

import os
from typing import Any

import jax
import jax.numpy as jnp

from mjflock import spaces
from mjflock.arena import Arena
from mjflock.env import FlockEnv, Params, State


class JaxMARLFlockEnv:
    """A JaxMARL-style multi-agent env over a :class:`mjflock.FlockEnv`.

    Args:
        env: a FlockEnv, or what :func:`mjflock.make` takes (an arena name, a path to an MJCF file, an Arena).
        params: task parameters for the env that ``make`` builds (only with an arena: a FlockEnv brings its own).

    The state is the FlockEnv's :class:`mjflock.State`; ``reset`` and ``step`` are pure functions of their arguments
    that call the FlockEnv's compiled entry points (so a call outside any jit compiles only those, shared with every
    other user of the env), and trace whole under an outer ``jit`` or ``vmap`` (a batch of envs:
    ``jax.vmap(env.reset)`` over keys, ``jax.vmap(env.step)`` over keys, states and actions).
    """

    def __init__(self, env: FlockEnv | str | os.PathLike | Arena = "flocking", params: Params | None = None):
        if isinstance(env, FlockEnv):
            if params is not None:
                raise ValueError("JaxMARLFlockEnv: pass params only with an arena; a FlockEnv brings its own "
                                 "(mjflock.make(arena, params)).")
            self.env = env
        else:
            from mjflock import make

            self.env = make(env, params)
        self.params = self.env.default_params
        self.num_agents = self.env.num_agents
        self.agents = [f"agent_{i}" for i in range(self.num_agents)]
        one_obs = spaces.agent_observation_space(self.env.arena, self.params)
        self.observation_spaces = {a: one_obs for a in self.agents}
        self.action_spaces = {a: spaces.agent_action_space() for a in self.agents}

    @property
    def name(self) -> str:
        """``mjflock_<arena>``."""
        return f"mjflock_{self.env.arena.name}"

    @property
    def agent_classes(self) -> dict[str, list[str]]:
        """One class: every agent has the same body, sensors and task."""
        return {"agent": list(self.agents)}

    def observation_space(self, agent: str) -> spaces.Box:
        """The observation space of ``agent``: shape ``(obs_size,)``."""
        return self.observation_spaces[self._check_agent(agent)]

    def action_space(self, agent: str) -> spaces.Box:
        """The action space of ``agent``: force magnitude and world angle, each in [-1, 1]."""
        return self.action_spaces[self._check_agent(agent)]

    def _check_agent(self, agent: str) -> str:
        if agent not in self.observation_spaces:
            raise KeyError(f"JaxMARLFlockEnv: no agent named {agent!r}; the agents are {self.agents}.")
        return agent

    def get_obs(self, state: State) -> dict[str, jax.Array]:
        """Each agent's observation of ``state``, keyed by agent."""
        return {a: state.obs[i] for i, a in enumerate(self.agents)}

    def reset(self, key: jax.Array) -> tuple[dict[str, jax.Array], State]:
        """A new episode, its layout drawn from ``key``: ``(obs, state)``."""
        state = self.env.reset(key)
        return self.get_obs(state), state

    def step(self, key: jax.Array, state: State, actions: dict[str, jax.Array], reset_state: State | None = None
             ) -> tuple[dict, State, dict, dict, dict]:
        """One step of every agent; where the episode ends, the next begins (from ``reset_state`` if given, else
        a layout drawn from ``key``). Returns ``(obs, state, rewards, dones, infos)``."""
        action = self._stack(actions)
        if reset_state is None:
            state, out = self.env.step_autoreset(key, state, action)
        else:
            state, out = self.env.step_autoreset_to(reset_state, state, action)
        return self._split(state, out)

    def step_env(self, key: jax.Array, state: State, actions: dict[str, jax.Array]
                 ) -> tuple[dict, State, dict, dict, dict]:
        """One step without a reset (``key`` is unused: the dynamics are deterministic); an ended episode's state
        and true last observation stay."""
        del key
        state, out = self.env.step(state, self._stack(actions))
        return self._split(state, out)

    def _stack(self, actions: dict[str, Any]) -> jax.Array:
        if not isinstance(actions, dict):
            raise TypeError(f"JaxMARLFlockEnv.step: actions must be a dict keyed by agent ({self.agents}), got "
                            f"{type(actions).__name__}; for an array of shape (num_agents, 2) use FlockEnv.step.")
        missing = [a for a in self.agents if a not in actions]
        unknown = sorted(set(actions) - set(self.agents))
        if missing or unknown:
            raise ValueError(f"JaxMARLFlockEnv.step: actions must have one entry per agent in {self.agents}; "
                             f"missing {missing}, unknown {unknown}.")
        stacked = []
        for a in self.agents:
            x = jnp.asarray(actions[a], jnp.float32)
            if x.shape != (self.env.action_size,):
                raise ValueError(f"JaxMARLFlockEnv.step: the action of {a} must have shape ({self.env.action_size},) "
                                 f"(force, angle), got {x.shape}; under vmap, give each env's action that shape.")
            stacked.append(x)
        return jnp.stack(stacked)

    def _split(self, state: State, out) -> tuple[dict, State, dict, dict, dict]:
        n = self.num_agents
        done = out.terminated | out.truncated
        rewards = {a: out.reward[i] for i, a in enumerate(self.agents)}
        dones = {**dict.fromkeys(self.agents, done), "__all__": done}
        info = {k: v for k, v in out.info.items() if k != "final_obs"}
        info.update(terminated=out.terminated, truncated=out.truncated)
        infos = {k: v if v.shape[:1] == (n,) else jnp.broadcast_to(v, (n, *v.shape)) for k, v in info.items()}
        return self.get_obs(state), state, rewards, dones, infos
