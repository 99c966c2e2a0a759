"""Benchmark the MDP solvers on the paper's gridworld, against plain scipy primitives.

Measures, single-threaded, through the library's public API:

* policy iteration from a cold start (action 0 everywhere), dense LU vs sparse LU;
* a warm-started re-solve after a small reward change;
* one value-iteration sweep (µs), dense vs int32 CSR, and value iteration to convergence;

and, in the same run, the same operations written with plain scipy primitives (CSR row
selection, ``splu`` with its defaults, ``csr @ v``), so that the ratios are measured on one
machine at one time. Run::

    python benchmarks/solvers.py            # 24, 32, 100 and 316 (≈10^5 states; ~1 min)
    python benchmarks/solvers.py --quick    # 24 and 32 only

Results go to stdout as a markdown table and to ``benchmarks/results/solvers.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
import warnings

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla
import torch
from _timing import best_time

import torch_mapirl as mi
from torch_mapirl import envs

DENSE_LIMIT = 32  # dense (S, A, S) transitions above 32×32 need > 1 GB


def plain_policy_iteration(T: sp.csr_matrix, reward: np.ndarray, gamma: float, policy=None):
    """Textbook policy iteration on scipy: row selection, default ``splu``, greedy improvement."""
    S = T.shape[1]
    A = T.shape[0] // S
    states = np.arange(S)
    identity = sp.identity(S, format="csc")
    policy = np.zeros(S, dtype=np.int64) if policy is None else policy.copy()
    sa_reward = np.tile(reward, A)
    for iteration in range(1, 1000):
        system = (identity - gamma * T[policy * S + states]).tocsc()
        values = sla.splu(system).solve(reward)
        q = (sa_reward + gamma * (T @ values)).reshape(A, S)
        best = q.max(0)
        keep = q[policy, states] >= best - 1e-9 * max(1.0, np.abs(best).max())
        improved = np.where(keep, policy, q.argmax(0))
        if np.array_equal(improved, policy):
            return values, policy, iteration
        policy = improved
    raise RuntimeError("plain policy iteration did not converge")


def plain_sweep(T: sp.csr_matrix, sa_reward: np.ndarray, gamma: float, values: np.ndarray) -> np.ndarray:
    """One Bellman sweep with a scipy CSR mat-vec."""
    S = values.shape[0]
    return (sa_reward + gamma * (T @ values)).reshape(-1, S).max(0)


def sweep_time(mdp, reward, sweeps: int) -> float:
    """Seconds per value-iteration sweep through ``mi.mdp.value_iteration`` (capped, no convergence)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", mi.errors.ConvergenceWarning)
        return best_time(lambda: mi.mdp.value_iteration(mdp, reward, max_iterations=sweeps), 3) / sweeps


def bench_size(size: int, seed: int) -> dict:
    """Time the library's solvers and their plain scipy counterparts on one gridworld; returns its row."""
    mdp = envs.gridworld_mdp(size, 4)
    weight = envs.sample_gridworld_weights(mdp.num_features, torch.Generator().manual_seed(seed))
    reward = mdp.linear_reward(weight)
    nudged = reward + 1e-3 * torch.randn(reward.shape, generator=torch.Generator().manual_seed(seed + 1))
    big = size > 100
    repeats = 1 if big else (3 if size > 32 else 10)
    row: dict = {"size": size, "states": mdp.num_states}

    matrix = mdp.transition_matrix
    T = sp.csr_matrix(
        (matrix.values().numpy(), matrix.col_indices().numpy(), matrix.crow_indices().numpy()),
        shape=tuple(matrix.shape),
    )
    r = reward.numpy()

    start = time.perf_counter()
    cold = mi.mdp.policy_iteration(mdp, reward)  # includes the one-time ordering of this MDP
    row["pi_first_call_s"] = time.perf_counter() - start
    row["pi_iterations"] = cold.iterations
    row["pi_sparse_s"] = best_time(lambda: mi.mdp.policy_iteration(mdp, reward), repeats)
    row["pi_warm_s"] = best_time(lambda: mi.mdp.policy_iteration(mdp, nudged, initial_policy=cold.policy), repeats)
    row["plain_pi_sparse_s"] = best_time(lambda: plain_policy_iteration(T, r, mdp.discount), repeats)
    values, policy, _ = plain_policy_iteration(T, r, mdp.discount)
    assert np.abs(values - cold.values.numpy()).max() < 1e-8, "plain scipy and library disagree"
    row["plain_pi_warm_s"] = best_time(lambda: plain_policy_iteration(T, nudged.numpy(), mdp.discount, policy), repeats)

    sweeps = 20 if big else 500
    row["vi_sweep_sparse_us"] = 1e6 * sweep_time(mdp, reward, sweeps)
    sa_reward = np.tile(r, mdp.num_actions)
    v0 = r.copy()
    row["plain_vi_sweep_us"] = (
        1e6 * best_time(lambda: [plain_sweep(T, sa_reward, mdp.discount, v0) for _ in range(sweeps)], 3) / sweeps
    )
    if not big:
        vi = mi.mdp.value_iteration(mdp, reward)
        row["vi_iterations"] = vi.iterations
        row["vi_converge_s"] = best_time(lambda: mi.mdp.value_iteration(mdp, reward), 1)
        assert (vi.values - cold.values).abs().max() < 1e-8
    if size <= DENSE_LIMIT:
        dense = envs.gridworld_mdp(size, 4, sparse=False)
        row["pi_dense_s"] = best_time(lambda: mi.mdp.policy_iteration(dense, reward), repeats)
        row["vi_sweep_dense_us"] = 1e6 * sweep_time(dense, reward, sweeps)
    return row


def markdown(rows: list[dict]) -> str:
    """The result rows as a Markdown table (``n/a`` for timings not taken)."""

    def cell(row, key, scale=1.0, fmt="{:.3g}"):
        return fmt.format(row[key] * scale) if key in row else "n/a"

    lines = [
        "| grid | states | PI iters | PI sparse (ms) | plain scipy PI (ms) | ratio | PI dense (ms) "
        "| warm re-solve (ms) | plain warm (ms) | VI sweep CSR (µs) | plain sweep (µs) | VI sweep dense (µs) "
        "| VI to 1e-12 (ms, sweeps) |",
        "|" + "---|" * 13,
    ]
    for row in rows:
        vi = f"{row['vi_converge_s'] * 1e3:.0f} ({row['vi_iterations']})" if "vi_converge_s" in row else "n/a"
        lines.append(
            f"| {row['size']}×{row['size']} | {row['states']} | {row['pi_iterations']} "
            f"| {cell(row, 'pi_sparse_s', 1e3)} | {cell(row, 'plain_pi_sparse_s', 1e3)} "
            f"| {row['plain_pi_sparse_s'] / row['pi_sparse_s']:.2f}× "
            f"| {cell(row, 'pi_dense_s', 1e3)} | {cell(row, 'pi_warm_s', 1e3)} | {cell(row, 'plain_pi_warm_s', 1e3)} "
            f"| {cell(row, 'vi_sweep_sparse_us')} | {cell(row, 'plain_vi_sweep_us')} "
            f"| {cell(row, 'vi_sweep_dense_us')} | {vi} |"
        )
    return "\n".join(lines)


def main() -> None:
    """Run the benchmark, print the table and write the JSON results."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="only the 24×24 and 32×32 grids")
    parser.add_argument("--seed", type=int, default=0, help="seed of the true weights")
    parser.add_argument("--out", default=None, help="JSON path (default: results/solvers[-quick].json)")
    args = parser.parse_args()
    # a quick run never overwrites the recorded full results
    args.out = args.out or os.path.join(
        os.path.dirname(__file__), "results", "solvers-quick.json" if args.quick else "solvers.json"
    )
    torch.set_num_threads(1)
    sizes = [24, 32] if args.quick else [24, 32, 100, 316]
    rows = []
    for size in sizes:
        rows.append(bench_size(size, args.seed))
        print(f"done {size}×{size}", flush=True)
    print(markdown(rows))
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    meta = {
        "torch": torch.__version__,
        "python": platform.python_version(),
        "threads": 1,
        "machine": platform.machine(),
        "date": time.strftime("%Y-%m-%d"),
    }
    temporary = args.out + ".tmp"
    with open(temporary, "w") as stream:
        json.dump({"meta": meta, "rows": rows}, stream, indent=2)
    os.replace(temporary, args.out)


if __name__ == "__main__":
    main()
