"""Other simulators' flocking tasks, timed the way ``env_throughput`` times mjflock, for side-by-side rows.

VMAS (Bettini et al., 2022: a vectorised 2D multi-agent simulator in PyTorch) ships a ``flocking`` scenario: agents
with lidar around a scripted target among round obstacles. It is timed here with the same number of agents and
obstacles as the arena it stands beside, random actions in the scenario's range (``get_random_actions``), stepping
only: VMAS has no batched auto-reset (its ``reset_at`` resets one env from Python), so its rows do no resets while
mjflock's do. Observations and rewards are computed at every step, as ``Environment.step`` always does.

Imported only when asked for (``--peer vmas``): ``torch`` and ``vmas`` are not dependencies of mjflock.
"""

from __future__ import annotations

import time
from importlib import metadata

PEERS = ("vmas",)


def _need(module: str):
    try:
        return __import__(module)
    except ImportError:
        raise SystemExit(f"error: --peer vmas needs the '{module}' package, which is not importable here; install it "
                         "with `pip install vmas==1.5.2` (which brings torch), or leave --peer out.") from None


def vmas_flocking(batches, agents: int, obstacles: int, timer, steps: int, log=lambda msg: None) -> dict:
    """VMAS's ``flocking`` at each batch size: ``timer(run, num_envs, make_s=...)`` times ``run`` (``steps`` steps
    with random actions, waited for) and returns the batch size's numbers (``env_throughput.numbers``). Runs on CUDA
    where torch sees a GPU."""
    torch = _need("torch")
    vmas = _need("vmas")
    device = "cuda" if torch.cuda.is_available() else "cpu"
    sync = torch.cuda.synchronize if device == "cuda" else (lambda: None)
    points = []
    for num_envs in batches:
        t0 = time.perf_counter()
        env = vmas.make_env("flocking", num_envs=num_envs, device=device, continuous_actions=True, seed=0,
                            n_agents=agents, n_obstacles=obstacles)
        env.reset()
        make_s = time.perf_counter() - t0

        def run(env=env):
            total = 0.0
            for _ in range(steps):
                _, rewards, _, _ = env.step(env.get_random_actions())
                total = total + rewards[0].sum()  # read every step's rewards, as a learner would
            sync()

        points.append(timer(run, num_envs, make_s=make_s))
        log(f"VMAS {num_envs:>7} envs: {points[-1]['steps_per_s']:,.0f} env steps/s")
    return dict(name="vmas", scenario="flocking", agents=agents, obstacles=obstacles, torch_device=device,
                versions=dict(vmas=metadata.version("vmas"), torch=torch.__version__), points=points)


def run(peer: str, batches, agents: int, obstacles: int, timer, steps: int, log) -> dict:
    if peer != "vmas":
        raise SystemExit(f"error: --peer {peer!r} is not one of {', '.join(PEERS)}.")
    return vmas_flocking(batches, agents, obstacles, timer, steps, log)
