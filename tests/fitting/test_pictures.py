"""Reward maps and policy arrows drawn as images, and written to TensorBoard by both loggers."""

from __future__ import annotations

import numpy as np
import torch
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

import torch_mapirl as mi
from tests.helpers import gridworld_problem
from torch_mapirl import envs
from torch_mapirl.inference import MCMCLogger


def test_value_map_colours_each_cell_and_arrows_point_along_the_moves():
    pictures = envs.gridworld_pictures(2, cell=8)
    image = pictures.value_map(np.array([1.0, -1.0, 0.0, 0.5]))
    assert image.shape == (16, 16, 3) and image.dtype == np.uint8
    assert tuple(image[0, 0]) == (214, 39, 40) and tuple(image[0, 8]) == (31, 119, 180)  # red +, blue −
    assert tuple(image[8, 0]) == (255, 255, 255)
    arrows = pictures.policy_map(np.array([0, 1, 2, 3]))  # up, down, left, right
    centre = 4
    assert (arrows[centre - 2, centre] == 20).all() and (arrows[centre + 2, centre] == 255).all()  # up from cell 0
    assert (arrows[centre + 2, 8 + centre] == 20).all()  # down from cell 1
    track = envs.load_track()
    racetrack = envs.racetrack_pictures(track)
    assert racetrack.policy_map(np.zeros(3150, dtype=np.int64)) is None  # accelerations are not moves
    assert racetrack.value_map(np.arange(3150.0)).shape == (track.rows * 12, track.cols * 12, 3)


def _images(log_dir):
    events = EventAccumulator(str(log_dir), size_guidance={"images": 0})
    events.Reload()
    return {tag: [event.step for event in events.Images(tag)] for tag in events.Tags()["images"]}


def test_fit_and_posterior_loggers_write_the_pictures(tmp_path):
    mdp, weight, _, _, demos = gridworld_problem(8, 2)
    posterior = mi.LogPosterior(
        mi.LinearReward(mdp), mi.GaussianPrior(0.0, 0.1, -1.0, 1.0), mi.BoltzmannLikelihood(mdp, demos, beta=10.0)
    )
    logger = mi.TensorBoardLogger(
        tmp_path / "fit", true_weight=weight, pictures=envs.gridworld_pictures(8), picture_every=5
    )
    result = mi.fit_map(posterior, callback=logger)
    images = _images(tmp_path / "fit")
    assert set(images) == {"pictures/learned_reward", "pictures/greedy_policy", "pictures/true_reward"}
    assert images["pictures/learned_reward"][0] == 0 and images["pictures/learned_reward"][-1] == result.steps
    assert images["pictures/true_reward"] == [0]
    events = EventAccumulator(str(tmp_path / "fit"), size_guidance={"tensors": 0})
    events.Reload()
    scales = {tag for tag in events.Tags()["tensors"] if tag.endswith("colour_scale/text_summary")}
    assert scales == {
        "pictures/learned_reward/colour_scale/text_summary",
        "pictures/true_reward/colour_scale/text_summary",
    }
    text = events.Tensors("pictures/true_reward/colour_scale/text_summary")[0].tensor_proto.string_val[0].decode()
    assert text.startswith("red = +") and "blue = -" in text
    draws = mi.PosteriorSamples(
        samples=torch.randn(2, 5, mdp.num_features, dtype=torch.float64, generator=torch.Generator().manual_seed(0)),
        kernel="nuts",
        acceptance=torch.ones(2),
        divergences=torch.zeros(2),
        step_size=torch.ones(2),
        elapsed=1.0,
    )
    sampler_log = MCMCLogger(tmp_path / "mcmc", pictures=envs.gridworld_pictures(8), reward_of=mdp.linear_reward)
    sampler_log.on_end(draws)
    assert set(_images(tmp_path / "mcmc")) == {"pictures/posterior_mean", "pictures/posterior_std"}


def test_logger_eval_metrics_equal_the_metrics_functions_from_one_warm_solve(tmp_path):
    mdp, weight, truth, _, demos = gridworld_problem(12, 3)
    posterior = mi.LogPosterior(
        mi.LinearReward(mdp), mi.GaussianPrior(0.0, 0.1, -1.0, 1.0), mi.BoltzmannLikelihood(mdp, demos, beta=10.0)
    )
    logger = mi.TensorBoardLogger(tmp_path, true_weight=weight, eval_every=1)
    gaps = []

    def compare(info):
        learned = posterior.reward_model().detach()
        gaps.append(abs(logger.last_eval["value_loss"] - mi.metrics.value_loss(mdp, truth, learned)))
        gaps.append(abs(logger.last_eval["policy_disagreement"] - mi.metrics.policy_disagreement(mdp, truth, learned)))

    mi.fit_map(posterior, callback=[logger, compare])
    assert len(gaps) > 10 and max(gaps) <= 1e-12


def test_maps_carry_a_colour_bar_and_its_scale_in_words():
    from torch_mapirl._pictures import GridPictures, color_scale, reward_colors, with_legend

    values = np.array([0.8, -0.2, 0.0, 0.4])
    image = GridPictures(2, 2, np.arange(4), cell=8).value_map(values)
    legend = with_legend(image, cell=8)
    assert legend.shape == (16, 16 + 4 + 8, 3) and legend.dtype == np.uint8
    bar = legend[:, -1]  # the bar's last column, clear of the ticks
    assert (bar[0] == reward_colors(np.array([1.0]))[0]).all()  # full red at the top
    assert (bar[-1] == reward_colors(np.array([-1.0]))[0]).all()  # full blue at the bottom
    assert bar[8].min() > 200  # near white in the middle
    assert (legend[:, :16] == image).all()  # the map itself is unchanged
    assert color_scale(values) == "red = +0.8, white = 0, blue = -0.8 (linear); dark grey: a cell with no state"
