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
  for developers, so a second one (CMake, meson) would only be a copy;
- the streaming decoder's C helper, rotorlink.protocol._fastdecode (a
  CPython extension; `make proto-ext` builds it in the checkout). The codec
  falls back to its pure-Python paths where it is missing, with the same
  results, so a failed compile of it alone does not fail the install;
- the forwarder's C IMU path, rotorlink.forward._fastmav (the attitude
  filter and the IMU's MAVLink packing; `make forward-ext`), optional in the
  same way: attitude.py and mavlink.py fall back to their Python code.

The wheel is tagged for the building Python (cpXY-cpXY-PLATFORM): the helper
uses the CPython API beyond the stable ABI (it reads the decoder's instance
dict), so it is built per Python version like any extension.
"""

from __future__ import annotations

import os
import sys
from glob import glob

from setuptools import Extension, find_packages, setup
from setuptools.command.build_ext import build_ext

SIM_EXT = "rotorlink.sim._lib.librotorlink_sim"
FAST_EXT = "rotorlink.protocol._fastdecode"
FAST_SRC = "host/rotorlink/protocol/_fastdecode.c"
MAV_EXT = "rotorlink.forward._fastmav"
MAV_SRC = "host/rotorlink/forward/_fastmav.c"
OPTIONAL_EXTS = {FAST_EXT: "the decoder's C helper", MAV_EXT: "the forwarder's C IMU path"}
LIB_NAME = "librotorlink_sim.so"

# The source folders of mk/sim.mk (SIM_C_SRCS, SIM_FW_SRCS), in its order.
SRC_DIRS = ("sim/engine", "sim/models", "board/core", "board/drivers", "board/port/host")
INCLUDE_DIRS = ("board/hal", "board/core", "board/drivers", "board/port/host", "sim/engine",
                "sim/models")

# mk/sim.mk's SIM_CFLAGS without -Werror: a user's compiler (another version,
# other warnings) must not fail the install over a warning the repository's
# own -Werror build would already have stopped.
CFLAGS = ["-std=c11", "-Wall", "-Wextra", "-Wshadow", "-Wconversion", "-Wno-sign-conversion",
          "-O3", "-flto=auto", "-fno-math-errno", "-fPIC",  # as mk/sim.mk (issue 15)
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

    def build_extension(self, ext: Extension) -> None:
        if ext.name not in OPTIONAL_EXTS:
            super().build_extension(ext)
            return
        try:
            super().build_extension(ext)
        except Exception as exc:  # the Python paths do its work
            print(f"rotorlink: {OPTIONAL_EXTS[ext.name]} did not build ({exc}); its pure-Python "
                  "code is used (same results, slower)", file=sys.stderr)

    def get_ext_filename(self, fullname: str) -> str:
        # called with the dotted name and (by get_ext_fullpath) with its last part
        if fullname == SIM_EXT:
            return os.path.join(*SIM_EXT.split(".")[:-1], LIB_NAME)
        if fullname == SIM_EXT.rpartition(".")[2]:
            return LIB_NAME
        return super().get_ext_filename(fullname)

    def get_export_symbols(self, ext: Extension) -> list[str]:
        if ext.name in OPTIONAL_EXTS:
            return super().get_export_symbols(ext)
        return []  # the emulator library is no Python module: no PyInit_ to export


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
    ), Extension(
        FAST_EXT,
        sources=[FAST_SRC],
        extra_compile_args=["-std=c11", "-Wall", "-Wextra", "-O2"],
    ), Extension(
        MAV_EXT,
        sources=[MAV_SRC],
        extra_compile_args=["-std=c11", "-Wall", "-Wextra", "-O2", "-fno-math-errno"],
        libraries=["m"],
    )],
    cmdclass={"build_ext": BuildSimLib},
    # setuptools' scratch space beside make's in the shared build/ folder, not over it
    options={"build": {"build_base": "build/setuptools"}},
)
