"""Shared fixtures: small scenes built from dicts."""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # small sparse work: BLAS threads only slow it down

import numpy as np
import pytest

from crowdfv.scene import parse_scene


def make_scene(**sections):
    """A scene dict with sensible defaults, validated."""
    data = {
        "domain": {"bounds": [0.0, 0.0, 4.0, 2.0], "cell": 0.2},
        "run": {"t_end": 1.0, "output_every": 0.5},
    }
    for name, table in sections.items():
        data.setdefault(name, {}).update(table)
    return parse_scene(data)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
