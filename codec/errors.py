"""The codec's one exception type for malformed streams."""


class FormatError(ValueError):
    """A .gvs file or GOF stream is malformed: truncated, corrupt, or out of the format's limits.

    The message says which field was wrong and why. Running out of bytes inside a GOF's
    embedded stream is *not* an error: a prefix simply decodes to a coarser reconstruction.
    """
