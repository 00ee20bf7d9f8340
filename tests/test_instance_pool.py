"""Instances reused with reset give the same runs as fresh instances, bit for bit."""
import numpy as np

from rise_cbf.harness.fmi.instance_pool import InstancePool
from rise_cbf.harness.runs.scenario_run import RunOptions, run_scenario
from rise_cbf.scenarios.library import SCENARIOS


def test_pooled_runs_equal_fresh_runs_and_instantiate_once(scenario_fmus):
    sc, fmus = SCENARIOS["robot"], scenario_fmus["robot", 2]
    settings = [dict(beta=0.5), dict(beta=2.0), dict(beta=0.5, k_b=5.0), dict(beta=0.5)]
    pool = InstancePool()
    try:
        pooled = [run_scenario(sc, fmus, RunOptions(stop_time=1.0, controller_parameters=p), pool=pool)[0]
                  for p in settings]
        assert (pool.created, pool.reused) == (2, 6)  # controller + plant, then 3 resets each
    finally:
        pool.close()
    fresh = [run_scenario(sc, fmus, RunOptions(stop_time=1.0, controller_parameters=p))[0] for p in settings]
    for a, b in zip(pooled, fresh):
        assert a.completed and np.array_equal(a.data, b.data)
    # negative control: the settings do change the run, and a reset forgets the previous one
    assert not np.array_equal(pooled[0].data, pooled[1].data)
    assert np.array_equal(pooled[0].data, pooled[3].data)
