"""The codec's exception types: ``FormatError`` for malformed streams, ``MeshError`` for bad
meshes, ``DeviceError`` for an OpenCL device that is not there (``cl.py``)."""


class FormatError(ValueError):
    """A .gvs file or GOF stream is malformed: truncated, corrupt, or out of the format's limits.

    The message says which field was wrong and why. Running out of bytes inside a GOF's
    embedded stream is *not* an error: a prefix simply decodes to a coarser reconstruction.
    """


class MeshError(ValueError):
    """A mesh sequence cannot become a geometry video: unreadable, inconsistent between
    frames, or of the wrong topology. The message names the file or frame and the problem
    (for example ``frame 3 (0003.obj): 8431 vertices, frame 1 has 8430``)."""


class DeviceError(RuntimeError):
    """No OpenCL device as asked: no platform, or ``GEOVIDEO_CL_DEVICE`` names none, or the
    device would not give a context."""
