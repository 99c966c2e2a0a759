"""Device agnosticism: the same results on CUDA as on the CPU (skipped without a GPU)."""

from __future__ import annotations

import pytest
import torch

import torch_mapirl as mi
from torch_mapirl import envs

pytestmark = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")


def test_solvers_on_cuda_match_cpu():
    cpu = envs.gridworld_mdp(12, 3)
    gpu = cpu.to("cuda")
    reward = cpu.linear_reward(envs.sample_gridworld_weights(16, torch.Generator().manual_seed(0)))
    exact = mi.mdp.policy_iteration(cpu, reward)
    for result in (mi.mdp.policy_iteration(gpu, reward.cuda()), mi.mdp.value_iteration(gpu, reward.cuda())):
        torch.testing.assert_close(result.values.cpu(), exact.values, atol=1e-8, rtol=0)
    iterative = mi.mdp.policy_evaluation(gpu, reward.cuda(), exact.policy.cuda(), backend="iterative")
    torch.testing.assert_close(iterative.cpu(), exact.values, atol=1e-8, rtol=0)


def test_optimal_q_gradient_on_cuda_matches_cpu():
    cpu = envs.gridworld_mdp(8, 2)
    weight = envs.sample_gridworld_weights(16, torch.Generator().manual_seed(1))
    grads = []
    for mdp in (cpu, cpu.to("cuda")):
        model = mi.LinearReward(mdp, weight.to(mdp.device))
        mi.OptimalQ(mdp)(model()).sum().backward()
        grads.append(model.weight.grad.cpu())
    torch.testing.assert_close(grads[0], grads[1], atol=1e-8, rtol=0)


def test_sampling_with_a_cuda_generator():
    mdp = envs.gridworld_mdp(8, 2).to("cuda")
    policy = torch.zeros(64, dtype=torch.int64, device="cuda")
    demos = mi.Demonstrations.sample(mdp, policy, 4, 10, torch.Generator(device="cuda").manual_seed(0))
    assert demos.states.device.type == "cuda" and demos.counts(mdp).sum().item() == 40
