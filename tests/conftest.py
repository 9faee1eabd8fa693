"""Fixtures shared by the test modules."""

from __future__ import annotations

import pytest

from imanet_sumo import make_batch_env


@pytest.fixture
def cores():
    """A factory ``make(env_id, num_envs=1, **overrides)`` of batch cores, each closed after
    the test whatever happens (libsumo allows one live simulation per process)."""
    made = []

    def make(env_id, num_envs=1, **overrides):
        core = make_batch_env(env_id, num_envs, **overrides)
        made.append(core)
        return core

    yield make
    for core in made:
        core.close()
