"""Build the optional C kernels of rlmpc.affine; the package works without them."""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "rlmpc._native.affine",
            sources=["src/rlmpc/_native/affine.c"],
            extra_compile_args=["-O3"],
            optional=True,  # no compiler: fall back to the NumPy kernels
        )
    ]
)
