"""Cython build: every .pyx under the product packages becomes an extension.

Auto-discovery keeps setup.py out of every change that adds a compiled module.
HDFRA_EXT=<prefix>[,<prefix>...] limits a build to some modules (handy when several
people rebuild different parts of the tree in place at the same time).

Extensions compile in parallel (HDFRA_JOBS, default: every core). HDFRA_REUSE_INPLACE=1
makes a wheel (or any build into build/) take an extension's in-place build (the .so
beside its .pyx, left by `build_ext --inplace` or `pip install -e .`) when it is newer
than every source of this tree it is built from (its .pyx, the .pxd it cimports, the C
headers beside them), instead of compiling it again: a tree just built in place (CI)
gives its wheel in seconds, not minutes. Cython's own includes do not count: a
reinstalled Cython does not change what a module means.
"""
import glob
import os
import shutil
import sysconfig

import numpy
from Cython.Build import cythonize
from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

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
            # the tree's root too: the plant includes the controller's generated model as
            # "hdfra_rt/core/arm_dynamics.h" (one header, its owner's)
            include_dirs=[numpy.get_include(), os.path.dirname(path), "."],
            define_macros=[("NPY_NO_DEPRECATED_API", "NPY_1_7_API_VERSION")],
            # -O3 without -ffast-math: the safety chain relies on NaN/Inf checks.
            extra_compile_args=["-O3", "-fno-math-errno"],
            libraries=["m"],
        )
    )



class BuildExt(build_ext):
    """Parallel compilation; optionally the in-place build of an unchanged extension."""

    def finalize_options(self):
        super().finalize_options()
        if self.parallel is None:
            self.parallel = int(os.environ.get("HDFRA_JOBS", "0")) or os.cpu_count() or 1

    def build_extension(self, ext):
        if os.environ.get("HDFRA_REUSE_INPLACE") == "1" and not self.inplace:
            built = os.path.join(*ext.name.split(".")) + sysconfig.get_config_var("EXT_SUFFIX")
            if os.path.exists(built) and all(os.path.getmtime(built) >= os.path.getmtime(p)
                                             for p in _tree_sources(ext.name)):
                target = self.get_ext_fullpath(ext.name)
                os.makedirs(os.path.dirname(target), exist_ok=True)
                shutil.copy2(built, target)
                return
        super().build_extension(ext)


def _tree_sources(name):
    """The files of this tree an extension is built from: its .pyx, what it cimports
    (Cython's dependency tree), the C headers in those folders and those it includes by
    their path from the root."""
    from Cython.Build.Dependencies import create_dependency_tree, parse_dependencies

    root = os.path.dirname(os.path.abspath(__file__))
    pyx = name.replace(".", os.sep) + ".pyx"
    deps = {d for d in create_dependency_tree().all_dependencies(pyx) if os.path.abspath(d).startswith(root)}
    headers = {h for d in deps for h in glob.glob(os.path.join(os.path.dirname(d) or ".", "*.h"))}
    # and the headers it names from elsewhere in the tree (cdef extern from "pkg/...h")
    for d in deps | {pyx}:
        for extern in parse_dependencies(d)[2]:
            if os.path.exists(os.path.join(root, extern)):
                headers.add(os.path.join(root, extern))
    return deps | headers | {pyx}


setup(
    cmdclass={"build_ext": BuildExt},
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
        nthreads=int(os.environ.get("HDFRA_JOBS", "0")) or os.cpu_count() or 1,
    )
)
