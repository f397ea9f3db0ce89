import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))  # the reference ray casters beside the tests

MAX_WORKERS = 4  # each worker runs Dr.Jit and numba on every core and peaks near 1.6 GB


def pytest_xdist_auto_num_workers(config):
    """``-n auto``: one worker per core, at most :data:`MAX_WORKERS`."""
    return max(1, min(len(os.sched_getaffinity(0)), MAX_WORKERS))
