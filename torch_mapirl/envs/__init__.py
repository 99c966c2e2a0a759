"""The paper's domains as tabular MDPs and gymnasium envs (the only place that imports gymnasium).

Importing this package registers ``torch_mapirl/Chain-v0``, ``torch_mapirl/GridWorld-v0`` and
``torch_mapirl/RaceTrack-v0``. In a fresh interpreter, ``gymnasium.make`` imports it itself when
the id names the module: ``gymnasium.make("torch_mapirl.envs:torch_mapirl/GridWorld-v0")``
(gymnasium 1.x has no plugin entry points; this ``module:id`` form is its way).
"""

from gymnasium.envs.registration import register, registry

from torch_mapirl.envs._base import TabularEnv
from torch_mapirl.envs._chain import CHAIN_TRUE_REWARD, ChainEnv, chain_mdp
from torch_mapirl.envs._export import TabularModel, to_tabular_mdp
from torch_mapirl.envs._gridworld import GridWorldEnv, gridworld_mdp, gridworld_pictures, sample_gridworld_weights
from torch_mapirl.envs._racetrack import (
    FAST_EXPERT,
    FEATURE_NAMES,
    SLOW_EXPERT,
    STATISTICS,
    RaceTrack,
    RaceTrackEnv,
    episode_statistics,
    load_track,
    racetrack_mdp,
    racetrack_pictures,
    render_track,
    sample_episodes,
)

__all__ = [
    "chain_mdp",
    "gridworld_mdp",
    "gridworld_pictures",
    "racetrack_mdp",
    "racetrack_pictures",
    "load_track",
    "episode_statistics",
    "sample_episodes",
    "RaceTrack",
    "RaceTrackEnv",
    "FAST_EXPERT",
    "SLOW_EXPERT",
    "sample_gridworld_weights",
    "to_tabular_mdp",
    "TabularModel",
    "TabularEnv",
    "ChainEnv",
    "GridWorldEnv",
    "CHAIN_TRUE_REWARD",
    "ENV_IDS",
]

#: Env ids registered with gymnasium, with the paper's 50-step trajectories as the time limit
#: (100 steps for the racetrack, whose episodes end at the goal).
ENV_IDS = {
    "torch_mapirl/Chain-v0": "torch_mapirl.envs._chain:ChainEnv",
    "torch_mapirl/GridWorld-v0": "torch_mapirl.envs._gridworld:GridWorldEnv",
    "torch_mapirl/RaceTrack-v0": "torch_mapirl.envs._racetrack:RaceTrackEnv",
}

for _env_id, _entry_point in ENV_IDS.items():
    if _env_id not in registry:
        register(id=_env_id, entry_point=_entry_point, max_episode_steps=100 if "RaceTrack" in _env_id else 50)
