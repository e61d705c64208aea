"""Builds the C parts (the 3D-SPECK core, geometry kernels, the connectivity block's face
walk, the inverse wavelet transform along time and in space, the stretch-adaptive
triangulation, the smoothing passes); the rest is in pyproject.toml. Compiler flags are the
interpreter's own (sysconfig): -O3 and NDEBUG with CPython's usual build, so the C asserts
run only in the sanitizer builds of tests/test_sanitizers.py. The modules use the stable ABI
(3.11's), so one wheel serves every later CPython."""

from setuptools import Extension, setup

C = "codec/c/"
ABI3 = {"py_limited_api": True, "define_macros": [("Py_LIMITED_API", "0x030B0000")]}  # one wheel for 3.11+

setup(
    ext_modules=[
        Extension(
            "geovideo.codec.speck._speck",
            sources=[C + "_speck.c", C + "speck.c", C + "speck_encode.c", C + "speck_decode.c"],
            depends=[C + "speck.h", C + "speck_internal.h", C + "rangecoder.h"],
            include_dirs=[C],
            **ABI3,
        ),
        Extension(
            "geovideo.codec.transform._dwt",
            sources=[C + "_dwt.c", C + "dwt.c"],
            depends=[C + "dwt.h"],
            include_dirs=[C],
            extra_compile_args=["-ffp-contract=off"],  # no fused multiply-adds: the numpy reference's roundings
            **ABI3,
        ),
        Extension(
            "geovideo.codec.remesh._geometry",
            sources=[C + "_geometry.c", C + "geometry.c"],
            depends=[C + "geometry.h"],
            include_dirs=[C],
            **ABI3,
        ),
        Extension(
            "geovideo.codec.source._face_walk",
            sources=[C + "_face_walk.c", C + "face_walk.c"],
            depends=[C + "face_walk.h", C + "rangecoder.h"],
            include_dirs=[C],
            **ABI3,
        ),
        Extension(
            "geovideo.codec.source._vertices",
            sources=[C + "_vertices.c", C + "vertices.c"],
            depends=[C + "vertices.h"],
            include_dirs=[C],
            extra_compile_args=["-ffp-contract=off"],  # no fused multiply-adds: the numpy twins' roundings
            **ABI3,
        ),
        Extension(
            "geovideo.codec.post._triangulate",
            sources=[C + "_triangulate.c", C + "triangulate.c"],
            depends=[C + "triangulate.h"],
            include_dirs=[C],
            **ABI3,
        ),
        Extension(
            "geovideo.codec.post._smooth",
            sources=[C + "_smooth.c", C + "smooth.c"],
            depends=[C + "smooth.h"],
            include_dirs=[C],
            extra_compile_args=["-ffp-contract=off"],  # no fused multiply-adds: the numpy reference's roundings
            **ABI3,
        ),
    ],
    options={"bdist_wheel": {"py_limited_api": "cp311"}},
)
