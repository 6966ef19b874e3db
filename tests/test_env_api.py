"""PettingZoo's own conformance tests on every registered scenario."""

from __future__ import annotations

import pytest
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, seed_test

import signal_marl

SCENARIOS = signal_marl.registered_ids()


@pytest.mark.parametrize("scenario_id", SCENARIOS)
def test_parallel_api(scenario_id, make_env):
    parallel_api_test(make_env(scenario_id), num_cycles=300)


@pytest.mark.parametrize("scenario_id", SCENARIOS)
def test_aec_api(scenario_id):
    env = signal_marl.env(scenario_id)
    try:
        api_test(env, num_cycles=100)
    finally:
        env.close()


# The seed tests run two environments side by side in one process: libsumo allows one simulation per
# process, so they use the traci backend (libsumo determinism across processes is tested elsewhere).
@pytest.mark.parametrize("scenario_id", SCENARIOS)
def test_parallel_seed(scenario_id):
    parallel_seed_test(lambda: signal_marl.parallel_env(scenario_id, backend="traci"), num_cycles=50)


@pytest.mark.parametrize("scenario_id", SCENARIOS)
def test_aec_seed(scenario_id):
    seed_test(lambda: signal_marl.env(scenario_id, backend="traci"), num_cycles=50)
