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


@pytest.fixture(scope="session")
def creature():
    """A small synthetic animation: 16 frames of the creature at 2562 vertices."""
    from geovideo.codec import mesh, synthetic

    v, f = synthetic.creature(16, subdivisions=4)
    return mesh.Sequence(v, f)


@pytest.fixture(scope="session")
def converted(creature):
    """Its geometry video on a 64 x 64 grid."""
    from geovideo.codec import geometry_video

    return geometry_video.convert(creature, 64, cut_rounds=4)
