"""Time one MaxEnt likelihood gradient against one MCE IRL iteration of ``imitation`` (the peer).

Both run the same work on the same gridworld: H = 50 soft Bellman backups, the forward pass of
state(-action) visitations under the soft-optimal policy, and the gradient. Ours is
``MaxEntLikelihood(...)(reward).backward()`` (sparse T, action-major layout); imitation's is
``mce_occupancy_measures`` (dense numpy T), the core of ``MCEIRL._train_step``.

imitation pins gymnasium 0.29 while torch_mapirl needs gymnasium 1.x, so the peer runs in its own
virtual environment, in a subprocess of this same run, on the same arrays::

    python3 -m venv /tmp/imit && /tmp/imit/bin/pip install torch==2.13.0 imitation
    python benchmarks/maxent_vs_imitation.py --imitation-python /tmp/imit/bin/python
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import tempfile

import _harness  # noqa: F401  (puts the paper's harness, mapirl_paper, on the path)
import numpy as np
import torch
from _timing import best_time

import torch_mapirl as mi
from mapirl_paper import make_problem

PEER = r"""
import json, sys, time
import numpy as np
from imitation.algorithms.mce_irl import mce_occupancy_measures

class Model:  # the attributes mce_occupancy_measures reads (TabularModelPOMDP duck type)
    pass

data = np.load(sys.argv[1])
env = Model()
env.transition_matrix = data["T"]
env.state_dim, env.action_dim = env.transition_matrix.shape[:2]
env.horizon = int(data["horizon"])
env.initial_state_dist = data["initial"]
env.reward_matrix = data["reward"]
gamma = float(data["gamma"])
mce_occupancy_measures(env, reward=env.reward_matrix, discount=gamma)
times = []
for _ in range(int(sys.argv[2])):
    start = time.perf_counter()
    mce_occupancy_measures(env, reward=env.reward_matrix, discount=gamma)
    times.append(time.perf_counter() - start)
print(json.dumps({"ms": 1e3 * min(times)}))
"""


def ours_ms(problem, repeats: int) -> float:
    """Best milliseconds for one MaxEnt log-likelihood value and gradient."""
    likelihood = mi.MaxEntLikelihood(problem.mdp, problem.demonstrations)
    model = mi.LinearReward(problem.mdp, problem.true_weight)

    def once():
        model.weight.grad = None
        likelihood(model()).backward()

    return 1e3 * best_time(once, repeats)


def peer_ms(problem, python: str, repeats: int) -> float:
    """Milliseconds per MCE IRL iteration of ``imitation``, timed in a subprocess with ``python``."""
    mdp = problem.mdp
    with tempfile.TemporaryDirectory() as folder:
        path = os.path.join(folder, "mdp.npz")
        np.savez(
            path,
            T=mdp.dense_transitions().numpy(),
            initial=mdp.initial.numpy(),
            reward=problem.true_reward.numpy(),
            horizon=int(problem.demonstrations.lengths.max()),
            gamma=mdp.discount,
        )
        env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
        out = subprocess.run(
            [python, "-c", PEER, path, str(repeats)], capture_output=True, text=True, check=True, env=env
        )
    return json.loads(out.stdout.strip().splitlines()[-1])["ms"]


def main() -> None:
    """Time both on the 24×24 and 32×32 gridworlds and print a Markdown table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--imitation-python", default=os.environ.get("IMITATION_PYTHON", "/tmp/imit/bin/python"))
    parser.add_argument("--repeats", type=int, default=30)
    args = parser.parse_args()
    torch.set_num_threads(1)
    ours_ms(make_problem("gridworld", size=8, block=4, seed=0), 3)  # first-call costs (imports, kernels)
    print("| grid | ours: MaxEnt value + gradient (ms) | imitation: MCE IRL iteration (ms) | speed-up |")
    print("|---|---|---|---|")
    for size in (24, 32):
        problem = make_problem("gridworld", size=size, block=4, seed=0)
        ours = ours_ms(problem, args.repeats)
        peer = peer_ms(problem, args.imitation_python, args.repeats)
        print(f"| {size}x{size} | {ours:.2f} | {peer:.1f} | {peer / ours:.1f}× |", flush=True)


if __name__ == "__main__":
    main()
