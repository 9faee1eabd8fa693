"""Fixtures shared by the test modules."""

from __future__ import annotations

import pytest
import torch

from imanet_sumo import make_batch_env


@pytest.fixture(autouse=True)
def one_torch_thread():
    """Torch at one thread in every test, as training runs it (TrainConfig.threads), whatever ran
    before in the worker: with more, the BLAS may split a product across threads otherwise for a
    stacked batch than for a solo one, and cut its threads when the machine is busy, so bit-for-bit
    comparisons would hang on the load."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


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
