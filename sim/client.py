"""Start the emulator as a real subprocess and talk to its control channel:
``sim.launch(...)`` returns an :class:`EmulatorProcess` (a context manager)."""

from __future__ import annotations

import contextlib
import json
import os
import selectors
import socket
import subprocess
import sys
import tempfile
import time
import weakref
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

from rotorlink.sim.errors import ControlError, SimError
from rotorlink.sim.lib import ROOT, build
from rotorlink.sim.runner import START_PREFIX

START_TIMEOUT_S = 30.0
_built = False


def _write_params(params: Mapping[str, Any], path: Path) -> None:
    """A dict of dotted names (or nested tables) as a TOML file."""
    flat: dict[str, dict[str, Any]] = {}

    def walk(obj: Mapping[str, Any], prefix: str) -> None:
        for k, v in obj.items():
            name = f"{prefix}.{k}" if prefix else k
            if isinstance(v, Mapping):
                flat.setdefault(name, {})  # an empty table still counts ([rotor.lower])
                walk(v, name)
            else:
                table, _, key = name.rpartition(".")
                flat.setdefault(table, {})[key] = v

    walk(params, "")
    lines = []
    for table, kv in flat.items():
        if table and not kv and any(t.startswith(table + ".") for t in flat):
            continue  # a parent table with only sub-tables needs no header
        if table:
            lines.append(f"[{table}]")
        for k, v in kv.items():
            lines.append(f"{k} = {json.dumps(v)}")
        lines.append("")
    path.write_text("\n".join(lines), encoding="utf-8")


def _remove_quietly(path: Path) -> None:
    path.unlink(missing_ok=True)


class EmulatorProcess:
    """A running ``python -m rotorlink.sim``. Use as a context manager, or call stop()."""

    def __init__(self, argv: list[str], tmpdir: tempfile.TemporaryDirectory[str] | None,
                 timeout: float = START_TIMEOUT_S) -> None:
        self._tmp = tmpdir
        self.argv = argv
        fd, stderr_name = tempfile.mkstemp(prefix="rotorlink-sim-", suffix=".log")
        self._stderr_path = Path(stderr_name)
        self._stderr = os.fdopen(fd, "wb")
        # the log outlives stop() (stderr_text stays readable) but not the object:
        # a caller that never uses the context manager leaves no file behind
        self._stderr_cleanup = weakref.finalize(self, _remove_quietly, self._stderr_path)
        env = dict(os.environ)
        env["PYTHONUNBUFFERED"] = "1"
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=self._stderr,
                                     cwd=str(ROOT), env=env)
        self.info = self._read_start_line(timeout)
        self.pty: str | None = None if self.info["pty"] == "none" else self.info["pty"]
        self.url: str = self.info["tcp"]
        host, _, port = self.info["control"].rpartition(":")
        self.control: tuple[str, int] = (host, int(port))
        can = self.info.get("can", "none")
        self.can: dict[str, Any] | None = None
        if can != "none":
            iface, _, channel = can.partition(":")
            self.can = {"interface": iface, "channel": channel}
        self.pid = int(self.info.get("pid", self.proc.pid))
        self._sock: socket.socket | None = None
        self._rbuf = b""
        self._next_id = 1

    def _read_start_line(self, timeout: float) -> dict[str, str]:
        assert self.proc.stdout is not None
        sel = selectors.DefaultSelector()
        sel.register(self.proc.stdout, selectors.EVENT_READ)
        deadline = time.monotonic() + timeout
        buf = b""
        while b"\n" not in buf:
            left = deadline - time.monotonic()
            if left <= 0 or (self.proc.poll() is not None and not sel.select(0)):
                self._fail("did not print its start line" if left <= 0 else "exited at start")
            if sel.select(min(left, 0.2)):
                chunk = os.read(self.proc.stdout.fileno(), 4096)
                if not chunk:
                    self._fail("exited at start")
                buf += chunk
        sel.close()
        line = buf.split(b"\n", 1)[0].decode()
        if not line.startswith(START_PREFIX):
            self._fail(f"printed an unexpected start line {line!r}")
        items = line[len(START_PREFIX):].split()
        return dict(item.split("=", 1) for item in items if "=" in item)

    def _fail(self, what: str) -> None:
        try:
            self.proc.wait(timeout=2)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._stderr.close()
        err = self._stderr_path.read_text(errors="replace").strip()
        self._stderr_path.unlink(missing_ok=True)
        args = " ".join(self.argv[2:])
        raise SimError(f"emulator ({args}) {what} (exit code {self.proc.returncode}): "
                       f"{err or 'no output'}")

    # ---- control channel ---------------------------------------------------------------
    def request(self, cmd: str, timeout: float = 10.0, **args: Any) -> Any:
        """One control request; returns its result or raises ControlError."""
        if self._sock is None:
            try:
                self._sock = socket.create_connection(self.control, timeout=timeout)
            except OSError as e:
                raise ControlError(f"cannot reach the emulator's control channel "
                                   f"{self.control[0]}:{self.control[1]}: {e}") from e
        rid = self._next_id
        self._next_id += 1
        msg = {"cmd": cmd, "id": rid, **args}
        self._sock.settimeout(timeout)
        try:
            self._sock.sendall((json.dumps(msg) + "\n").encode())
            while True:
                while b"\n" not in self._rbuf:
                    chunk = self._sock.recv(65536)
                    if not chunk:
                        raise ControlError("the emulator closed the control channel")
                    self._rbuf += chunk
                line, self._rbuf = self._rbuf.split(b"\n", 1)
                reply = json.loads(line)
                if reply.get("id") == rid:
                    break
        except (OSError, ValueError) as e:
            raise ControlError(f"control request {cmd!r} failed: {e}") from e
        if not reply.get("ok"):
            raise ControlError(f"{cmd}: {reply.get('error')}")
        return reply.get("result")

    def truth(self) -> dict[str, Any]:
        """Ground-truth physics state (see sim/README.md)."""
        result: dict[str, Any] = self.request("truth")
        return result

    def board_time(self) -> int:
        """Board time in microseconds."""
        return int(self.request("board_time"))

    def fault(self, kind: str, duration_ms: float | None = None, **params: Any) -> dict[str, Any]:
        """Starts a fault now (board time), for duration_ms or until cleared."""
        args: dict[str, Any] = dict(params, kind=kind)
        if duration_ms is not None:
            args["duration_ms"] = duration_ms
        result: dict[str, Any] = self.request("fault", **args)
        return result

    def clear_faults(self) -> None:
        self.request("clear_faults")

    def pilot(self, channels: Sequence[int] | None = None, takeover: bool | None = None,
              failsafe: bool = False) -> None:
        """Sets the scripted pilot's sticks (us) and the takeover switch."""
        self.request("pilot", channels=None if channels is None else list(channels),
                     takeover=takeover, failsafe=failsafe)

    def load(self, thrust_n: float = 0.0, torque_nm: float = 0.0) -> None:
        """Puts a known external load on the stand's cells (a calibration
        mass: thrust_n = m g; on a lever: torque_nm = m g r); 0, 0 removes it."""
        self.request("load", thrust_n=thrust_n, torque_nm=torque_nm)

    def set_speed(self, speed: float | str) -> None:
        self.request("speed", speed=speed)

    def stats(self) -> dict[str, Any]:
        result: dict[str, Any] = self.request("stats")
        return result

    def wait_board_time(self, t_us: int, timeout: float = 30.0) -> int:
        """Polls until board time reaches t_us; returns it."""
        deadline = time.monotonic() + timeout
        while True:
            now = self.board_time()
            if now >= t_us:
                return now
            if time.monotonic() > deadline:
                raise ControlError(f"board time stuck at {now} us, waited for {t_us} us")
            time.sleep(0.005)

    @property
    def stderr_text(self) -> str:
        """What the emulator logged so far."""
        if not self._stderr.closed:
            self._stderr.flush()
        return self._stderr_path.read_text(errors="replace")

    # ---- lifetime ----------------------------------------------------------------------
    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout: float = 5.0) -> int:
        """SIGTERM, then SIGKILL after `timeout` seconds; returns the exit code."""
        if self._sock is not None:
            with contextlib.suppress(OSError):
                self._sock.close()
            self._sock = None
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self.proc.stdout is not None:
            self.proc.stdout.close()
        if not self._stderr.closed:
            self._stderr.close()
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None
        return int(self.proc.returncode)

    def __enter__(self) -> EmulatorProcess:
        return self

    def __exit__(self, t: type[BaseException] | None, v: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()
        self._stderr_cleanup()


def launch(rig: str = "stand", seed: int = 1, speed: str | float = "max",
           params: str | Path | Mapping[str, Any] | None = None, faults: Sequence[str] = (),
           extra_args: Sequence[str] = (), timeout: float = START_TIMEOUT_S,
           strict_wall: bool = False) -> EmulatorProcess:
    """Starts ``python -m rotorlink.sim`` as a subprocess and waits for its start line.

    Host-paced by default: board time never runs more than 20 ms past the
    oldest byte the link client has not read (sim/README.md "Time").
    `strict_wall=True`: board time follows the wall clock (`speed` real or N)
    whether or not the host keeps up, for tests about wall time."""
    global _built
    if not _built:
        build()  # once per process, here, so children do not race each other's builds
        _built = True
    argv = [sys.executable, "-m", "rotorlink.sim", "--no-build", "--exit-with-parent", "--rig", rig,
            "--seed", str(seed), "--speed", str(speed)]
    tmp: tempfile.TemporaryDirectory[str] | None = None
    if params is not None:
        if isinstance(params, Mapping):
            tmp = tempfile.TemporaryDirectory(prefix="rotorlink-sim-")
            path = Path(tmp.name) / "params.toml"
            _write_params(params, path)
            argv += ["--params", str(path)]
        else:
            argv += ["--params", str(params)]
    if strict_wall:
        argv.append("--strict-wall")
    for f in faults:
        argv += ["--fault", f]
    argv += list(extra_args)
    return EmulatorProcess(argv, tmp, timeout)
