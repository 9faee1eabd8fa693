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


def meet_the_other_seed(call: Call) -> int:
    """Train after the other seed's process has started too (both folders' markers seen), or
    fail after 60 s: two runs meant to run side by side that run one after the other fail."""
    import time
    from pathlib import Path

    here = Path(call.run_dirs[0])
    here.parent.mkdir(parents=True, exist_ok=True)
    Path(f"{here}.started").touch()
    others = [p for p in here.parent.glob("*.started") if p.name != f"{here.name}.started"]
    deadline = time.monotonic() + 60
    while not others and time.monotonic() < deadline:
        time.sleep(0.1)
        others = [p for p in here.parent.glob("*.started") if p.name != f"{here.name}.started"]
    if not others:
        raise RuntimeError("the other seed's process never started beside this one")
    return run_call(call)


def slow_stacked_training(call: Call) -> int:
    """A training process of several seeds stops after its first row, for 120 s: the worker
    beside it runs out of work long before, and a split stops this process."""
    if call.kind != "evaluate" and len(call.seeds) > 1:
        import time

        from imanet_sumo import runs

        append = runs.append_progress

        def held_append(run_dir, row):
            append(run_dir, row)
            time.sleep(120)

        runs.append_progress = held_append
    return run_call(call)
