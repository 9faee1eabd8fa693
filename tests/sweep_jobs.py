"""Jobs for the sweep tests' runs that fail on purpose (module level, so that spawn imports them).

Each one makes the run's real call (:func:`imanet_sumo.sweep.run_call`) except for
the seed named in the ``SWEEP_TEST_FAIL`` environment variable.
"""

from __future__ import annotations

import os

from imanet_sumo.sweep import Call, run_call


def crash_training_of_seed(call: Call) -> int:
    """Any training process that has the seed in it raises (a stacked group's too)."""
    if call.kind != "evaluate" and os.environ.get("SWEEP_TEST_FAIL") in map(str, call.seeds):
        raise RuntimeError("planted crash of the process that trains this seed")
    return run_call(call)


def die_training_of_seed(call: Call) -> int:
    """A training process of that seed alone dies of a signal, as a crashed SUMO would."""
    if call.kind != "evaluate" and [os.environ.get("SWEEP_TEST_FAIL")] == list(map(str, call.seeds)):
        os.kill(os.getpid(), 9)
    return run_call(call)
