"""Cython build: every .pyx under the product packages becomes an extension.

Auto-discovery keeps setup.py out of every change that adds a compiled module.
HDFRA_EXT=<prefix>[,<prefix>...] limits a build to some modules (handy when several
people rebuild different parts of the tree in place at the same time).
"""
import glob
import os

import numpy
from Cython.Build import cythonize
from setuptools import Extension, setup

PACKAGES = ("hdfra_rt", "hil", "firmware_model")
only = [p for p in os.environ.get("HDFRA_EXT", "").split(",") if p]

sources = sorted(
    path
    for pkg in PACKAGES
    for path in glob.glob(f"{pkg}/**/*.pyx", recursive=True)
)
extensions = []
for path in sources:
    name = path[: -len(".pyx")].replace(os.sep, ".")
    if only and not any(name.startswith(prefix) for prefix in only):
        continue
    extensions.append(
        Extension(
            name,
            [path],
            include_dirs=[numpy.get_include(), os.path.dirname(path)],
            define_macros=[("NPY_NO_DEPRECATED_API", "NPY_1_7_API_VERSION")],
            # -O3 without -ffast-math: the safety chain relies on NaN/Inf checks.
            extra_compile_args=["-O3", "-fno-math-errno"],
            libraries=["m"],
        )
    )

setup(
    ext_modules=cythonize(
        extensions,
        compiler_directives={
            "language_level": 3,
            "boundscheck": False,
            "wraparound": False,
            "cdivision": True,
            "initializedcheck": False,
            "embedsignature": True,
        },
        quiet=True,
    )
)
