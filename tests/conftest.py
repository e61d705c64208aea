import numpy as np
import pytest


@pytest.fixture(scope="session")
def cl_transform():
    """One OpenCL transform for the whole session; skip where no OpenCL device exists."""
    try:
        from geovideo.codec.dwt_cl import OpenCLTransform

        return OpenCLTransform()
    except Exception as e:  # no platform, no device, no driver
        pytest.skip(f"no OpenCL device: {e}")


@pytest.fixture
def rng():
    return np.random.default_rng(1234)
