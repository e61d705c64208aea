"""The 3D wavelet transform of a GOF (paper, Sect. 3.1): the numpy reference (``dwt``) and
its OpenCL twin (``dwt_cl``), behind one interface (``Transform``); ``footprint`` says which
coefficients reach which pixels."""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from geovideo.codec.transform import dwt


class Transform(Protocol):
    """Forward and inverse 3D DWT of ``(3, T, H, W)`` float32 GOFs under a ``dwt.Plan``."""

    name: str
    queue: Any  # the OpenCL queue it runs on, or None: a post-processor on the same queue joins it there

    def forward(self, gof: np.ndarray, plan: dwt.Plan) -> np.ndarray: ...

    def empty(self, shape: tuple[int, ...]) -> np.ndarray:
        """A new float32 array of ``shape`` that ``inverse`` can transform in place at least
        as cheaply as any other (a device sharing host memory then works in it directly)."""
        ...

    def inverse(
        self, coeffs: np.ndarray, plan: dwt.Plan, scale: float = 1.0, then: Callable[[Any], None] | None = None,
        lod: int = 0, out: np.ndarray | None = None,
    ) -> np.ndarray:  # fmt: skip
        """The inverse at level of detail ``lod`` (``dwt.inverse``), times ``scale``, as a new
        array the caller owns, or in ``out`` (at ``lod`` 0: float32 of the plan's shape, which
        may be ``coeffs`` itself, read before it is written); ``then(buffer)`` runs on the
        result where it lies on ``queue``'s device, before it is read back."""
        ...


class NumpyTransform:
    """The reference transform (no device: ``queue`` is None, ``then`` is never called)."""

    name = "numpy"
    queue = None

    def forward(self, gof: np.ndarray, plan: dwt.Plan) -> np.ndarray:
        return dwt.forward(gof, plan)

    def empty(self, shape: tuple[int, ...]) -> np.ndarray:
        return np.empty(shape, np.float32)

    def inverse(
        self, coeffs: np.ndarray, plan: dwt.Plan, scale: float = 1.0, then=None, lod: int = 0, out=None
    ) -> np.ndarray:
        if then is not None:
            raise ValueError("the numpy transform has no device buffer to run `then` on")
        return dwt.inverse(coeffs, plan, lod, scale, out)


def named_transform(name: str) -> Transform:
    """A new transform of ``name`` (a ``Transform.name``: "numpy", or "opencl" on the
    default device)."""
    if name == "numpy":
        return NumpyTransform()
    if name != "opencl":
        raise ValueError(f"no transform is called {name!r}")
    from geovideo.codec.transform.dwt_cl import OpenCLTransform

    return OpenCLTransform()


def default_transform() -> Transform:
    """OpenCL where it runs, the numpy reference where it cannot: quietly without a platform;
    where a kernel does not build, with a ``cl.DeviceWarning`` if the device compiles nothing
    at all (``cl.unusable``), else a ``cl.KernelWarning`` (one of ours is broken). The codec
    still works, only slower."""
    from geovideo.codec import cl as opencl  # here, not at import: a command that decodes nothing needs no OpenCL

    if not opencl.available():
        return NumpyTransform()
    from geovideo.codec.transform.dwt_cl import OpenCLTransform

    try:
        return OpenCLTransform()
    except opencl.KernelError as e:
        reason = opencl.unusable()  # probed only now: a device that builds our kernels needs no probe
        if reason is not None:
            warnings.warn(f"{reason}; decoding on numpy instead (the README's OpenCL paragraph names another runtime)",
                          opencl.DeviceWarning, stacklevel=2)  # fmt: skip
        else:
            warnings.warn(f"{e}; decoding on numpy instead", opencl.KernelWarning, stacklevel=2)
        return NumpyTransform()
