"""OpenCL, in one place: which device (``GEOVIDEO_CL_DEVICE``), a queue on it, and programs
built once per context.

``GEOVIDEO_CL_DEVICE`` is a substring of the platform or device name (``"pthread"``,
``"NVIDIA"``), or ``"P:D"`` platform and device indices. Unset, the first GPU is taken,
else the first device of any kind. A kernel that does not build raises ``KernelError``;
``unusable`` then says whether the device compiles nothing at all (the codec falls back to
numpy there, as where no platform exists) or one of the codec's kernels is at fault.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path

import pyopencl as cl

from geovideo.codec.errors import DeviceError

DEVICE_ENV = "GEOVIDEO_CL_DEVICE"


class KernelError(RuntimeError):
    """An OpenCL program of the codec did not build on the chosen device."""


class KernelWarning(UserWarning):
    """The codec runs on numpy because its OpenCL kernels did not build (see ``KernelError``)."""


class DeviceWarning(UserWarning):
    """The codec runs on numpy because the OpenCL device here compiles no kernel (``unusable``)."""


def available() -> bool:
    """Whether any OpenCL platform with a device exists here."""
    try:
        return any(p.get_devices() for p in cl.get_platforms())
    except cl.Error:  # the ICD loader finds no platform at all
        return False


PROBE = "kernel void probe(global float *a) { a[0] = 1.0f; }"


def unusable() -> str | None:
    """Why OpenCL cannot run the codec here, or None: no platform, or a device (the one
    ``choose_device`` takes) that compiles not even a one-line kernel, as PoCL's LLVM does
    not on CPUs newer than itself. It builds a probe, so callers ask only once a kernel of
    theirs has failed; checked once per ``GEOVIDEO_CL_DEVICE``. A device that variable
    names and is not there is a ``DeviceError``."""
    return _unusable(os.environ.get(DEVICE_ENV, ""))


@functools.lru_cache(maxsize=4)
def _unusable(spec: str) -> str | None:
    if not available():
        return "no OpenCL platform"
    device = choose_device(spec)
    try:
        context = cl.Context([device])
    except cl.Error as e:
        raise DeviceError(f"{device.name.strip()}: {e}") from e
    try:
        cl.Program(context, PROBE).build()
    except cl.Error as e:
        errors = [line.strip() for line in str(e).splitlines() if "error" in line.lower() and "BUILD" not in line]
        return f"{device.name.strip()} compiles no OpenCL kernel ({errors[0] if errors else 'build failed'})"
    return None


def choose_device(spec: str | None = None) -> cl.Device:
    """The OpenCL device named by ``spec`` (see the module docstring), else the default."""
    spec = os.environ.get(DEVICE_ENV, "") if spec is None else spec
    platforms = cl.get_platforms() if available() else []
    if not platforms:
        raise DeviceError("no OpenCL platform found (pip install pocl-binary-distribution)")
    devices = [(p, d) for p in platforms for d in p.get_devices()]
    if spec:
        if ":" in spec and all(part.isdigit() for part in spec.split(":")):
            pi, di = (int(v) for v in spec.split(":"))
            try:
                return platforms[pi].get_devices()[di]
            except IndexError:
                raise DeviceError(f"{DEVICE_ENV}={spec}: no such platform:device") from None
        for p, d in devices:
            if spec.lower() in p.name.lower() or spec.lower() in d.name.lower():
                return d
        names = ", ".join(f"{p.name}: {d.name}" for p, d in devices)
        raise DeviceError(f"{DEVICE_ENV}={spec!r} matches no device (have: {names})")
    gpus = [d for _, d in devices if d.type & cl.device_type.GPU]
    return (gpus or [d for _, d in devices])[0]


def queue(device: cl.Device | None = None) -> cl.CommandQueue:
    """A queue on a new context of ``device`` (``choose_device()`` by default)."""
    device = device or choose_device()
    try:
        context = cl.Context([device])
        q = cl.CommandQueue(context)
    except cl.Error as e:
        raise DeviceError(f"{device.name.strip()}: {e}") from e
    # held with the queue: Intel's CPU runtime frees a context once its last handle goes, queues or not
    q.held_context = context  # type: ignore[attr-defined]
    return q


def program(context: cl.Context, path: Path, options: tuple[str, ...] = ()) -> cl.Program:
    """The program in the file ``path`` built for ``context``; one build per context, file and
    options. ``KernelError`` (with the build log) when it does not build."""
    return _built(context, str(path), tuple(options))


@functools.lru_cache(maxsize=32)
def _built(context: cl.Context, path: str, options: tuple[str, ...]) -> cl.Program:
    try:
        return cl.Program(context, Path(path).read_text()).build(options=list(options))
    except cl.Error as e:
        raise KernelError(f"{Path(path).name} does not build on {context.devices[0].name}: {e}") from e
