"""Shared fixtures: every device test runs on the CPU, and on CUDA too where a GPU is present."""

import numpy as np
import pytest
import warp as wp

wp.config.log_level = wp.LOG_WARNING

DEVICES = ["cpu"] + (["cuda:0"] if wp.is_cuda_available() else [])


@pytest.fixture(params=DEVICES)
def device(request):
    """A Warp device name: "cpu", and "cuda:0" where available."""
    return request.param


@pytest.fixture
def rng():
    """A fresh, seeded random generator."""
    return np.random.default_rng(12345)
