"""The built-in models reproduce the field's .dpomdp files."""

import numpy as np
import pytest

import decpomdp as dp
from decpomdp.models import broadcast_channel, dectiger, meeting_grid, recycling_robots
from decpomdp.models.flat import joint_tables

PAIRS = [
    (dectiger, "dectiger.dpomdp"),
    (broadcast_channel, "broadcastChannel.dpomdp"),
    (recycling_robots, "recycling.dpomdp"),
    (meeting_grid, "GridSmall.dpomdp"),
]


@pytest.mark.parametrize("builder,filename", PAIRS, ids=[f for _, f in PAIRS])
def test_builtin_equals_file(problems, builder, filename):
    built = builder()
    loaded = dp.load(problems / filename, discount=0.9)
    assert [a.action.labels for a in built.agents] == [a.action.labels for a in loaded.agents]
    assert [a.observation.labels for a in built.agents] == [a.observation.labels for a in loaded.agents]
    assert built.n_states == loaded.n_states
    for ours, theirs in zip(joint_tables(built), joint_tables(loaded)):
        np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-12)
    for seed in range(5):
        policy = dp.random_policy(built, nodes=2, seed=seed)
        assert dp.evaluate(built, policy) == pytest.approx(dp.evaluate(loaded, policy), abs=1e-9)
