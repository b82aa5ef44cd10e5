"""ActionCoding round trips: expert actions -> training targets -> the actions the learner takes."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F
from hypothesis import given, settings
from hypothesis import strategies as st

from dadagger.learner.model import ActionCoding

SHAPES = st.sampled_from([(1,), (2,), (3,), (2, 2)])


@st.composite
def boxes(draw) -> gym.spaces.Box:
    shape = draw(SHAPES)
    size = int(np.prod(shape))
    low = np.array(draw(st.lists(st.floats(-5, 5), min_size=size, max_size=size)), np.float32)
    width = np.array(draw(st.lists(st.floats(0.1, 10), min_size=size, max_size=size)), np.float32)
    return gym.spaces.Box(low.reshape(shape), (low + width).reshape(shape), shape, np.float32)


def _one_hot(classes: torch.Tensor, k: int, members: int = 1) -> torch.Tensor:
    """Outputs ``(members, N, D * k)`` whose argmax is ``classes (N, D)``."""
    logits = 10.0 * F.one_hot(classes, k).float().reshape(len(classes), -1)
    return logits.expand(members, *logits.shape)


@settings(max_examples=60, deadline=None)
@given(
    space=boxes(), n=st.integers(1, 20), seed=st.integers(0, 2**32 - 1), members=st.integers(1, 3)
)
def test_box_regression_targets_are_the_actions_and_decode_back(space, n, seed, members):
    coding = ActionCoding.for_space(space, "regression", 20)
    rng = np.random.default_rng(seed)
    actions = rng.uniform(space.low, space.high, (n, *space.shape)).astype(np.float32)
    targets = coding.targets(actions)
    assert targets.shape == (n, coding.dims) and targets.dtype == torch.float32
    back = coding.actions(targets.expand(members, *targets.shape))
    assert back.shape == (n, *space.shape) and back.dtype == np.float32
    # one output is decoded as is; several are averaged (float32: within rounding)
    assert (
        np.array_equal(back, actions)
        if members == 1
        else np.allclose(back, actions, rtol=1e-6, atol=1e-6)
    )
    beyond = coding.actions((targets + 100 * torch.sign(targets - 0.5)).unsqueeze(0))
    assert np.all(beyond >= space.low) and np.all(beyond <= space.high)  # clipped to the box


@settings(max_examples=60, deadline=None)
@given(space=boxes(), bins=st.integers(2, 21), n=st.integers(1, 20), seed=st.integers(0, 2**32 - 1))
def test_box_classification_bins_are_evenly_spaced_centres_from_low_to_high(space, bins, n, seed):
    coding = ActionCoding.for_space(space, "classification", bins)
    low, high = space.low.reshape(-1).astype(np.float64), space.high.reshape(-1).astype(np.float64)
    step = (high - low) / (bins - 1)
    rng = np.random.default_rng(seed)
    classes = rng.integers(0, bins, (n, coding.dims))
    centres = (low + classes * step).astype(np.float32).reshape(n, *space.shape)
    assert np.array_equal(coding.targets(centres).numpy(), classes)  # a centre is its own class
    decoded = coding.actions(_one_hot(torch.as_tensor(classes), bins))
    assert decoded.shape == (n, *space.shape) and decoded.dtype == np.float32
    assert np.allclose(decoded, centres, rtol=0, atol=1e-5 * (high - low).max())
    ends = coding.actions(
        _one_hot(torch.as_tensor([[0] * coding.dims, [bins - 1] * coding.dims]), bins)
    )
    assert np.allclose(
        ends, np.stack([space.low, space.high]), rtol=0, atol=1e-5 * (high - low).max()
    )
    # any action decodes to its nearest centre, within half a bin; outside the box, the end bin
    actions = rng.uniform(space.low, space.high, (n, *space.shape)).astype(np.float32)
    nearest = coding.actions(_one_hot(coding.targets(actions), bins))
    gap = np.abs(nearest.astype(np.float64) - actions).reshape(n, -1)
    assert np.all(gap <= step / 2 + 1e-5 * (high - low))
    outside = np.stack([space.low - 1, space.high + 1]).astype(np.float32)
    assert coding.targets(outside).tolist() == [[0] * coding.dims, [bins - 1] * coding.dims]


@settings(max_examples=60, deadline=None)
@given(
    n_actions=st.integers(2, 10),
    start=st.integers(-5, 5).filter(bool),
    n=st.integers(1, 20),
    seed=st.integers(0, 2**32 - 1),
    members=st.integers(1, 3),
)
def test_discrete_classes_count_from_start(n_actions, start, n, seed, members):
    space = gym.spaces.Discrete(n_actions, start=start)
    coding = ActionCoding.for_space(space, "auto", 20)
    actions = np.random.default_rng(seed).integers(start, start + n_actions, n)
    targets = coding.targets(actions)
    assert targets.shape == (n, 1) and targets.dtype == torch.long
    assert np.array_equal(targets[:, 0].numpy(), actions - start)  # class k is action start + k
    back = coding.actions(_one_hot(targets, n_actions, members))
    assert back.shape == (n,) and np.array_equal(back, actions)
    assert all(space.contains(int(a)) for a in back)
