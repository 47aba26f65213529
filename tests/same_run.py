"""Shared by the environment tests: two runs agree in every series and every metric but timing."""

import numpy as np

# Metrics that depend on the machine's speed or name the engine, not on the run.
TIMING = {"wall_time_s", "realtime_factor", "engine", "nn_time_share"}


def assert_same_run(a, b):
    assert a.series.keys() == b.series.keys()
    for key in a.series:
        np.testing.assert_array_equal(a.series[key], b.series[key], err_msg=key)
    ma = {k: v for k, v in a.metrics.items() if k not in TIMING}
    mb = {k: v for k, v in b.metrics.items() if k not in TIMING}
    np.testing.assert_equal(ma, mb)  # NaN == NaN here (settled metrics of a run stopped early)
