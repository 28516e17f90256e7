"""Build configuration beyond pyproject.toml: the optional compiled kernel.

``pip install -e .`` (``make venv``) compiles ``dem_strain._kernel`` from C with the
system's compiler. It is optional: without a compiler the build goes on and dem_strain
uses its numpy code paths (dem_strain.kernel)."""

from setuptools import Extension, setup

setup(ext_modules=[Extension(
    "dem_strain._kernel", ["src/dem_strain/_kernel.c"], depends=["src/dem_strain/_pow5.h", "src/dem_strain/_kernel_frames.h"],
    # no FMA contraction or fast-math: the parse must be correctly rounded
    extra_compile_args=["-O2", "-ffp-contract=off", "-fno-fast-math", "-pthread"],
    extra_link_args=["-pthread"], optional=True)])
