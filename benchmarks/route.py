"""The files a reward parameter passes through on fit_map's default route (issue 35's measure).

One evaluation of the log posterior and its gradient as ``fit_map``'s objective makes it
(``mi.inference.PosteriorEvaluation``, the closed forms) on a region miss, MAP-B-G on a 12×12
gridworld with 16 block features: every Python call into a file of the library is traced
(``sys.setprofile``), and the script prints the distinct files and the sequence of files with
consecutive repeats collapsed::

    python benchmarks/route.py
"""

import sys

import torch

import torch_mapirl as mi
from torch_mapirl import envs

mdp = envs.gridworld_mdp(12, 3, slip=0.3, discount=0.9)
g = torch.Generator().manual_seed(0)
w = torch.randn(mdp.num_features, dtype=torch.float64, generator=g)
pol = mi.policy_iteration(mdp, mdp.linear_reward(w)).policy
demos = mi.Demonstrations.sample(mdp, pol, 10, 20, g)
model = mi.LinearReward(mdp)
post = mi.LogPosterior(model, mi.GaussianPrior(0.0, 1.0, -1.0, 1.0), mi.BoltzmannLikelihood(mdp, demos, beta=2.0))
evaluation = mi.inference.PosteriorEvaluation(post)
evaluation(model.weight.detach())  # warm: imports, first region
with torch.no_grad():
    model.weight.copy_(torch.randn(mdp.num_features, dtype=torch.float64, generator=g))  # a miss
trail = []


def tracer(frame, event, arg):
    """Record the library file of every call, collapsing consecutive repeats."""
    if event == "call":
        f = frame.f_code.co_filename
        if "/torch_mapirl/" in f:
            rel = f.split("/torch_mapirl/")[-1]
            if not trail or trail[-1] != rel:
                trail.append(rel)
    return None


sys.setprofile(tracer)
evaluation(model.weight.detach())
sys.setprofile(None)
files = list(dict.fromkeys(trail))
print(len(files), "files,", len(trail) - 1, "changes")
print(" -> ".join(trail))
