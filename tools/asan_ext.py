"""A pytest plugin (``-p asan_ext``, tools/ on PYTHONPATH) for `make
test-ext-asan`: the package's optional C extensions are imported from
ROTORLINK_ASAN_EXT_DIR, where that target builds them with AddressSanitizer
and UBSan, instead of from the checkout (whose builds the rest of the suite
uses). The session stops at once if a sanitized build is missing or the
checkout's was imported anyway: a run that tested the unsanitized code must
not pass."""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import importlib.util
import os
import sys
from types import ModuleType

import pytest

MODULES = ("rotorlink.protocol._fastdecode", "rotorlink.forward._fastmav")
DIR = os.environ.get("ROTORLINK_ASAN_EXT_DIR", "")
SUFFIX = importlib.machinery.EXTENSION_SUFFIXES[0]


def _path(name: str) -> str:
    return os.path.join(DIR, name.rsplit(".", 1)[1] + SUFFIX)


class _SanitizedFirst(importlib.abc.MetaPathFinder):
    def find_spec(self, name: str, path: object = None,
                  target: ModuleType | None = None) -> importlib.machinery.ModuleSpec | None:
        if name not in MODULES:
            return None
        return importlib.util.spec_from_file_location(name, _path(name))


def pytest_configure(config: pytest.Config) -> None:
    missing = [m for m in MODULES if not DIR or not os.path.exists(_path(m))]
    if missing:
        raise pytest.UsageError(f"asan_ext: no sanitized build of {', '.join(missing)} in "
                                f"ROTORLINK_ASAN_EXT_DIR={DIR!r}")
    sys.meta_path.insert(0, _SanitizedFirst())
    for name in MODULES:
        mod = importlib.import_module(name)
        if os.path.dirname(mod.__file__ or "") != os.path.abspath(DIR):
            raise pytest.UsageError(f"asan_ext: {name} came from {mod.__file__}, not {DIR}")
