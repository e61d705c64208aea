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


@pytest.fixture(scope="session")
def source_video():
    """A synthetic creature (642 vertices, 24 frames) as a 32 x 32 geometry video."""
    from geovideo.codec import geometry_video, mesh
    from geovideo.codec.mesh import synthetic

    v, f = synthetic.creature(24, 3)
    return geometry_video.convert(mesh.Sequence(v, f), 32, cut_rounds=2)


def _encoded(gv, precision) -> bytes:
    from geovideo.codec import encode
    from geovideo.codec.transform import NumpyTransform

    return encode.encode_clip(gv.frames, vertices=gv.vertices, gof_size=8, transform=NumpyTransform(),
                              source=encode.Source(gv.connectivity, gv.positions, precision))  # fmt: skip


@pytest.fixture(scope="session")
def source_clip(source_video):
    """Its .gvs, as bytes, with the source connectivity and a refinement (most of each GOF)."""
    return _encoded(source_video, 14)


@pytest.fixture(scope="session")
def source_clip_unrefined(source_video):
    """The same with the source connectivity but no refinement: every GOF is geometry video."""
    return _encoded(source_video, None)
