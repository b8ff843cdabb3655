"""One learning run as pure JAX: its state, its networks as the run's form sees them, MADDPG's update and the
pretraining phase on demonstrations (``training/core/interact.py`` acts, steps and evaluates).

Every method in ``training/`` is this learner with a different :class:`Switches` value. The switches
are traced numbers, not Python branches, so runs of different methods batch like seeds: the loop
``jax.vmap``s ``pretrain_chunk`` / ``interact.online_chunk`` over a leading run axis and one program trains a
whole comparison. Each chunk is a ``lax.scan``; the host only logs and checkpoints between chunks.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any, Literal

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from mjflock.env import FlockEnv, Params, action_from_force, force_vector
from training.core import buffer as rb
from training.core import losses, optim
from training.core.networks import (
    Actor,
    Critic,
    cartesian_head,
    init_agents,
    polar_head,
    signed_polar_force,
    signed_polar_of_action,
)

LOSS_METRICS = ("loss/critic", "loss/td", "loss/actor", "loss/pg", "loss/bc", "loss/qfilter_kept")
"""The losses an update reports, each the mean over agents, in the order of :meth:`Learner.update`'s vector."""


def loss_metrics(values: jax.Array) -> dict:
    """The named losses from :meth:`Learner.update`'s vector (or a mean of such vectors)."""
    return {name: values[..., i] for i, name in enumerate(LOSS_METRICS)}


@dataclasses.dataclass(frozen=True)
class LearnerConfig:
    """Hyperparameters shared by every method (paper Table I and Section V.A)."""

    hidden: tuple[int, ...] = (64, 64, 64)
    """Hidden layer sizes of actors and critics (tanh)."""
    lr: float = 1e-3
    """Adam learning rate of actors and critics."""
    gamma: float = 0.95
    tau: float = 0.0004
    """Soft target update rate, applied once per update step."""
    batch_size: int = 32
    """Minibatch M, sampled independently for each agent."""
    pretrain_batch_size: int | None = None
    """Minibatch of the pretraining updates (None: ``batch_size``, as in the paper). Larger minibatches
    clone the demonstrator in fewer sequential updates (``benchmarks/learning_cpu.md``)."""
    buffer_size: int = 300_000
    """Replay capacity (transitions) per run."""
    num_envs: int = 1
    """Environments stepped per iteration in each run (the paper: 1)."""
    updates_per_iteration: int = 1
    """Updates per agent after each iteration (the paper: one per transition)."""
    learning_starts: int = 1_000
    """Transitions in the replay buffer before online updates begin."""
    input_scaling: Literal["fixed", "none"] = "fixed"
    """What the networks see. 'none': raw observations (the paper mentions no normalisation). 'fixed' (ours):
    each group of the observation divided by the length it matters at (``Learner.__init__`` says which and
    why). Buffers keep raw observations either way."""
    action_head: Literal["cartesian", "polar", "polar_signed"] = "cartesian"
    """What the actor outputs and the critic takes. The paper's actors output "the magnitude and angle of the
    force", (magnitude, angle / pi) in [-1, 1]^2 through a tanh, as DDPG bounds its actions, and BC compares
    such outputs; the paper does not say what the magnitude's number means. 'polar': the env's action, whose
    magnitude is ``(m + 1) / 2`` of the largest force, no force at m = -1 (where the tanh is flat).
    'polar_signed': a signed magnitude, ``m`` of the largest force along the angle (against it where m < 0),
    no force at m = 0 (``networks.signed_polar_force`` says why). 'cartesian' (ours): a force on the unit
    disk, which the env's action is made from (``networks.cartesian_head`` says why); the critic and BC see
    forces."""
    critic_action: Literal["output", "force"] = "output"
    """What the critics take of each agent's action: the actor's output (the paper's Q_i(o, a_1..a_n); for the
    polar heads a magnitude and an angle), or 'force': the force that output means (for 'cartesian' the
    same). A probe of why the paper's heads learn slowly or not at all: Q over (magnitude, angle) is flat in
    the angle at no force and jumps at the angle's seam, Q over forces is neither."""
    noise: Literal["gaussian", "ou"] = "gaussian"
    """Exploration noise, added to the actor's output (a polar action or a force, by ``action_head``).
    'gaussian' (ours): independent, std ``noise_start`` decaying linearly to ``noise_end`` over the episodes
    (equal values: a constant std). 'ou': an Ornstein-Uhlenbeck process per env and agent, restarted at
    every episode (Algorithm 1 "initialize[s] a random process N" per episode, DDPG's and MADDPG's wording;
    DDPG's process has theta 0.15, sigma 0.2)."""
    noise_start: float = 0.3
    """'gaussian': std of each component at the first episode, in units of the actor's output (the largest
    force, or the action's range)."""
    noise_end: float = 0.05
    """'gaussian': std after the last training episode, decayed linearly in episodes."""
    ou_theta: float = 0.15
    """'ou': the pull towards zero per step, x <- x - theta x + sigma eps (DDPG's 0.15)."""
    ou_sigma: float = 0.2
    """'ou': the scale of each step's Gaussian increment (DDPG's 0.2)."""
    eval_noise: Literal["none", "exploring"] = "none"
    """Evaluation episodes: 'none' (ours) plays the actor as it is; 'exploring' adds the training noise as
    it is at that point of the schedule (the paper does not say which it did)."""
    alpha_critic: float = 2e-5
    """Weight of ||theta_Q||_2 in the pretraining critic loss."""
    alpha_actor: float = 2.5
    """alpha in beta = alpha / M * sum |Q(o, pi(o))| (or TD3+BC's alpha / mean |Q|)."""
    beta_form: str = "paper"
    """'paper': beta = alpha * mean|Q| scales the BC term; 'td3bc': lambda = alpha / mean|Q| scales the RL term."""
    sample_first: bool = False
    """Draw an iteration's minibatches from the replay buffer as it was before the iteration's transitions
    are stored; they join the minibatches from the next iteration on. The paper's Algorithm 1 stores
    first (off), so a transition can be in the minibatch of its own iteration's update (chance about
    32/size per agent). On, the update needs nothing of the env step, and a GPU can run the two side
    by side (``benchmarks/iteration_latency.py``). A preset's value, the same on every backend: on in
    'tuned', off in 'paper' and 'cpu'."""
    demo_batch: int = 8
    """Demonstration samples added to every online update when ``Switches.online_demo`` is on (MARLwD)."""
    demo_td: bool = True
    """MARLwD: the demonstration samples also join the critic's TD minibatch (Nair et al.); off, they feed
    the Q-filtered BC term alone. Until 2026-12-15 they entered as a loss of their own, as heavy as the
    32 online samples together, and MARLwD ended at 0.740 instead of 0.826 (3 CPU seeds each;
    results/README.md); off, it ends at 0.835."""

    def validate(self) -> LearnerConfig:
        checks = [
            (all(h > 0 for h in self.hidden) and self.hidden, "hidden must list positive layer sizes"),
            (self.lr > 0, "lr must be positive"),
            (0 <= self.gamma < 1, "gamma must lie in [0, 1)"),
            (0 < self.tau <= 1, "tau must lie in (0, 1]"),
            (self.batch_size >= 1, "batch_size must be at least 1"),
            (self.pretrain_batch_size is None or self.pretrain_batch_size >= 1, "pretrain_batch_size must be at least 1"),
            (self.buffer_size >= self.batch_size, "buffer_size must be at least batch_size"),
            (self.num_envs >= 1, "num_envs must be at least 1"),
            (self.updates_per_iteration >= 0, "updates_per_iteration must be >= 0"),
            (self.learning_starts >= 0, "learning_starts must be >= 0"),
            (self.input_scaling in ("fixed", "none"), "input_scaling must be 'fixed' or 'none'"),
            (self.action_head in ("cartesian", "polar", "polar_signed"),
             "action_head must be 'cartesian', 'polar' or 'polar_signed'"),
            (self.critic_action in ("output", "force"), "critic_action must be 'output' or 'force'"),
            (self.noise in ("gaussian", "ou"), "noise must be 'gaussian' or 'ou'"),
            (self.noise_start >= 0 and self.noise_end >= 0, "noise_start and noise_end must be >= 0"),
            (0 <= self.ou_theta <= 1 and self.ou_sigma >= 0, "ou_theta must lie in [0, 1] and ou_sigma be >= 0"),
            (self.eval_noise in ("none", "exploring"), "eval_noise must be 'none' or 'exploring'"),
            (self.alpha_critic >= 0 and self.alpha_actor >= 0, "alpha_critic and alpha_actor must be >= 0"),
            (self.beta_form in ("paper", "td3bc"), "beta_form must be 'paper' or 'td3bc'"),
            (self.demo_batch >= 1, "demo_batch must be at least 1"),
        ]
        for ok, msg in checks:
            if not ok:
                raise ValueError(f"invalid learner config (the --learner.* options): {msg}.")
        return self


@struct.dataclass
class Switches:
    """Which loss terms a method uses, as traced numbers (0 or 1) so that methods batch like seeds."""

    pretrain: float = 0.0
    """1: the pretraining phase updates this run; 0: its networks wait untouched."""
    pretrain_critic: float = 1.0
    """Weight of the TD loss while pretraining (0: the critic is not pretrained)."""
    pretrain_l2: float = 1.0
    """Weight of alpha_critic * ||theta_Q||_2 while pretraining (PwD's overfitting guard)."""
    pretrain_rl: float = 1.0
    """Weight of -Q(o, pi(o)) in the actor's pretraining loss."""
    pretrain_bc: float = 1.0
    """Weight of beta * BC in the actor's pretraining loss."""
    online_demo: float = 0.0
    """1: every online update also learns from demonstrations with a Q-filtered BC term (MARLwD)."""


@dataclasses.dataclass(frozen=True)
class ProbeConfig:
    """Diagnostics of how pretrained policies fare online: not part of any method (all off in every preset)."""

    critic_warmup: int = 0
    """Online updates, counted from the first, that train only the critics: the actors, and their targets, stay as
    pretraining left them until the critics have met the online phase's own transitions (``docs/results.md``)."""
    online_fresh_optimizer: bool = False
    """Start Adam afresh (moments and step count zero) for the online phase, instead of carrying over the state
    pretraining left."""

    def validate(self) -> ProbeConfig:
        if self.critic_warmup < 0:
            raise ValueError("invalid probe (the --probe.* options): critic_warmup must be >= 0.")
        return self


FORM_FIELDS = ("input_scaling", "action_head", "critic_action", "noise", "noise_start", "noise_end", "ou_theta", "ou_sigma",
               "eval_noise", "learning_starts")
"""The :class:`LearnerConfig` fields a run carries as traced numbers (:class:`Form`): runs that differ in them
train side by side in one program (``RunConfig.sweep``)."""


@struct.dataclass
class Form:
    """A run's choices where the paper is silent or where we chose otherwise, as traced numbers.

    Made from a :class:`LearnerConfig` by :meth:`of`; like :class:`Switches`, they batch like seeds, so a
    program can train, say, MADDPG with and without input scaling side by side.
    """

    scaled: Any
    """1: ``input_scaling`` 'fixed'; 0: raw inputs."""
    polar: Any
    """1: ``action_head`` 'polar' (the env's action); 0: another head."""
    signed: Any
    """1: ``action_head`` 'polar_signed' (a signed magnitude and an angle); 0: another head."""
    critic_force: Any
    """1: ``critic_action`` 'force'; 0: the actor's output."""
    ou: Any
    """1: ``noise`` 'ou'; 0: Gaussian."""
    noise_start: Any
    noise_delta: Any
    """``noise_end - noise_start``, computed in double precision before it is traced."""
    ou_theta: Any
    ou_sigma: Any
    eval_noise: Any
    """1: ``eval_noise`` 'exploring'."""
    learning_starts: Any

    @classmethod
    def of(cls, cfg: LearnerConfig) -> Form:
        """The form of ``cfg``, as Python numbers (``jax.tree.map(jnp.stack, ...)`` batches several)."""
        return cls(scaled=float(cfg.input_scaling == "fixed"), polar=float(cfg.action_head == "polar"),
                   signed=float(cfg.action_head == "polar_signed"), critic_force=float(cfg.critic_action == "force"),
                   ou=float(cfg.noise == "ou"), noise_start=cfg.noise_start, noise_delta=cfg.noise_end - cfg.noise_start,
                   ou_theta=cfg.ou_theta, ou_sigma=cfg.ou_sigma, eval_noise=float(cfg.eval_noise == "exploring"),
                   learning_starts=int(cfg.learning_starts))


@struct.dataclass
class Weights:
    """A phase's loss weights (traced numbers; :meth:`Learner.weights` makes them)."""

    critic: Any
    l2: Any
    """The L2 term's weight, or None where the phase has no L2 term (online): then it is not computed at
    all. A zero weight would still cost its sum of squares per parameter array every update, a kernel each
    on a GPU, since XLA keeps ``0 * x`` for floats."""
    rl: Any
    bc: Any
    qfilter: Any
    demo: Any


@struct.dataclass
class Nets:
    """Everything an update changes: networks, targets, optimiser states."""

    actor: Any
    critic: Any
    target_actor: Any
    target_critic: Any
    actor_opt: Any
    critic_opt: Any
    updates: jax.Array


@struct.dataclass
class TrainState:
    nets: Nets
    buffer: rb.BufferState
    env_state: Any
    explore: jax.Array
    """The Ornstein-Uhlenbeck noise of every env's agents (num_envs, n, 2), zero at each episode's start."""
    key: jax.Array
    switches: Switches
    form: Form
    pretrain_steps: jax.Array
    iterations: jax.Array
    episodes: jax.Array
    env_steps: jax.Array


def is_static(flag) -> bool:
    """Whether a :class:`Form` value is a Python number (one form for the whole program) rather than traced."""
    return isinstance(flag, int | float | bool)


def pick(flag, if_on: Callable[[], Any], if_off: Callable[[], Any]):
    """``if_on()`` where ``flag`` > 0, else ``if_off()``: a select when ``flag`` is traced; only the side that
    applies when it is a Python number, so that a program of one form is the program it was before forms
    were traced (the same kernels, the same rounding)."""
    if is_static(flag):
        return if_on() if flag > 0 else if_off()
    return jnp.where(flag > 0, if_on(), if_off())


class Learner:
    """Pure functions of one run. Build once per (env, config); ``jax.vmap`` them over runs."""

    def __init__(self, env: FlockEnv, config: LearnerConfig, params: Params | None = None, traced_form: bool = False,
                 probe: ProbeConfig | None = None):
        self.env = env
        self.cfg = config.validate()
        self.probe = (ProbeConfig() if probe is None else probe).validate()
        self.params = env.default_params if params is None else params
        self.n = env.num_agents
        self.actor = Actor(tuple(config.hidden), env.action_size)
        self.critic = Critic(tuple(config.hidden))
        self.opt = optim.init(config.lr)  # the state's maker; optim.step makes the steps
        self.beta_form = 1 if config.beta_form == "td3bc" else 0
        self.form = Form.of(config)
        """The :class:`Form` of ``config``, as Python numbers."""
        self.traced_form = traced_form
        """Whether the chunks read each run's form from its state (``TrainState.form``, so that runs of several
        forms train in one program: ``RunConfig.sweep``) or take ``form`` for every run (a program of one form,
        compiled as it was before forms existed)."""
        o, n = env.obs_size, env.num_agents
        # Fixed input scaling (``input_scaling='fixed'``, ours; the paper is silent), each group by the length
        # it matters at: the target's relative position by half the map, the rangefinders by their range,
        # velocities by the speed cap, and, for the actors, the other agents' relative positions by one agent
        # diameter (contact is at 1 in these units, the APF's separation at about 4). Scaled by half
        # the map, as the target is, those gaps reached the actor as inputs of about 0.02, and cloning
        # the APF collided agent with agent in about 40% of episodes (the APF: 2%): PwD's pretraining
        # reached 0.41 success, 0.73 with the diameter. The critics, which see every agent's
        # observation, keep half the map for the other agents (``critic_ratio``): with the diameter
        # there too, the CPU default's online phase ended at 0.75 instead of 0.85 (one seed each;
        # ``benchmarks/learning_cpu.md``, ``benchmarks/bc_ceiling.py``). Buffers keep raw observations.
        half = env.arena.map_size / 2
        diameter = 2.0 * float(np.mean(env.arena.agent_radius))
        self.obs_scale = jnp.concatenate([
            jnp.full((2,), 1.0 / half), jnp.full((2 * (n - 1),), 1.0 / diameter),
            jnp.full((env.num_rays,), 1.0 / env.arena.ray_range), jnp.full((2,), 1.0 / float(self.params.speed_max)),
        ])
        self.critic_ratio = jnp.ones((o,)).at[2:2 * n].set(diameter / half)
        self.example = rb.Transition(
            obs=jnp.zeros((n, o)), action=jnp.zeros((n, 2)), reward=jnp.zeros((n,)),
            next_obs=jnp.zeros((n, o)), terminated=jnp.zeros((), bool), truncated=jnp.zeros((), bool),
        )

    # ---------------------------------------------------------------- networks
    # The actor's output ``u`` is what its head makes of the network: a force on the unit disk ('cartesian')
    # or the env's polar action ('polar'). Noise is added to ``u``, BC compares ``u``s, the critic takes them.
    # Each choice is a select on the run's traced Form: both sides are computed, one is kept (cheap at two
    # numbers per agent), so runs of either kind batch in one program.
    def scale(self, obs, form: Form):
        """Raw joint observations (..., n, obs) as the actors see them (``input_scaling``)."""
        return pick(form.scaled, lambda: obs * self.obs_scale, lambda: obs)

    def output(self, actor_params, obs, form: Form):
        """The actors' outputs ``u`` (..., n, 2) from raw joint observations (..., n, obs)."""
        return self._output_scaled(actor_params, self.scale(obs, form), form)

    def act(self, actor_params, obs, form: Form | None = None):
        """Deterministic joint action (..., n, 2) from raw joint observations (..., n, obs); ``form``: the config's."""
        form = self.form if form is None else form
        return self.action_of(self.output(actor_params, obs, form), form)

    def _output_scaled(self, actor_params, obs, form: Form):
        """Joint outputs ``u`` (..., n, 2) from scaled joint observations: what the losses and critics use."""
        y = jax.vmap(self.actor.apply)(actor_params, jnp.moveaxis(obs, -2, 0))
        return self._head(jnp.moveaxis(y, 0, -2), form)

    @staticmethod
    def _head(y, form: Form):
        return pick(form.polar + form.signed, lambda: polar_head(y), lambda: cartesian_head(y))

    @staticmethod
    def action_of(u, form: Form):
        """The env's action from actor outputs ``u`` (noise added or not): ``u`` clipped ('polar'), or the
        action of the force ``u`` means ('polar_signed': a signed magnitude and an angle; else a force)."""
        return pick(form.polar, lambda: jnp.clip(u, -1.0, 1.0), lambda: action_from_force(Learner._force_of_vector(u, form)))

    @staticmethod
    def output_of(action, form: Form):
        """What an env action is in the actors' output space: itself ('polar'), its magnitude and angle
        ('polar_signed', the magnitude >= 0), or the force it means."""
        return pick(form.polar, lambda: action,
                    lambda: pick(form.signed, lambda: signed_polar_of_action(action), lambda: force_vector(action)))

    def _q(self, critic_params, obs, u, form: Form):
        """Q_i from actor-scaled joint observations (the critic rescales the other agents' positions)."""
        u = pick(form.critic_force, lambda: self.force_of(u, form), lambda: u)
        return self.critic.apply(critic_params, pick(form.scaled, lambda: obs * self.critic_ratio, lambda: obs), u)

    @staticmethod
    def force_of(u, form: Form):
        """The force (..., 2) that actor outputs ``u`` mean, in units of the largest force."""
        return pick(form.polar, lambda: force_vector(jnp.clip(u, -1.0, 1.0)), lambda: Learner._force_of_vector(u, form))

    @staticmethod
    def _force_of_vector(u, form: Form):
        """The force that outputs of a head other than 'polar' mean: a signed magnitude and an angle's, or ``u``."""
        return pick(form.signed, lambda: signed_polar_force(u), lambda: u)

    def _with_action(self, action, i, a_i):
        """``action`` (M, n, 2) with agent i's replaced by ``a_i`` (M, 2): ``action.at[:, i].set(a_i)`` as a select.

        The same numbers; written as an update of a slice, it cost a GPU iteration a copy of the minibatch's
        actions and a kernel to write into it (131 kernels against 129, ``benchmarks/gpu_kernels.py``).
        """
        return jnp.where((jnp.arange(self.n) == i)[:, None], a_i[:, None], action)

    def _scaled(self, batch: rb.Transition, form: Form) -> rb.Transition:
        """A sampled batch as the networks see it: scaled observations, actions in the actors' output space."""
        return batch.replace(obs=self.scale(batch.obs, form), next_obs=self.scale(batch.next_obs, form),
                             action=self.output_of(batch.action, form))

    def form_of(self, ts: TrainState) -> Form:
        """The form the chunks train ``ts`` with: its own if forms are traced, else the config's."""
        return ts.form if self.traced_form else self.form

    def policy_fn(self, actor_params, form: Form | None = None):
        """``obs -> action``: the noise-free actors (``form``: the config's unless given)."""
        return lambda obs: self.act(actor_params, obs, form)

    # ---------------------------------------------------------------- state
    def init(self, key: jax.Array, switches: Switches, form: Form | None = None) -> TrainState:
        """A fresh run: random networks, empty buffer, ``num_envs`` first states (``form``: the config's)."""
        k_actor, k_critic, k_env, key = jax.random.split(key, 4)
        n, o = self.n, self.env.obs_size
        actor = init_agents(self.actor, k_actor, n, jnp.zeros((o,)))
        critic = init_agents(self.critic, k_critic, n, jnp.zeros((n, o)), jnp.zeros((n, 2)))
        vinit = jax.vmap(self.opt.init)
        nets = Nets(actor=actor, critic=critic, target_actor=actor, target_critic=critic,
                    actor_opt=vinit(actor), critic_opt=vinit(critic), updates=jnp.int32(0))
        return TrainState(
            nets=nets,
            buffer=rb.init(self.example, self.cfg.buffer_size),
            env_state=self.env.reset_batch(k_env, self.cfg.num_envs, self.params),
            explore=jnp.zeros((self.cfg.num_envs, n, 2)),
            key=key, switches=switches, form=self.form if form is None else form,
            pretrain_steps=jnp.int32(0), iterations=jnp.int32(0),
            episodes=jnp.int32(0), env_steps=jnp.int32(0),
        )

    # ---------------------------------------------------------------- update
    def _agent_losses(self, i, actor_i, critic_i, batch, bc_batch, target_actor, target_critic_i, w, form):
        """Actor and critic losses of agent i on its own minibatch (batch leaves: (M, n, ...)).

        ``bc_batch`` is None when the BC term clones ``batch`` itself (pretraining); otherwise it is a
        separate demonstration minibatch that also joins the TD loss (MARLwD, unless ``demo_td`` is off).
        """
        c = self.cfg

        def q(p, obs, u):
            return self._q(p, obs, u, form)

        def target(b):
            q_next = q(target_critic_i, b.next_obs, self._output_scaled(target_actor, b.next_obs, form))
            return losses.td_target(b.reward[:, i], b.terminated, q_next, c.gamma)

        y = target(batch)
        bc_y = None if bc_batch is None else target(bc_batch)

        def critic_loss(p):
            qv = q(p, batch.obs, batch.action)
            td = losses.critic_td_loss(qv, y)
            if bc_batch is not None:  # the demonstrations join the minibatch (losses.pooled_td_loss)
                td_loss = losses.pooled_td_loss(qv, y, q(p, bc_batch.obs, bc_batch.action), bc_y, w.demo)
            else:
                td_loss = td
            if w.l2 is None:
                return w.critic * td_loss, td
            return w.critic * td_loss + w.l2 * c.alpha_critic * losses.l2_norm(p), td

        def actor_i_out(p, obs):
            return self._head(self.actor.apply(p, obs), form)

        def actor_loss(p):
            a_i = actor_i_out(p, batch.obs[:, i])
            q_pi = q(critic_i, batch.obs, self._with_action(batch.action, i, a_i))
            w_rl, w_bc = losses.bc_scale(q_pi, c.alpha_actor, self.beta_form)
            if bc_batch is None:
                bc_a, keep = a_i, jnp.ones_like(q_pi)
                bc_target = batch.action[:, i]
            else:
                bc_a = actor_i_out(p, bc_batch.obs[:, i])
                q_demo = q(critic_i, bc_batch.obs, bc_batch.action)
                q_bc_pi = q(critic_i, bc_batch.obs, self._with_action(bc_batch.action, i, bc_a))
                keep = jnp.where(w.qfilter > 0, losses.q_filter(q_demo, q_bc_pi), 1.0)
                bc_target = bc_batch.action[:, i]
            # BC compares outputs: forces for the Cartesian head (the env's polar actions wrap at +-pi, where
            # two actions that push the same way lie 2 apart), the actions themselves for the paper's.
            bc = losses.bc_loss(bc_a, bc_target, keep)
            pg = losses.policy_loss(q_pi)
            return w.rl * w_rl * pg + w.bc * w_bc * bc, (pg, bc, jnp.mean(keep))

        (lc, td), gc = jax.value_and_grad(critic_loss, has_aux=True)(critic_i)
        (la, (pg, bc, kept)), ga = jax.value_and_grad(actor_loss, has_aux=True)(actor_i)
        return ga, gc, jnp.stack([lc, td, la, pg, bc, kept])  # in the order of LOSS_METRICS

    def minibatch_bits(self, key, demos: bool, size: int | None = None, lead: tuple[int, ...] = ()):
        """The random bits of every agent's minibatch (and of a demonstration one if ``demos``), for :meth:`gather`."""
        k_b, k_d = jax.random.split(key)
        bits = jax.random.bits(k_b, lead + (self.n, size or self.cfg.batch_size), jnp.uint32)
        return bits, jax.random.bits(k_d, lead + (self.n, self.cfg.demo_batch), jnp.uint32) if demos else None

    def gather(self, source: rb.BufferState, bc_source: rb.BufferState | None, bits, demo_bits, form: Form,
               appended: rb.Transition | None = None):
        """Every agent's own minibatch (leaves (n, M, ...)) from bits drawn beforehand (:meth:`minibatch_bits`),
        uniform over the rows and as the networks see it; and a demonstration one if ``bc_source``.

        ``appended``: transitions to sample as if already added to ``source`` (:func:`buffer.gather_appended`).
        """
        if appended is None:
            rows = rb.gather(source, rb.indices(bits, source.size))
        else:
            rows = rb.gather_appended(source, appended, rb.indices(bits, rb.appended_size(source, appended)))
        batch = self._scaled(rows, form)
        if bc_source is None:
            return batch, None
        return batch, self._scaled(rb.gather(bc_source, rb.indices(demo_bits, bc_source.size)), form)

    def update(self, nets: Nets, batch: rb.Transition, bc_batch: rb.Transition | None, w: Weights, form: Form,
               keep=True, actor_keep=None):
        """One update of every agent's actor and critic, each on its own minibatch, then soft targets.

        Returns the new networks and the agents' mean losses, one vector in the order of ``LOSS_METRICS``
        (:func:`loss_metrics` names them).

        ``bc_batch`` None: the BC term clones the minibatch itself (pretraining). Otherwise it is a
        demonstration minibatch (MARLwD's online phase). Batches come from :meth:`gather`.
        ``keep`` (a traced bool): where false, the networks come back unchanged (``optim`` says why the
        step selects its own results rather than this method selecting between old and new networks).
        ``actor_keep`` (None: ``keep``): the same for the actor and its target alone (``probe.critic_warmup``).
        """
        ga, gc, per_agent = jax.vmap(self._agent_losses, in_axes=(0, 0, 0, 0, 0, None, 0, None, None))(
            jnp.arange(self.n), nets.actor, nets.critic, batch, bc_batch, nets.target_actor, nets.target_critic, w,
            form)
        keep = jnp.asarray(keep, bool)
        actor_keep = keep if actor_keep is None else jnp.asarray(actor_keep, bool)
        step = jax.vmap(functools.partial(optim.step, lr=self.cfg.lr), in_axes=(0, 0, 0, None))
        actor, actor_opt = step(ga, nets.actor_opt, nets.actor, actor_keep)
        critic, critic_opt = step(gc, nets.critic_opt, nets.critic, keep)
        tau = self.cfg.tau
        new = Nets(actor=actor, critic=critic, actor_opt=actor_opt, critic_opt=critic_opt,
                   target_actor=optim.soft_update(nets.target_actor, actor, actor_keep, tau),
                   target_critic=optim.soft_update(nets.target_critic, critic, keep, tau),
                   updates=nets.updates + keep.astype(jnp.int32))
        return new, jnp.mean(per_agent, axis=0)

    # ---------------------------------------------------------------- phases
    @staticmethod
    def weights(s: Switches, phase: str, demo_td: bool = True) -> Weights:
        """Loss weights of a phase: the L2 term and the plain BC term exist only in pretraining.

        ``demo_td`` (``LearnerConfig.demo_td``): whether MARLwD's demonstration samples enter the TD loss.
        """
        if phase == "pretrain":
            return Weights(critic=s.pretrain_critic, l2=s.pretrain_l2, rl=s.pretrain_rl, bc=s.pretrain_bc,
                           qfilter=0.0, demo=0.0)
        return Weights(critic=1.0, l2=None, rl=1.0, bc=s.online_demo, qfilter=1.0,
                       demo=s.online_demo * (1.0 if demo_td else 0.0))

    def pretrain_chunk(self, ts: TrainState, demos: rb.BufferState, steps: int):
        """``steps`` pretraining updates on the demonstrations (Algorithm 1, first loop)."""
        s, form = ts.switches, self.form_of(ts)
        w = self.weights(s, "pretrain")

        on = s.pretrain > 0
        # The minibatches' random bits for the whole chunk, drawn at once (as in online_chunk): a key
        # split and a draw per update would be a chain of random-number kernels through the loop.
        key, k_chunk = jax.random.split(ts.key)
        bits = self.minibatch_bits(k_chunk, False, self.cfg.pretrain_batch_size, (steps,))[0]

        def body(carry, b):
            nets, total = carry
            nets, losses_ = self.update(nets, *self.gather(demos, None, b, None, form), w, form, on)
            return (nets, total + losses_), None

        (nets, total), _ = jax.lax.scan(body, (ts.nets, jnp.zeros(len(LOSS_METRICS))), bits)
        ts = ts.replace(key=key, nets=nets, pretrain_steps=ts.pretrain_steps + steps * on.astype(jnp.int32))
        return ts, loss_metrics(total / steps)

    def start_online(self, ts: TrainState) -> TrainState:
        """The state the online phase starts from: pretraining's, with Adam's state zeroed if asked
        (``probe.online_fresh_optimizer``).

        Zeros are ``optax.adam``'s initial state (count, mu, nu), so the first online step is Adam's first.
        """
        if not self.probe.online_fresh_optimizer:
            return ts
        nets = ts.nets
        return ts.replace(nets=nets.replace(actor_opt=jax.tree.map(jnp.zeros_like, nets.actor_opt),
                                            critic_opt=jax.tree.map(jnp.zeros_like, nets.critic_opt)))

    def updates(self, nets: Nets, batches, w: Weights, form: Form, learn, pretrain_steps):
        """One update per minibatch of ``batches`` (leading axis: ``updates_per_iteration``), kept only where ``learn``.

        A run that does not learn yet computes its updates and drops them (a select, not a branch: on a
        GPU a branch, or a loop with a traced trip count, waits for the device once per iteration).
        ``pretrain_steps``: the run's pretraining updates, which ``nets.updates`` counts too; the online
        updates after them count towards ``probe.critic_warmup``.
        """
        k, warmup = self.cfg.updates_per_iteration, self.probe.critic_warmup

        def one(nets, b):
            # Static: without a warm-up the actors learn where the critics do, and the program is the one it was.
            actor_keep = None if warmup == 0 else learn & (nets.updates - pretrain_steps >= warmup)
            return self.update(nets, *b, w, form, learn, actor_keep)

        if k == 0:  # ``batches`` holds one unused minibatch
            return nets, jnp.zeros(len(LOSS_METRICS))
        if k == 1:
            return one(nets, jax.tree.map(lambda x: x[0], batches))
        nets, met = jax.lax.scan(one, nets, batches)
        return nets, jnp.mean(met, axis=0)
