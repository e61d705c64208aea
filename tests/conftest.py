import numpy as np
import pytest


@pytest.fixture(scope="session")
def cl_transform():
    """One OpenCL transform for the whole session; skip only where OpenCL cannot run at all
    (``cl.unusable``: no platform, or a device that compiles not even a one-line kernel):
    one of our kernels that does not build there is an error (``cl.KernelError``)."""
    from geovideo.codec import cl

    if not cl.available():
        pytest.skip("no OpenCL platform")
    from geovideo.codec.transform.dwt_cl import OpenCLTransform

    try:
        return OpenCLTransform()
    except cl.KernelError:
        reason = cl.unusable()
        if reason is None:
            raise
        pytest.skip(reason)


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


@pytest.fixture(scope="session")
def creature():
    """A small synthetic animation: 16 frames of the creature at 2562 vertices."""
    from geovideo.codec import mesh
    from geovideo.codec.mesh import synthetic

    v, f = synthetic.creature(16, subdivisions=4)
    return mesh.Sequence(v, f)


@pytest.fixture(scope="session")
def converted(creature):
    """Its geometry video on a 64 x 64 grid."""
    from geovideo.codec import geometry_video

    return geometry_video.convert(creature, 64, cut_rounds=4)
