"""Builds the C parts (the 3D-SPECK core, geometry kernels, the stretch-adaptive triangulation);
the rest is in pyproject.toml."""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "geovideo.codec.speck._speck",
            sources=["codec/c/_speck.c", "codec/c/speck.c"],
            depends=["codec/c/speck.h", "codec/c/rangecoder.h"],
            include_dirs=["codec/c"],
            extra_compile_args=["-O3", "-std=c11", "-Wall", "-Wextra"],
        ),
        Extension(
            "geovideo.codec.remesh._geometry",
            sources=["codec/c/_geometry.c"],
            extra_compile_args=["-O3", "-std=c11", "-Wall", "-Wextra"],
        ),
        Extension(
            "geovideo.codec.post._triangulate",
            sources=["codec/c/_triangulate.c"],
            extra_compile_args=["-O3", "-std=c11", "-Wall", "-Wextra"],
        ),
    ]
)
