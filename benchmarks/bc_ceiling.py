"""How well can the actor clone the APF? Behaviour cloning alone, and how its episodes fail.

    python -m benchmarks.bc_ceiling                                  # the Learner's input scaling
    python -m benchmarks.bc_ceiling --others-unit 18                 # other agents scaled by half the map

Trains the Learner's actor (the paper's 3 x 64 tanh network, Cartesian force head, the Learner's fixed
input scaling) on the 3,000 standard demonstrations by force-space MSE alone (Adam), seeds vmapped in
one program, and every ``--every`` updates runs fresh noise-free episodes with each seed's actor.
Prints a markdown table: BC loss, success rate, and the failures split into agent-agent collisions
(the episode's last observation has two agents closer than one diameter) and the rest (obstacles,
walls, the map's edge), beside the demonstrator's own split on the same episodes.

This is the diagnostic behind the input scaling in ``training/core/learner.py``: with the other
agents' positions scaled by half the map, the clone collided agent with agent far more often than the
APF does. ``--others-unit`` sets that length (units per network input unit) to compare.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

import mjflock
from mjflock.env import action_from_force, force_vector
from training.apf import apf_policy, preset
from training.core import losses
from training.core.evaluate import rollout_episodes
from training.core.learner import Learner, LearnerConfig
from training.core.networks import init_agents
from training.demos import ensure_demos


def failure_split(env: mjflock.FlockEnv, episodes: dict[str, np.ndarray]) -> dict[str, float]:
    """Success rate and the fractions of episodes ending in an agent-agent collision or another collision."""
    n = env.num_agents
    last = episodes["valid"].sum(axis=1) - 1
    final = episodes["next_obs"][np.arange(last.shape[0]), last]  # (E, n, obs)
    others = final[..., 2:2 * n].reshape(final.shape[0], n, n - 1, 2)
    gap = np.linalg.norm(others, axis=-1).min(axis=(1, 2))
    collision = episodes["collision"].astype(bool)
    agent = collision & (gap < 2.0 * float(np.mean(env.arena.agent_radius)))
    return {"success": float(episodes["success"].mean()), "agent_collision": float(agent.mean()),
            "other_collision": float((collision & ~agent).mean())}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--updates", type=int, default=60_000)
    ap.add_argument("--every", type=int, default=20_000)
    ap.add_argument("--batch", type=int, default=256, help="minibatch per agent")
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--eval-episodes", type=int, default=500)
    ap.add_argument("--others-unit", type=float, default=None,
                    help="length that scales the other agents' relative positions (default: the Learner's)")
    ap.add_argument("--demo-path", default=None)
    args = ap.parse_args()
    for name in ("updates", "every", "batch", "seeds", "eval_episodes"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be at least 1")
    if args.updates % args.every:
        ap.error("--updates must be a multiple of --every")
    if args.others_unit is not None and not args.others_unit > 0:
        ap.error("--others-unit must be a positive length")

    env = mjflock.make("flocking")
    n = env.num_agents
    demos = ensure_demos(env, setting="standard", episodes=3000, seed=0, path=args.demo_path)
    learner = Learner(env, LearnerConfig())
    scale = learner.obs_scale
    if args.others_unit is not None:
        scale = scale.at[2:2 * n].set(1.0 / args.others_unit)
    obs = jnp.asarray(demos.obs) * scale
    target = force_vector(jnp.asarray(demos.action))
    rows = obs.shape[0]
    opt = optax.adam(args.lr)
    actor = learner.actor

    def init(key):
        params = init_agents(actor, key, n, jnp.zeros((env.obs_size,)))
        return params, jax.vmap(opt.init)(params)

    def update(carry, key):
        params, opt_state = carry
        idx = jax.random.randint(key, (args.batch,), 0, rows)
        loss, grad = jax.value_and_grad(
            lambda p: losses.bc_loss(learner._output_scaled(p, obs[idx], learner.form), target[idx]))(params)
        step, opt_state = jax.vmap(opt.update)(grad, opt_state, params)
        return (optax.apply_updates(params, step), opt_state), loss

    @jax.jit
    def chunk(state, key):
        run = lambda s, k: jax.lax.scan(update, s, jax.random.split(k, args.every))  # noqa: E731
        state, loss = jax.vmap(run)(state, jax.random.split(key, args.seeds))
        return state, loss[:, -min(1000, args.every):].mean(axis=1)

    def policy(params, raw_obs):
        return action_from_force(learner._output_scaled(params, raw_obs * scale, learner.form))

    eval_key = jax.random.PRNGKey(99)
    fn, pp = apf_policy(env, preset("standard"))
    apf = failure_split(env, rollout_episodes(env, fn, eval_key, args.eval_episodes, policy_params=pp, trajectories=True))
    dev = jax.devices()[0]
    unit = args.others_unit if args.others_unit is not None else float(1.0 / learner.obs_scale[2])
    print(f"device {dev.platform} {dev.device_kind}; {time.strftime('%Y-%m-%d')}; behaviour cloning of the standard "
          f"demonstrations (success {demos.success_rate:.3f}); minibatch {args.batch}, lr {args.lr}, other agents' "
          f"positions in units of {unit:g}; means of {args.seeds} seed(s) on {args.eval_episodes} fresh episodes\n")
    print("| updates | BC loss | success | agent-agent collisions | other collisions | seconds |")
    print("| ---: | ---: | ---: | ---: | ---: | ---: |")
    print(f"| APF (the demonstrator) | | {apf['success']:.3f} | {apf['agent_collision']:.3f} | "
          f"{apf['other_collision']:.3f} | |")
    state = jax.vmap(init)(jax.random.split(jax.random.PRNGKey(0), args.seeds))
    t0 = time.time()
    for i in range(args.updates // args.every):
        state, loss = chunk(state, jax.random.PRNGKey(1000 + i))
        splits = [failure_split(env, rollout_episodes(env, policy, eval_key, args.eval_episodes, trajectories=True,
                                                      policy_params=jax.tree.map(lambda x, s=s: x[s], state[0])))
                  for s in range(args.seeds)]
        mean = {k: np.mean([s[k] for s in splits]) for k in splits[0]}
        print(f"| {(i + 1) * args.every:,} | {float(loss.mean()):.4f} | {mean['success']:.3f} | "
              f"{mean['agent_collision']:.3f} | {mean['other_collision']:.3f} | {time.time() - t0:.0f} |", flush=True)


if __name__ == "__main__":
    main()
