"""Benchmark ``Φ w`` and its gradient with CSR features: torch's product against ``csr.product``.

torch's CSR product re-transposes the features (a sort and a CSR→COO) in every backward pass;
``torch_mapirl.mdp._csr.product``, which ``mdp.linear_reward`` and ``LinearReward`` use, takes
the transpose made once with the MDP. Both are timed in one run, alternating, on the 316×316
gridworld (≈10⁵ states, 6241 block features), one thread::

    python benchmarks/csr_features.py
"""

from __future__ import annotations

import time

import torch

from torch_mapirl import envs


def main(repeats: int = 20) -> None:
    """Time value and gradient both ways, twice each, and print ms per call."""
    torch.set_num_threads(1)
    mdp = envs.gridworld_mdp(316, 4)
    features = mdp.features
    weight = torch.randn(features.shape[1], dtype=torch.float64, requires_grad=True)
    cotangent = torch.randn(features.shape[0], dtype=torch.float64)

    def torch_product():
        return torch.autograd.grad((features @ weight[:, None])[:, 0], weight, cotangent)[0]

    def library_product():
        return torch.autograd.grad(mdp.linear_reward(weight), weight, cotangent)[0]

    torch.testing.assert_close(torch_product(), library_product())
    for name, call in (("torch CSR @", torch_product), ("csr.product", library_product)) * 2:
        started = time.perf_counter()
        for _ in range(repeats):
            call()
        per_call = (time.perf_counter() - started) / repeats * 1e3
        print(f"{name:12s} {per_call:6.2f} ms per value and gradient, S = {features.shape[0]}")


if __name__ == "__main__":
    main()
