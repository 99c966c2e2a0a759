"""Checkpoints resume only the fit that wrote them, and every damaged file is named with its problem."""

from __future__ import annotations

import functools
import os
import pickle
import re
import subprocess
import sys
import textwrap

import pytest
import torch

import torch_mapirl as mi
from torch_mapirl import envs
from torch_mapirl._atomic import atomic_write_text
from torch_mapirl._reading import with_checksum


def _problem(seed=0, beta=10.0, prior=None, demos_seed=None):
    generator = torch.Generator().manual_seed(seed)
    mdp = envs.gridworld_mdp(8, 2)
    weight = envs.sample_gridworld_weights(mdp.num_features, generator)
    policy = mi.mdp.policy_iteration(mdp, mdp.linear_reward(weight)).policy
    data_generator = generator if demos_seed is None else torch.Generator().manual_seed(demos_seed)
    demos = mi.Demonstrations.sample(mdp, policy, 10, 50, data_generator)
    prior = prior or mi.GaussianPrior(0.0, 0.1, -1.0, 1.0)
    model = mi.LinearReward(mdp, torch.zeros(mdp.num_features, dtype=torch.float64))
    return mi.LogPosterior(model, prior, mi.BoltzmannLikelihood(mdp, demos, beta=beta))


@pytest.fixture
def checkpoint(tmp_path):
    """A finished 3-step fit's checkpoint (status max_steps, so a longer fit would continue it)."""
    path = tmp_path / "fit.pt"
    mi.fit_map(_problem(), max_steps=3, rtol=None, gtol=None, checkpoint=path)
    return path


@pytest.mark.parametrize(
    ("other", "differs", "detail"),
    [
        (lambda: _problem(beta=1.0), "likelihood", "beta=1.0"),
        (lambda: _problem(demos_seed=99), "demonstrations", "trajectories"),
        (lambda: _problem(prior=mi.GaussianPrior(0.0, 0.5, -1.0, 1.0)), "prior", "GaussianPrior"),
        (lambda: _problem(prior=mi.UniformPrior(-1.0, 1.0)), "prior", "UniformPrior"),
    ],
    ids=["beta", "data", "prior-scale", "prior-kind"],
)
def test_a_checkpoint_of_another_problem_is_refused_naming_what_differs(checkpoint, other, differs, detail):
    with pytest.raises(mi.errors.ArgumentError, match=f"written by a different fit \\({differs} differs\\)") as caught:
        mi.fit_map(other(), max_steps=10, rtol=None, gtol=None, checkpoint=checkpoint)
    assert detail in str(caught.value) and "fit.pt" in str(caught.value)


def test_another_mdp_with_the_same_parameter_shape_is_refused(tmp_path):
    path = tmp_path / "fit.pt"
    mi.fit_map(_problem(), max_steps=2, checkpoint=path)
    posterior = _problem()
    slippery = envs.gridworld_mdp(8, 2, slip=0.5)
    posterior = mi.LogPosterior(
        mi.LinearReward(slippery),
        posterior.prior,
        mi.BoltzmannLikelihood(slippery, posterior.likelihood.demonstrations),
    )
    with pytest.raises(mi.errors.ArgumentError, match=r"\(mdp, likelihood differ\)"):
        mi.fit_map(posterior, max_steps=5, checkpoint=path)


def test_an_sgd_checkpoint_is_refused_by_adam_before_any_step(tmp_path):
    path = tmp_path / "sgd.pt"
    mi.fit_map(
        _problem(), functools.partial(torch.optim.SGD, lr=0.01), max_steps=2, rtol=None, gtol=None, checkpoint=path
    )
    posterior = _problem()
    before = posterior.reward_model.weight.detach().clone()
    with pytest.raises(mi.errors.ArgumentError, match=r"(?s)\(optimizer differs\).*checkpoint SGD\(.*this fit Adam\("):
        mi.fit_map(posterior, functools.partial(torch.optim.Adam, lr=0.01), max_steps=5, checkpoint=path)
    assert torch.equal(posterior.reward_model.weight, before)  # nothing was loaded
    with pytest.raises(mi.errors.ArgumentError, match=r"(?s)optimizer differs.*lr=0.02"):
        mi.fit_map(_problem(), functools.partial(torch.optim.SGD, lr=0.02), max_steps=5, checkpoint=path)


def test_the_same_problem_resumes_and_a_version_1_checkpoint_resumes_with_a_warning(tmp_path, checkpoint):
    full = mi.fit_map(_problem(), max_steps=6, rtol=None, gtol=None)
    resumed = mi.fit_map(_problem(), max_steps=6, rtol=None, gtol=None, checkpoint=checkpoint)
    assert torch.equal(resumed.weight, full.weight) and resumed.history == full.history
    old = torch.load(checkpoint, weights_only=True)
    old["version"] = 1
    del old["fingerprint"], old["checksum"]  # what version 1 wrote: neither
    torch.save(old, tmp_path / "v1.pt")
    with pytest.warns(UserWarning, match="version 1, which holds no fingerprint"):
        mi.fit_map(_problem(), max_steps=6, rtol=None, gtol=None, checkpoint=tmp_path / "v1.pt")


def _damaged(tmp_path, source, kind):
    """Every way the issue found a file to be damaged, as (name, path, message pattern)."""
    data = source.read_bytes()
    cases = {
        "empty": (b"", "is empty \\(0 bytes\\)"),
        "truncated": (data[: len(data) // 2], "is unreadable — truncated, corrupted"),
        "random": (os.urandom(2048), "is unreadable — truncated, corrupted"),
        "pickle": (pickle.dumps(functools.partial(print, "x")), "is unreadable — truncated, corrupted"),
    }
    out = []
    for name, (payload, message) in cases.items():
        path = tmp_path / f"{name}.pt"
        path.write_bytes(payload)
        out.append((name, path, f"{kind} file '.*{name}.pt' {message}"))
    return out


def _assert_damaged_copies_refused(tmp_path, source, kind, load):
    """Each damaged copy of ``source`` raises a FileFormatError naming the file and the damage."""
    for _, path, message in _damaged(tmp_path, source, kind):
        with pytest.raises(mi.errors.FileFormatError, match=message):
            load(path)


def test_damaged_checkpoints_are_named_with_their_problem(tmp_path, checkpoint):
    _assert_damaged_copies_refused(
        tmp_path, checkpoint, "fit_map checkpoint", lambda path: mi.fit_map(_problem(), max_steps=5, checkpoint=path)
    )
    payload = torch.load(checkpoint, weights_only=True)
    nan_weight = {"weight": torch.full_like(payload["reward_model"]["weight"], float("nan"))}
    for key, value, message in [
        ("history", None, "has no 'history' entry"),
        ("status", "not-a-status", "has status 'not-a-status', which is none of"),
        ("step", "three", "entry 'step' is a str, expected int"),
        ("history", [0.5, "x"], "entry 'history' is 'x', expected a list of finite log posteriors"),
        ("history", [0.5, float("nan")], "entry 'history' is nan"),
        ("elapsed", float("nan"), "entry 'elapsed' is nan, expected finite seconds >= 0"),
        ("elapsed", -3.0, "entry 'elapsed' is -3.0"),
        ("step", -3, "entry 'step' is -3, expected an int >= 0"),
        ("reward_model", nan_weight, "entry .reward_model.*weight.* is .a tensor with a non-finite entry"),
    ]:
        altered = dict(payload)
        if value is None:
            del altered[key]
        else:
            altered[key] = value
        # re-sealed with a fresh checksum, as a hand editor who knows the format would: the field checks still refuse
        torch.save(with_checksum(altered), tmp_path / "altered.pt")
        with pytest.raises(mi.errors.FileFormatError, match=message):
            mi.fit_map(_problem(), max_steps=5, checkpoint=tmp_path / "altered.pt")
        torch.save(altered, tmp_path / "unsealed.pt")  # and without: the checksum no longer matches
        with pytest.raises(mi.errors.FileFormatError, match="does not match its content checksum"):
            mi.fit_map(_problem(), max_steps=5, checkpoint=tmp_path / "unsealed.pt")
    torch.save({"format": "something else"}, tmp_path / "foreign.pt")
    with pytest.raises(mi.errors.FileFormatError, match="is not a fit_map checkpoint file"):
        mi.fit_map(_problem(), max_steps=5, checkpoint=tmp_path / "foreign.pt")


def test_damaged_demonstrations_are_named_with_their_problem(tmp_path):
    demos = mi.Demonstrations([[0, 1], [2]], [[0, 1], [2]])
    source = tmp_path / "demos.pt"
    demos.save(source)
    _assert_damaged_copies_refused(tmp_path, source, "demonstrations", mi.Demonstrations.load)
    payload = torch.load(source, weights_only=True)
    del payload["lengths"]
    torch.save(with_checksum(payload), tmp_path / "nolengths.pt")
    with pytest.raises(mi.errors.FileFormatError, match="has no 'lengths' entry"):
        mi.Demonstrations.load(tmp_path / "nolengths.pt")
    payload = torch.load(source, weights_only=True)
    payload["lengths"] = torch.tensor([5, 1])  # longer than the padded rows
    torch.save(payload, tmp_path / "unsealed.pt")
    with pytest.raises(mi.errors.FileFormatError, match="does not match its content checksum"):
        mi.Demonstrations.load(tmp_path / "unsealed.pt")
    torch.save(with_checksum(payload), tmp_path / "tampered.pt")
    with pytest.raises(mi.errors.DemonstrationError, match="demonstrations file '.*tampered.pt' holds invalid data"):
        mi.Demonstrations.load(tmp_path / "tampered.pt")
    del payload["checksum"]
    payload["version"] = 1  # a version-1 file never had a checksum, and is still read
    torch.save({**payload, "lengths": torch.tensor([2, 1])}, tmp_path / "v1.pt")
    assert mi.Demonstrations.load(tmp_path / "v1.pt").total_steps == 3
    with pytest.raises(FileNotFoundError, match="demonstrations file '.*missing.pt' does not exist"):
        mi.Demonstrations.load(tmp_path / "missing.pt")


def test_binary_racetrack_map_is_named(tmp_path):
    path = tmp_path / "track.txt"
    path.write_bytes(bytes(range(256)))
    with pytest.raises(
        mi.errors.FileFormatError, match="racetrack map file '.*track.txt' is not UTF-8 text: byte 0x80"
    ):
        envs.load_track(path)


_KILLED_WRITER = textwrap.dedent(
    """
    import sys, time
    from torch_mapirl._atomic import atomic_write

    def write(stream):
        stream.write(b"half of a checkpoint")
        stream.flush()
        print("writing", flush=True)
        time.sleep(60)

    atomic_write(sys.argv[1], write)
    """
)


def test_a_write_killed_midway_leaves_a_named_partial_that_the_next_write_removes(tmp_path):
    target = tmp_path / "fit.pt"
    writer = subprocess.Popen([sys.executable, "-c", _KILLED_WRITER, str(target)], stdout=subprocess.PIPE, text=True)
    try:
        assert writer.stdout.readline().strip() == "writing"
        live = [p.name for p in tmp_path.iterdir()]
        assert len(live) == 1 and re.fullmatch(rf"\.fit\.pt\.{writer.pid}\.\w+\.partial", live[0])
        atomic_write_text(tmp_path / "fit.pt", "new")  # a live writer's partial is never touched
        assert len(list(tmp_path.glob(".fit.pt.*.partial"))) == 1
        writer.kill()  # SIGKILL: no clean-up runs in the writer
        writer.wait(timeout=30)
    finally:
        if writer.poll() is None:
            writer.kill()
            writer.wait(timeout=30)
        writer.stdout.close()
    assert len(list(tmp_path.glob(".fit.pt.*.partial"))) == 1
    atomic_write_text(target, "newer")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fit.pt"]
    assert target.read_text() == "newer"


def test_damaged_posterior_draws_are_named_with_their_problem(tmp_path):
    draws = mi.PosteriorSamples(
        samples=torch.zeros(2, 3, 2, dtype=torch.float64),
        kernel="nuts",
        acceptance=torch.ones(2),
        divergences=torch.zeros(2),
        step_size=torch.ones(2),
        elapsed=1.0,
    )
    source = tmp_path / "draws.pt"
    draws.save(source)
    _assert_damaged_copies_refused(tmp_path, source, "PosteriorSamples", mi.PosteriorSamples.load)
    payload = torch.load(source, weights_only=True)
    payload["kernel"] = 3
    torch.save(with_checksum(payload), tmp_path / "altered.pt")
    with pytest.raises(mi.errors.FileFormatError, match="entry 'kernel' is a int, expected str"):
        mi.PosteriorSamples.load(tmp_path / "altered.pt")
    # the hand edits, each re-sealed with a fresh checksum: the field checks name them
    for key, value, message in [
        ("samples", torch.zeros(6), "entry 'samples' is shape \\(6,\\)"),
        (
            "samples",
            torch.full((2, 3, 2), float("nan"), dtype=torch.float64),
            "entry 'samples' is nan at \\(0, 0, 0\\)",
        ),
        (
            "acceptance",
            torch.ones(3),
            "entry 'acceptance' is shape \\(3,\\), expected one value per chain, shape \\(2,\\)",
        ),
        ("acceptance", torch.tensor([1.5, 0.5]), "entry 'acceptance' is \\[1.5, 0.5\\], expected probabilities"),
        ("step_size", torch.tensor([-3.0, 1.0]), "entry 'step_size' is \\[-3.0, 1.0\\], expected step sizes > 0"),
        ("elapsed", float("nan"), "entry 'elapsed' is nan, expected finite seconds"),
        ("divergences", torch.tensor([-1.0, 0.0]), "entry 'divergences' is"),
    ]:
        edited = {**torch.load(source, weights_only=True), key: value}
        torch.save(with_checksum(edited), tmp_path / "edited.pt")
        with pytest.raises(mi.errors.FileFormatError, match=message):
            mi.PosteriorSamples.load(tmp_path / "edited.pt")


def test_a_flipped_byte_inside_the_draws_is_caught_by_the_checksum(tmp_path):
    """Torch's zip reader does not check the stored records, so one flipped byte of a draw loads."""
    samples = torch.linspace(-2.0, 2.0, 12, dtype=torch.float64).reshape(2, 3, 2)
    draws = mi.PosteriorSamples(samples, "nuts", torch.ones(2), torch.zeros(2), torch.ones(2), 1.0)
    source = tmp_path / "draws.pt"
    draws.save(source)
    data = bytearray(source.read_bytes())
    at = bytes(data).find(samples.numpy().tobytes())
    assert at > 0
    data[at + 6] ^= 0x40  # the exponent of the first draw
    flipped = tmp_path / "flipped.pt"
    flipped.write_bytes(bytes(data))
    assert not torch.equal(torch.load(flipped, weights_only=True)["samples"], samples)  # torch reads it
    with pytest.raises(mi.errors.FileFormatError, match="does not match its content checksum"):
        mi.PosteriorSamples.load(flipped)


def test_a_damaged_study_result_is_named_and_says_how_to_redo_it(tmp_path):
    from torch_mapirl.studies import read_results

    good, bad = tmp_path / "good.json", tmp_path / "bad.json"
    good.write_text('{"reward_error": 0.5}\n')
    bad.write_text('{"reward_error": 0.5')
    assert read_results([str(good)]) == {str(good): {"reward_error": 0.5}}
    with pytest.raises(mi.errors.FileFormatError, match="study result file '.*bad.json' is not valid JSON.*delete it"):
        read_results([str(good), str(bad)])


def test_a_learning_rate_changed_mid_fit_does_not_make_the_checkpoint_foreign(tmp_path):
    path = tmp_path / "scheduled.pt"
    posterior = _problem()
    optimizer = torch.optim.SGD(posterior.parameters(), lr=0.01)

    def schedule(info):
        if info.step == 2:  # a callback may anneal the step size; the fingerprint is the fit's start
            optimizer.param_groups[0]["lr"] = 0.005

    mi.fit_map(posterior, optimizer, max_steps=4, rtol=None, gtol=None, checkpoint=path, callback=schedule)
    resumed = _problem()
    result = mi.fit_map(
        resumed, torch.optim.SGD(resumed.parameters(), lr=0.01), max_steps=6, rtol=None, gtol=None, checkpoint=path
    )
    assert result.steps == 6


def test_a_converged_checkpoint_with_a_flipped_weight_byte_is_refused(tmp_path):
    """The issue's case: it was reloaded and returned as CONVERGED_RTOL at a point that is not the MAP."""
    path = tmp_path / "fit.pt"
    result = mi.fit_map(_problem(), checkpoint=path)
    assert result.status.converged
    weight = torch.load(path, weights_only=True)["reward_model"]["weight"]
    data = bytearray(path.read_bytes())
    at = bytes(data).find(weight.numpy().tobytes())
    assert at > 0
    data[at + 3] ^= 0x01
    path.write_bytes(bytes(data))
    with pytest.raises(mi.errors.FileFormatError, match="fit.pt' does not match its content checksum"):
        mi.fit_map(_problem(), checkpoint=path)
