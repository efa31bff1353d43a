"""Fixtures of the host tests: the emulator (the real firmware core on the
host, through `sim.launch`), a subprocess runner for the CLI, and a way to
lose the DAC capabilities so a root test run still sees EACCES."""

from __future__ import annotations

import ctypes
import os
import subprocess
import sys
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import pytest

sys.path.insert(0, str(Path(__file__).parent))

CLI = [sys.executable, "-m", "rotorlink.cli"]


@pytest.fixture(scope="module")
def still() -> Iterator[Any]:
    """The still rig at real time: the board at rest."""
    from rotorlink import sim

    with sim.launch(rig="still", seed=1, speed="real") as emu:
        yield emu


@pytest.fixture(scope="module")
def stand() -> Iterator[Any]:
    """The thrust stand at real time."""
    from rotorlink import sim

    with sim.launch(rig="stand", seed=2, speed="real") as emu:
        yield emu


def run_cli(
    args: Sequence[str],
    timeout: float = 60.0,
    preexec_fn: Callable[[], None] | None = None,
    stdin: int | None = subprocess.DEVNULL,
) -> subprocess.CompletedProcess[str]:
    """`rotorlink ARGS` in a subprocess; its exit code, stdout and stderr."""
    return subprocess.run(
        [*CLI, *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        preexec_fn=preexec_fn,
        stdin=stdin,
        env={**os.environ, "COLUMNS": "200"},
    )


class _CapHeader(ctypes.Structure):
    _fields_ = [("version", ctypes.c_uint32), ("pid", ctypes.c_int)]


class _CapData(ctypes.Structure):
    _fields_ = [
        ("effective", ctypes.c_uint32),
        ("permitted", ctypes.c_uint32),
        ("inheritable", ctypes.c_uint32),
    ]


_CAP_DAC_OVERRIDE = 1
_CAP_DAC_READ_SEARCH = 2
_PR_CAPBSET_DROP = 24
_CAP_VERSION_3 = 0x20080522


def drop_file_override() -> None:
    """preexec_fn: a root child loses CAP_DAC_OVERRIDE/READ_SEARCH (also
    across exec), so file modes apply to it as to any user."""
    if os.geteuid() != 0:
        return
    libc = ctypes.CDLL(None, use_errno=True)
    for cap in (_CAP_DAC_OVERRIDE, _CAP_DAC_READ_SEARCH):
        if libc.prctl(_PR_CAPBSET_DROP, cap, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_CAPBSET_DROP)")
    header = _CapHeader(_CAP_VERSION_3, 0)
    data = (_CapData * 2)()
    if libc.capget(ctypes.byref(header), data) != 0:
        raise OSError(ctypes.get_errno(), "capget")
    keep = ~((1 << _CAP_DAC_OVERRIDE) | (1 << _CAP_DAC_READ_SEARCH)) & 0xFFFFFFFF
    data[0].effective &= keep
    data[0].permitted &= keep
    data[0].inheritable &= keep
    if libc.capset(ctypes.byref(header), data) != 0:
        raise OSError(ctypes.get_errno(), "capset")
