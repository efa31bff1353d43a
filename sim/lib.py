"""The emulator's C library (firmware + host port + device models +
physics), loaded with ctypes.

Where it comes from:
- an installed rotorlink (wheel or sdist): the package's build backend
  compiled it into rotorlink/sim/_lib/ (setup.py); nothing is built at run
  time, and a missing library is an error that says how to reinstall;
- the repository checkout (an editable install): `make sim-lib` builds
  build/sim/ from mk/sim.mk, a no-op when it is up to date, so the library
  follows every edit of the C sources. The first build prints a progress line.
"""

from __future__ import annotations

import ctypes
import subprocess
import sys
import time
from pathlib import Path

from rotorlink.sim.errors import BuildError

LIB_NAME = "librotorlink_sim.so"
_HERE = Path(__file__).resolve().parent
#: Built by the package's build backend (setup.py) into the installed package.
PACKAGE_LIB = _HERE / "_lib" / LIB_NAME
#: True inside the repository checkout, where make builds the library.
CHECKOUT = (_HERE.parent / "mk" / "sim.mk").is_file() and (_HERE.parent / "Makefile").is_file()
#: The checkout's root; for an installed package, the folder that holds the
#: `rotorlink` package (a sys.path entry), so a child process started there
#: imports the same rotorlink.
ROOT = _HERE.parent if CHECKOUT else _HERE.parent.parent
#: make's output in the checkout.
REPO_LIB = ROOT / "build" / "sim" / LIB_NAME
#: The library this installation loads.
LIB_PATH = REPO_LIB if CHECKOUT else PACKAGE_LIB

RIGS = {"still": 0, "stand": 1, "coaxial": 2}
MODE_FIRMWARE, MODE_BOOTLOADER, MODE_HUNG = 0, 1, 2


def build(quiet: bool = True, strict: bool = False) -> Path:
    """The library, ready to load. In the checkout runs `make sim-lib` (a
    no-op when the library is up to date); if the rebuild fails and a
    previous build exists, warns and keeps that one unless `strict`. An
    installed package only checks that its library is there."""
    if not CHECKOUT:
        if not PACKAGE_LIB.is_file():
            raise BuildError(
                f"this rotorlink installation has no emulator library ({PACKAGE_LIB} is "
                "missing): reinstall rotorlink from its wheel, or from the sdist on a machine "
                "with a C compiler")
        return PACKAGE_LIB
    first = not LIB_PATH.exists()
    cmd = ["make", "--no-print-directory", "-C", str(ROOT), "sim-lib"]
    if quiet:
        cmd.insert(1, "-s")
    t0 = time.monotonic()
    if first:
        # the first start otherwise sits silent for the whole compile
        print(f"rotorlink: building the emulator library {LIB_PATH.relative_to(ROOT)} "
              "(first use, make sim-lib) ...", end="", file=sys.stderr, flush=True)
    try:
        res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    except OSError as e:
        if first:
            print(file=sys.stderr)
        raise BuildError(f"cannot run make to build the emulator library: {e}") from e
    if first:
        print(" done" if res.returncode == 0 else " failed",
              f"({time.monotonic() - t0:.1f} s)", file=sys.stderr, flush=True)
    if res.returncode != 0:
        if LIB_PATH.exists() and not strict:
            # the sources are mid-edit: keep running the last good build, loudly
            print(f"rotorlink-sim: warning: rebuilding {LIB_PATH.name} failed; using the "
                  f"previous build:\n{res.stderr.strip()}", file=sys.stderr)
            return LIB_PATH
        raise BuildError(f"building {LIB_PATH} failed:\n{res.stdout}{res.stderr}")
    if not LIB_PATH.exists():
        raise BuildError(f"make sim-lib succeeded but {LIB_PATH} is missing")
    return LIB_PATH


def _declare(lib: ctypes.CDLL) -> None:
    c = ctypes
    u8p = c.POINTER(c.c_uint8)
    sig: dict[str, tuple[object, list[object]]] = {
        "sim_param_count": (c.c_int, []),
        "sim_param_name": (c.c_char_p, [c.c_int]),
        "sim_param_default": (c.c_double, [c.c_int]),
        "sim_param_min": (c.c_double, [c.c_int]),
        "sim_param_max": (c.c_double, [c.c_int]),
        "sim_param_doc": (c.c_char_p, [c.c_int]),
        "sim_param_set": (c.c_int, [c.c_char_p, c.c_double]),
        "sim_param_get": (c.c_double, [c.c_char_p]),
        "sim_defaults": (None, []),
        "sim_start": (c.c_int, [c.c_int, c.c_uint64]),
        "sim_run": (c.c_int, [c.c_uint64]),
        "sim_time_us": (c.c_uint64, []),
        "sim_mode": (c.c_int, []),
        "sim_link_rx": (c.c_size_t, [c.c_char_p, c.c_size_t]),
        "sim_link_tx": (c.c_size_t, [u8p, c.c_size_t]),
        "sim_link_rx_done_us": (c.c_uint64, []),
        "sim_can_rx": (c.c_int, [c.c_uint32, c.c_char_p, c.c_uint8]),
        "sim_can_tx": (c.c_int, [c.POINTER(c.c_uint32), u8p, u8p]),
        "sim_fault": (None, [c.c_int, c.c_int, c.c_double, c.c_double, c.c_double, c.c_double]),
        "sim_clear_faults": (None, []),
        "sim_pilot": (None, [c.POINTER(c.c_uint16), c.c_int, c.c_int]),
        "sim_external_load": (None, [c.c_double, c.c_double]),
        "sim_reset": (None, [c.c_int]),
        "sim_flash_load": (c.c_int, [c.c_char_p, c.c_size_t]),
        "sim_flash": (u8p, []),
        "sim_flash_size": (c.c_size_t, []),
        "sim_rom_entries": (c.c_uint64, []),
        "sim_truth_names": (c.c_char_p, []),
        "sim_truth": (c.c_int, [c.POINTER(c.c_double), c.c_int]),
        "sim_stats_names": (c.c_char_p, []),
        "sim_stats": (c.c_int, [c.POINTER(c.c_double), c.c_int]),
    }
    for name, (res, args) in sig.items():
        fn = getattr(lib, name)
        fn.restype = res
        fn.argtypes = args


class ParamInfo:
    """One tunable of the C parameter table."""

    __slots__ = ("default", "doc", "hi", "lo", "name")

    def __init__(self, name: str, default: float, lo: float, hi: float, doc: str) -> None:
        self.name, self.default, self.lo, self.hi, self.doc = name, default, lo, hi, doc


class Engine:
    """The loaded library: one emulated board per process (the host port is
    a singleton), so create one Engine per process."""

    def __init__(self, path: Path | None = None, build_first: bool = True) -> None:
        if build_first and path is None:
            build()
        p = path or LIB_PATH
        try:
            self._lib = ctypes.CDLL(str(p))
        except OSError as e:
            raise BuildError(f"cannot load {p}: {e}") from e
        _declare(self._lib)
        lib = self._lib
        self.params: dict[str, ParamInfo] = {}
        for i in range(lib.sim_param_count()):
            name = lib.sim_param_name(i).decode()
            self.params[name] = ParamInfo(name, lib.sim_param_default(i), lib.sim_param_min(i),
                                          lib.sim_param_max(i), lib.sim_param_doc(i).decode())
        self.truth_names = [n for n in lib.sim_truth_names().decode().split(",") if n]
        self.stats_names = [n for n in lib.sim_stats_names().decode().split(",") if n]
        self._truth_buf = (ctypes.c_double * len(self.truth_names))()
        self._stats_buf = (ctypes.c_double * len(self.stats_names))()
        self._tx_buf = (ctypes.c_uint8 * 65536)()
        self._can_id = ctypes.c_uint32()
        self._can_data = (ctypes.c_uint8 * 8)()
        self._can_len = ctypes.c_uint8()
        self._flash_view: memoryview | None = None
        lib.sim_defaults()

    # parameters
    def set_param(self, name: str, value: float) -> None:
        rc = self._lib.sim_param_set(name.encode(), float(value))
        if rc == -1:
            raise KeyError(name)
        if rc == -2:
            info = self.params[name]
            raise ValueError(f"{name}: {value} outside {info.lo}..{info.hi}")

    def get_param(self, name: str) -> float:
        return float(self._lib.sim_param_get(name.encode()))

    # board
    def start(self, rig: str, seed: int) -> None:
        if self._lib.sim_start(RIGS[rig], seed & 0xFFFFFFFFFFFFFFFF) != 0:
            raise ValueError(f"unknown rig {rig!r}")

    def run(self, n_us: int) -> int:
        return int(self._lib.sim_run(n_us))

    def time_us(self) -> int:
        return int(self._lib.sim_time_us())

    def mode(self) -> int:
        return int(self._lib.sim_mode())

    def reset(self, cause: int) -> None:
        self._lib.sim_reset(cause)

    # link
    def link_rx(self, data: bytes) -> None:
        if data:
            self._lib.sim_link_rx(data, len(data))

    def link_rx_done_us(self) -> int:
        return int(self._lib.sim_link_rx_done_us())

    def link_tx(self) -> bytes:
        out = bytearray()
        while True:
            n = self._lib.sim_link_tx(self._tx_buf, len(self._tx_buf))
            if n == 0:
                return bytes(out)
            out += ctypes.string_at(self._tx_buf, n)
            if n < len(self._tx_buf):
                return bytes(out)

    def can_rx(self, can_id: int, data: bytes) -> bool:
        return self._lib.sim_can_rx(can_id, data, len(data)) == 0

    def can_tx(self) -> list[tuple[int, bytes]]:
        frames = []
        lib, cid, clen = self._lib, ctypes.byref(self._can_id), ctypes.byref(self._can_len)
        while lib.sim_can_tx(cid, self._can_data, clen):
            frames.append((self._can_id.value, bytes(self._can_data[: self._can_len.value])))
        return frames

    # faults, pilot
    def fault(self, kind: int, on: bool, a: float = 0.0, b: float = 0.0, c: float = 0.0,
              d: float = 0.0) -> None:
        self._lib.sim_fault(kind, 1 if on else 0, a, b, c, d)

    def clear_faults(self) -> None:
        self._lib.sim_clear_faults()

    def pilot(self, channels: list[int], failsafe: bool = False) -> None:
        arr = (ctypes.c_uint16 * len(channels))(*channels)
        self._lib.sim_pilot(arr, len(channels), 1 if failsafe else 0)

    def external_load(self, thrust_n: float, torque_nm: float) -> None:
        self._lib.sim_external_load(thrust_n, torque_nm)

    # flash
    def flash_load(self, image: bytes) -> None:
        if self._lib.sim_flash_load(image, len(image)) != 0:
            raise ValueError(f"image of {len(image)} bytes does not fit the flash")

    def flash_size(self) -> int:
        return int(self._lib.sim_flash_size())

    def flash_bytes(self) -> bytes:
        return ctypes.string_at(self._lib.sim_flash(), self.flash_size())

    def flash_view(self) -> memoryview:
        """The board's flash itself, writable: what the firmware's image check
        reads at boot and what the ROM bootloader model erases and programs
        (one flash, kept across every reset; only sim_start erases it)."""
        if self._flash_view is None:
            ptr = self._lib.sim_flash()
            addr = ctypes.cast(ptr, ctypes.c_void_p).value
            if addr is None:
                raise BuildError("the emulator library returned no flash")
            arr = (ctypes.c_uint8 * self.flash_size()).from_address(addr)
            self._flash_view = memoryview(arr).cast("B")
        return self._flash_view

    def rom_entries(self) -> int:
        """Entries into the ROM bootloader so far; a change starts a new ROM session."""
        return int(self._lib.sim_rom_entries())

    # observation
    def truth_flat(self) -> dict[str, float]:
        n = self._lib.sim_truth(self._truth_buf, len(self._truth_buf))
        return dict(zip(self.truth_names, self._truth_buf[:n], strict=True))

    def stats(self) -> dict[str, float]:
        n = self._lib.sim_stats(self._stats_buf, len(self._stats_buf))
        return dict(zip(self.stats_names, self._stats_buf[:n], strict=True))
