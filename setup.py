"""Build of the rotorlink distribution: the Python package plus the emulator's C library.

Metadata, dependencies and package data are in pyproject.toml; this file adds
what a static configuration cannot say:

- the package map: `rotorlink` is host/rotorlink, and `rotorlink.sim` is the
  repository's top-level sim/ folder. The checkout links host/rotorlink/sim
  to it, and the build follows the link: the editable install stays a plain
  path entry (host/ on sys.path, which mypy and IDEs read; an explicit map
  would need setuptools' import-hook finder, which they cannot), and the
  sdist holds the package as real files under host/rotorlink/. Where the
  link did not survive (a checkout without symlinks), sim/ is mapped
  explicitly and the result is the same package;
- the emulator library, built with setuptools' own extension build. It is
  not a Python extension module: a plain shared library that
  rotorlink.sim.lib loads with ctypes, built from the same sources and with
  the same visibility rules as `make sim-lib` (mk/sim.mk), and installed as
  rotorlink/sim/_lib/librotorlink_sim.so. setuptools rather than
  scikit-build-core or meson-python: the library is one link of C11 files
  with no dependencies and no configure step, the Python packaging is
  already setuptools, and the repository's make stays the one build system
  for developers, so a second one (CMake, meson) would only be a copy.

The wheel is tagged py3-none-PLATFORM: the library does not use the Python
C API, so one wheel per platform serves every Python 3.11+.
"""

from __future__ import annotations

import os
import sys
from glob import glob

from setuptools import Extension, find_packages, setup
from setuptools.command.bdist_wheel import bdist_wheel
from setuptools.command.build_ext import build_ext

SIM_EXT = "rotorlink.sim._lib.librotorlink_sim"
LIB_NAME = "librotorlink_sim.so"

# The source folders of mk/sim.mk (SIM_C_SRCS, SIM_FW_SRCS), in its order.
SRC_DIRS = ("sim/engine", "sim/models", "board/core", "board/drivers", "board/port/host")
INCLUDE_DIRS = ("board/hal", "board/core", "board/drivers", "board/port/host", "sim/engine",
                "sim/models")

# mk/sim.mk's SIM_CFLAGS without -Werror: a user's compiler (another version,
# other warnings) must not fail the install over a warning the repository's
# own -Werror build would already have stopped.
CFLAGS = ["-std=c11", "-Wall", "-Wextra", "-Wshadow", "-Wconversion", "-Wno-sign-conversion",
          "-fno-omit-frame-pointer", "-O2", "-fPIC",
          # only the SIM_API symbols of sim/engine/sim_api.h are exported, so no
          # firmware name (glibc exports `step`) binds to another library's
          "-fvisibility=hidden"]


def _sources() -> list[str]:
    return [f for d in SRC_DIRS for f in sorted(glob(f"{d}/*.c"))]


def _headers() -> list[str]:
    return [f for d in INCLUDE_DIRS for f in sorted(glob(f"{d}/*.h"))]


class BuildSimLib(build_ext):
    """build_ext for a ctypes library: its own file name, no PyInit_ export,
    and no build at all for an editable install of the checkout (there
    rotorlink.sim.lib runs `make sim-lib`, so the library follows every edit
    of the C sources)."""

    def _checkout(self) -> bool:
        return os.path.exists(os.path.join("mk", "sim.mk"))

    def _skip(self) -> bool:
        return bool(self.editable_mode or self.inplace) and self._checkout()

    def finalize_options(self) -> None:
        super().finalize_options()
        if self.parallel is None:
            self.parallel = os.cpu_count() or 1  # one compiler per core

    def run(self) -> None:
        if self._skip():
            print("rotorlink: editable install of the checkout: the emulator library is built "
                  "by `make sim-lib` when first used", file=sys.stderr)
            return
        super().run()

    def get_outputs(self) -> list[str]:
        return [] if self._skip() else super().get_outputs()

    def get_ext_filename(self, fullname: str) -> str:
        # called with the dotted name and (by get_ext_fullpath) with its last part
        if fullname == SIM_EXT:
            return os.path.join(*SIM_EXT.split(".")[:-1], LIB_NAME)
        if fullname == SIM_EXT.rpartition(".")[2]:
            return LIB_NAME
        return super().get_ext_filename(fullname)

    def get_export_symbols(self, ext: Extension) -> list[str]:
        return []  # not a Python module: there is no PyInit_ to export


class PlatformWheel(bdist_wheel):
    """Platform-specific (the library is native), Python-version neutral."""

    def get_tag(self) -> tuple[str, str, str]:
        _, _, plat = super().get_tag()
        return "py3", "none", plat


PACKAGE_DIR = {"": "host"}
if not os.path.isdir(os.path.join("host", "rotorlink", "sim")):
    PACKAGE_DIR["rotorlink.sim"] = "sim"

setup(
    package_dir=PACKAGE_DIR,
    packages=[*find_packages("host", include=["rotorlink*"], exclude=["rotorlink.sim*"]),
              "rotorlink.sim"],
    ext_modules=[Extension(
        SIM_EXT,
        sources=_sources(),
        depends=_headers(),
        include_dirs=list(INCLUDE_DIRS),
        define_macros=[("CFG_PLATFORM", "1")],
        undef_macros=["NDEBUG"],  # as make builds it (Python's CFLAGS define NDEBUG)
        extra_compile_args=CFLAGS,
        libraries=["m"],
    )],
    cmdclass={"build_ext": BuildSimLib, "bdist_wheel": PlatformWheel},
    # setuptools' scratch space beside make's in the shared build/ folder, not over it
    options={"build": {"build_base": "build/setuptools"}},
)
