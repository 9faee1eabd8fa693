"""The shared pieces of the batch interface: counter RNG, validation, registry."""

import numpy as np
import pytest

from gridworld.core import CounterRNG, check_float, check_int
from imanet_sumo import ENV_IDS, env_spec, make_batch_env, make_env


def test_counter_rng_batch_equals_singles():
    batch = CounterRNG(4)
    batch.seed(10)
    singles = [CounterRNG(1) for _ in range(4)]
    for b, rng in enumerate(singles):
        rng.seed(10 + b)
    for shape in [(3,), (2, 5), (1,)]:
        drawn = batch.random(*shape)
        for b, rng in enumerate(singles):
            np.testing.assert_array_equal(drawn[b], rng.random(*shape)[0])


def test_counter_rng_reseed_repeats_and_streams_differ():
    rng = CounterRNG(2)
    rng.seed(3)
    first = rng.random(100)
    rng.seed(3)
    np.testing.assert_array_equal(first, rng.random(100))
    assert not np.array_equal(first[0], first[1])
    assert not np.array_equal(first, rng.random(100))  # the stream moves on


def test_counter_rng_is_roughly_uniform():
    rng = CounterRNG(1)
    rng.seed(0)
    u = rng.random(200_000)[0]
    assert 0.0 <= u.min() and u.max() < 1.0
    assert abs(u.mean() - 0.5) < 0.005
    counts = np.bincount(rng.integers(5, 100_000)[0], minlength=5)
    assert counts.min() > 19_000 and counts.max() < 21_000


def test_counter_rng_rejects_bad_seed():
    with pytest.raises(ValueError, match="seed=-1"):
        CounterRNG(1).seed(-1)


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: check_int("n_max", 0, 1), "n_max=0: must be an integer >= 1"),
        (lambda: check_int("vision", 1.5, 0, 3), r"vision=1.5: must be an integer in \[0, 3\]"),
        (lambda: check_int("flag", True, 0), "flag=True"),
        (lambda: check_float("p_arrive", 1.5, 0, 1), r"p_arrive=1.5: must be in \[0, 1\]"),
        (lambda: check_float("p_arrive", float("nan"), 0, 1), "p_arrive=nan"),
        (lambda: check_float("p_arrive", "x", 0, 1), "p_arrive='x'"),
    ],
)
def test_validation_messages_name_the_value(call, message):
    with pytest.raises(ValueError, match=message):
        call()


def test_env_ids_cover_every_task():
    expected = {f"predator-prey-{s}" for s in ("small", "medium", "large", "sparse", "normal", "crowded")}
    expected |= {f"{f}-{lv}" for f in ("grid-junction", "sumo-junction", "sumo-kinematic")
                 for lv in ("easy", "medium", "hard")}
    expected |= {"sumo-intersection"}
    assert set(ENV_IDS) == expected


def test_unknown_env_id_lists_the_known_ones():
    with pytest.raises(ValueError, match="'grid-junction-huge' is not registered; known ids: predator-prey-small"):
        make_env("grid-junction-huge")
    with pytest.raises(ValueError, match="num_envs=0"):
        make_batch_env("grid-junction-easy", num_envs=0)


def test_unknown_override_names_allowed_parameters():
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) speed; allowed: .*p_arrive"):
        env_spec("grid-junction-easy").config(speed=3)
