"""The installed package is the product: build the sdist and the wheel from
the repository, install each into a fresh virtual environment outside it,
and run the user's commands from an empty folder.

Offline and honest about dependencies: the sdist is built by setuptools'
own PEP 517 hooks (no isolation: the build requirement, setuptools, comes
with `.[dev]`), the wheel is built from the unpacked sdist (as `python -m
build` does), and `pip install --no-index --no-deps` puts each into a venv
whose only other packages are the repository venv's installed dependencies,
reached through a .pth file to a folder of links (so nothing downloads and
the checkout's own rotorlink is not among them). A third venv leaves out
scipy and matplotlib: the core install, where the bench's fit must name the
extra that brings them.

Select with `pytest -m packaging`; about a minute or two on two cores.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import re
import subprocess
import sys
import sysconfig
import tarfile
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

pytestmark = [pytest.mark.packaging, pytest.mark.timeout(900)]

ROOT = Path(__file__).resolve().parents[2]
PY = sys.executable
#: the repository venv's installed dependencies (this test runs in that venv)
DEPS = Path(sysconfig.get_paths()["purelib"])
#: what the core install does not have (the extras [bench], [fly], [view])
EXTRA_ONLY = ("scipy", "matplotlib", "mpl_toolkits", "pylab")

#: mk/sim.mk's source folders: every C file and header the library is built from
SIM_DIRS = ("sim/engine", "sim/models", "board/core", "board/drivers", "board/port/host",
            "board/hal")


def _strict_json(text: str) -> object:
    def refuse(name: str) -> object:
        raise ValueError(f"not strict JSON: {name}")

    return json.loads(text, parse_constant=refuse)


def _run(cmd: list[str], timeout: float = 300, **kw: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, check=False,
                          **kw)  # type: ignore[call-overload]


@dataclass
class Venv:
    path: Path
    home: Path  # an empty folder: the user's own project

    @property
    def bin(self) -> Path:
        return self.path / "bin"

    def env(self) -> dict[str, str]:
        # only what a user's shell would have; no PYTHONPATH, the venv first on PATH
        return {"PATH": f"{self.bin}{os.pathsep}/usr/local/bin:/usr/bin:/bin",
                "HOME": str(self.home), "LANG": "C.UTF-8", "COLUMNS": "120",
                "TMPDIR": os.environ.get("TMPDIR", "/tmp")}

    def run(self, *args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
        return _run([str(self.bin / args[0]), *args[1:]], timeout=timeout, cwd=self.home,
                    env=self.env())

    def python(self, code: str) -> str:
        r = self.run("python", "-c", code)
        assert r.returncode == 0, r.stderr
        return r.stdout.strip()


def _deps_dir(dest: Path, exclude: tuple[str, ...]) -> Path:
    """A folder of links to each installed dependency of the repository venv,
    less `exclude` and less the checkout's own (editable) rotorlink."""
    dest.mkdir()
    for entry in DEPS.iterdir():
        name = entry.name
        if (name.startswith(("rotorlink", "__editable__", "_rotorlink", "__pycache__"))
                or name.endswith(".pth")
                or name.lower().startswith(tuple(e.lower() for e in exclude))):
            continue
        (dest / name).symlink_to(entry)
    return dest


def _make_venv(base: Path, dist: Path, exclude: tuple[str, ...] = ()) -> Venv:
    path = base / "venv"
    r = _run([PY, "-m", "venv", "--without-pip", str(path)])
    assert r.returncode == 0, r.stderr
    deps = _deps_dir(base / "deps", exclude)
    purelib = _run([str(path / "bin" / "python"), "-c",
                    "import sysconfig; print(sysconfig.get_paths()['purelib'])"]).stdout.strip()
    Path(purelib, "_deps.pth").write_text(f"{deps}\n")
    # the repository venv's pip installs into the new venv (it has none of its own)
    r = _run([PY, "-m", "pip", "--python", str(path / "bin" / "python"), "install", "-q",
              "--no-index", "--no-deps", "--no-build-isolation", str(dist)], timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    home = base / "project"
    home.mkdir()
    return Venv(path, home)


@pytest.fixture(scope="module")
def dists(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("dist")
    r = _run([PY, "-c", "import sys; from setuptools import build_meta as b; "
              "print(b.build_sdist(sys.argv[1]))", str(out)], cwd=ROOT)
    assert r.returncode == 0, r.stderr
    sdist = out / r.stdout.strip().splitlines()[-1]
    unpacked = tmp_path_factory.mktemp("sdist")
    with tarfile.open(sdist) as tar:
        tar.extractall(unpacked, filter="data")
    (src,) = unpacked.iterdir()
    r = _run([PY, "-c", "import sys; from setuptools import build_meta as b; "
              "print(b.build_wheel(sys.argv[1]))", str(out)], cwd=src, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    wheel = out / r.stdout.strip().splitlines()[-1]
    return {"sdist": sdist, "wheel": wheel}


@pytest.fixture(scope="module", params=["wheel", "sdist"])
def venv(request: pytest.FixtureRequest, dists: dict[str, Path],
         tmp_path_factory: pytest.TempPathFactory) -> Iterator[Venv]:
    """A fresh venv with the wheel, or with the sdist (pip compiles it)."""
    yield _make_venv(tmp_path_factory.mktemp(request.param), dists[request.param])


@pytest.fixture(scope="module")
def core_venv(dists: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Venv:
    """The wheel without the extras' packages."""
    return _make_venv(tmp_path_factory.mktemp("core"), dists["wheel"], exclude=EXTRA_ONLY)


# ------------------------------------------------------------ what is in them


def test_sdist_carries_every_c_source_and_no_tests(dists: dict[str, Path]) -> None:
    with tarfile.open(dists["sdist"]) as tar:
        names = {n.split("/", 1)[1] for n in tar.getnames() if "/" in n}
    for d in SIM_DIRS:
        for f in (ROOT / d).iterdir():
            if f.suffix in (".c", ".h"):
                assert f"{d}/{f.name}" in names, f"{d}/{f.name} missing from the sdist"
    assert {"LICENSE", "README.md", "setup.py", "pyproject.toml", "PKG-INFO"} <= names
    assert "host/rotorlink/fly/reference_mission.waypoints" in names
    assert not [n for n in names if n.startswith(("tests/", "build/", ".venv/"))]
    # the Python package once, under host/ (sim/ holds only C)
    assert not [n for n in names if n.startswith("sim/") and n.endswith(".py")]
    assert "host/rotorlink/sim/lib.py" in names


def test_wheel_holds_the_library_and_the_package_data(dists: dict[str, Path]) -> None:
    wheel = dists["wheel"]
    # tagged for this Python: the decoder's C helper is a CPython extension
    tag = f"cp{sys.version_info.major}{sys.version_info.minor}"
    assert re.fullmatch(rf"rotorlink-[\d.]+-{tag}-{tag}-linux_\w+\.whl", wheel.name), wheel.name
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        meta = z.read(next(n for n in names if n.endswith(".dist-info/METADATA"))).decode()
    assert "rotorlink/sim/_lib/librotorlink_sim.so" in names
    assert [n for n in names if re.fullmatch(r"rotorlink/protocol/_fastdecode\.cpython-.*\.so", n)]
    assert [n for n in names if re.fullmatch(r"rotorlink/forward/_fastmav\.cpython-.*\.so", n)]
    assert {"rotorlink/py.typed", "rotorlink/sim/py.typed", "rotorlink/fly/coaxial.toml",
            "rotorlink/fly/reference_mission.waypoints",
            "rotorlink/bench/profiles/step.toml"} <= names
    assert not [n for n in names if n.startswith(("sim/", "board/", "tests/"))], \
        "no top-level package but rotorlink"
    assert not [n for n in names if n.endswith(".c")]
    top = {n.split("/")[0] for n in names if not n.startswith("rotorlink-")}
    assert top == {"rotorlink"}
    # metadata: MIT with its file, classifiers, URLs, and scipy/matplotlib only as extras
    assert "License-Expression: MIT" in meta
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names)
    assert "Classifier: Typing :: Typed" in meta and "Project-URL: Source" in meta
    requires = [ln for ln in meta.splitlines() if ln.startswith("Requires-Dist:")]
    for extra_only in ("scipy", "matplotlib"):
        for ln in requires:
            if ln.split()[1].startswith(extra_only):
                assert "extra ==" in ln, ln
    for extra in ("bench", "fly", "view", "full", "dev"):
        assert f"Provides-Extra: {extra}" in meta


def _exports(lib: Path) -> set[str]:
    r = _run(["nm", "-D", "--defined-only", str(lib)])
    assert r.returncode == 0, r.stderr
    return {ln.split()[-1] for ln in r.stdout.splitlines() if ln.strip()}


def test_wheel_library_exports_what_make_sim_lib_exports(dists: dict[str, Path],
                                                         tmp_path: Path) -> None:
    from rotorlink.sim import lib

    with zipfile.ZipFile(dists["wheel"]) as z:
        z.extract("rotorlink/sim/_lib/librotorlink_sim.so", tmp_path)
    packaged = _exports(tmp_path / "rotorlink/sim/_lib/librotorlink_sim.so")
    made = _exports(lib.build(strict=True))
    assert packaged == made
    # -fvisibility=hidden: the SIM_API functions and nothing of the firmware
    assert packaged and all(s.startswith("sim_") for s in packaged), packaged


# ------------------------------------------------------- the user's commands


def test_version_help_and_where_it_runs_from(venv: Venv) -> None:
    r = venv.run("rotorlink", "--version")
    assert r.returncode == 0, r.stderr
    version = importlib.metadata.version("rotorlink")
    m = re.fullmatch(r"rotorlink (\S+) \(firmware (\S+), protocol (\d+), catalogue 0x[0-9a-f]{8}\)",
                     r.stdout.strip())
    assert m, r.stdout
    assert m.group(1) == version == m.group(2)
    assert venv.python("import importlib.metadata as m; print(m.version('rotorlink'))") == version
    r = venv.run("python", "-m", "rotorlink", "--help")
    assert r.returncode == 0, r.stderr
    for command in ("info", "monitor", "log", "decode", "bench", "fly", "sim", "flash", "view"):
        assert re.search(rf"^\s+{command}\s+\S", r.stdout, re.M), command
    # the installed package, its own library, no checkout anywhere
    where = venv.python("import rotorlink, rotorlink.sim.lib as l; "
                        "print(rotorlink.__file__, l.LIB_PATH, l.CHECKOUT)").split()
    assert where[0].startswith(str(venv.path)) and where[1].startswith(str(venv.path))
    assert where[2] == "False"
    # the decoder's C helper came with it and is the stream decoder's feed
    assert venv.python("import rotorlink.protocol.codec as c; print(c._FAST is not None, "
                       "c._FAST.__file__.startswith(c.__file__.rsplit('/', 1)[0]))") == "True True"
    assert venv.python("import importlib.util as u; print(u.find_spec('sim'))") == "None"


def test_sim_runs_from_the_installed_library(venv: Venv) -> None:
    r = venv.run("rotorlink", "sim", "--rig", "stand", "--duration", "2")
    assert r.returncode == 0, r.stderr
    assert re.match(r"rotorlink-sim: pty=/dev/pts/\d+ tcp=socket://127\.0\.0\.1:\d+ ", r.stdout)
    assert "stopped at board time 2.000 s" in r.stderr
    assert "make" not in r.stderr and "building" not in r.stderr


def test_monitor_once(venv: Venv) -> None:
    r = venv.run("rotorlink", "monitor", "--sim", "stand", "--once")
    assert r.returncode == 0, r.stderr
    assert "HOST_EMULATOR" in r.stdout and "IMU" in r.stdout and "LOADCELL" in r.stdout
    r = venv.run("rotorlink", "monitor", "--sim", "stand", "--once", "--json")
    assert r.returncode == 0, r.stderr
    snap = _strict_json(r.stdout)
    assert isinstance(snap, dict)
    assert snap["board"]["platform"] == "HOST_EMULATOR"
    assert snap["streams"]["IMU"]["count"] > 0 and snap["streams"]["IMU"]["rate_hz"] > 0


def test_bench_profiles_are_packaged(venv: Venv) -> None:
    r = venv.run("rotorlink", "bench", "profiles")
    assert r.returncode == 0, r.stderr
    names = {ln.split()[0]: ln for ln in r.stdout.splitlines() if ln.strip()}
    assert {"step", "ramp", "grid", "coaxial"} <= set(names), r.stdout
    assert str(venv.path) in names["step"]  # read from the installed package


CALIBRATE = """
from rotorlink import sim
from rotorlink.bench.calibration import DEFAULT_PATH, G0, calibrate, tare
from rotorlink.board import connect

# the emulated stand of `--sim stand` (same seed), with known masses on its cells
with sim.launch(rig="stand", seed=1, speed=20, extra_args=("--pace-lead-ms", "5")) as emu:
    with connect(emu.url, timeout=5.0) as board:
        tare(board, DEFAULT_PATH, seconds=1.0)
        calibrate(board, 0.2, 0, DEFAULT_PATH, ready=lambda m: emu.load(0.2 * G0, 0.0))
        calibrate(board, 0.05, 1, DEFAULT_PATH, arm_m=0.1,
                  ready=lambda m: emu.load(0.0, 0.05 * G0 * 0.1))
print(DEFAULT_PATH)
"""


def test_bench_step_with_fit(venv: Venv) -> None:
    cal = venv.python(CALIBRATE)
    assert (venv.home / cal).is_file()
    r = venv.run("rotorlink", "bench", "step", "-", "--sim", "stand", "--yes", "--fit",
                 "--levels", "30,40,50", "-o", "step.csv")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "run complete" in r.stdout
    assert re.search(r"k_T", r.stdout), r.stdout
    summary = _strict_json((venv.home / "step.json").read_text())
    assert isinstance(summary, dict)
    assert (venv.home / "step.csv").stat().st_size > 1000


def test_fly_the_packaged_mission_and_decode_its_log(venv: Venv) -> None:
    mission = venv.python("import importlib.resources as r; "
                          "print(r.files('rotorlink.fly') / 'reference_mission.waypoints')")
    assert mission.startswith(str(venv.path))
    r = venv.run("rotorlink", "fly", "-", "--sim", "coaxial", mission, "--log-dir", "flight",
                 "--json", timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    result = _strict_json(r.stdout)
    assert isinstance(result, dict)
    assert 0 <= result["landed_from_home_m"] < 2.0
    assert len(result["height_rms_m"]) >= 3
    log = venv.home / "flight" / "board.rlog"
    assert (venv.home / "flight" / "truth.csv").exists()
    r = venv.run("rotorlink", "decode", str(log))
    assert r.returncode == 0, r.stderr
    imu = venv.home / "flight" / "board.IMU.csv"
    header, *rows = imu.read_text().splitlines()
    assert "t_board_us" in header and "accel[0] (m/s^2)" in header
    assert len(rows) > 1000


# ------------------------------------------------------------ the core install


def test_core_install_runs_and_names_the_missing_extra(core_venv: Venv) -> None:
    assert core_venv.python("import importlib.util as u; print(u.find_spec('scipy'), "
                            "u.find_spec('matplotlib'))") == "None None"
    r = core_venv.run("rotorlink", "sim", "--rig", "still", "--duration", "0.5",
                      "--speed", "max")
    assert r.returncode == 0, r.stderr
    assert core_venv.python("import rotorlink.protocol, rotorlink.board; print('ok')") == "ok"
    (core_venv.home / "run.csv").write_text("t\n")
    r = core_venv.run("rotorlink", "bench", "fit", "run.csv")
    assert r.returncode == 1
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert lines == ["rotorlink: error: `rotorlink bench` needs scipy, which is not installed: "
                     "pip install 'rotorlink[bench]'"], r.stderr
