"""The `rotorlink` command's start-up: what `--help` imports, global options
anywhere on the line, and Ctrl-C at every stage (real subprocesses, real
SIGINT to the process group as a terminal sends it).

The interrupts are placed by what the process reports, not by sleeping:
`python -X importtime` prints a line as each module finishes importing, so
"right after numpy imported" is a moment the test can wait for; the
emulator child appearing in /proc and forwarded datagrams arriving mark
the later stages."""

from __future__ import annotations

import argparse
import importlib
import os
import re
import selectors
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rotorlink import cli

PY = sys.executable
IMPORT_LINE = re.compile(r"^import time:\s+(?:\d+|self \[us\]) \|\s+(?:\d+|cumulative) \|(\s*)(.+)")


def imported_by(*args: str) -> set[str]:
    r = subprocess.run([PY, "-X", "importtime", "-m", "rotorlink", *args], capture_output=True,
                       text=True, timeout=120, check=False)
    assert r.returncode == 0, r.stderr
    return {m.group(2) for ln in r.stderr.splitlines() if (m := IMPORT_LINE.match(ln))}


HEAVY = ("numpy", "serial", "can", "pymavlink", "rich", "scipy", "matplotlib",
         "rotorlink.board", "rotorlink.protocol", "rotorlink.sim", "rotorlink.bench",
         "rotorlink.fly", "rotorlink.forward", "rotorlink.transport")


def test_help_imports_no_subcommand() -> None:
    mods = imported_by("--help")
    assert "rotorlink.cli" in mods
    assert not [m for m in mods if m.split(".")[0] in HEAVY or m.startswith(HEAVY)], \
        sorted(m for m in mods if m.startswith(HEAVY))
    # argparse and the interpreter's own start-up, nothing else of size
    assert len(mods) < 120, len(mods)


def test_a_subcommand_imports_only_its_own_module() -> None:
    mods = imported_by("info", "--help")
    assert "rotorlink.info" in mods and "rotorlink.board" in mods
    for other in ("rotorlink.bench", "rotorlink.fly", "rotorlink.sim", "rotorlink.flash",
                  "rotorlink.decode", "scipy", "matplotlib"):
        assert not [m for m in mods if m == other or m.startswith(other + ".")], other


def test_listing_matches_each_modules_own_help() -> None:
    for c in cli.SUBCOMMANDS:
        parser = argparse.ArgumentParser()
        sub = parser.add_subparsers()
        importlib.import_module(c.module).register(sub)
        own = {a.dest: a.help for a in sub._choices_actions}
        assert own.get(c.name) == c.help, (c.name, own.get(c.name), c.help)


def test_debug_is_accepted_anywhere() -> None:
    for line in (["--debug", "info", "/dev/ttyNOPE0"], ["info", "--debug", "/dev/ttyNOPE0"],
                 ["info", "/dev/ttyNOPE0", "--debug"]):
        r = subprocess.run([PY, "-m", "rotorlink", *line], capture_output=True, text=True,
                           timeout=120, check=False)
        assert r.returncode == 1, (line, r.stderr)
        assert "Traceback" in r.stderr and "NoSuchPort" in r.stderr, line
        assert r.stderr.rstrip().splitlines()[-1].startswith("rotorlink: error: no such port")
    r = subprocess.run([PY, "-m", "rotorlink", "info", "/dev/ttyNOPE0"], capture_output=True,
                       text=True, timeout=120, check=False)
    assert r.returncode == 1 and "Traceback" not in r.stderr
    # nested subcommands too
    r = subprocess.run([PY, "-m", "rotorlink", "bench", "fit", "/nonexistent.csv", "--debug"],
                       capture_output=True, text=True, timeout=120, check=False)
    assert r.returncode == 1 and "Traceback" in r.stderr, r.stderr


# ------------------------------------------------------------------- Ctrl-C


def test_main_from_python_puts_the_callers_sigint_handler_back(
        capsys: pytest.CaptureFixture[str]) -> None:
    def mine(signum: int, frame: object) -> None:
        raise AssertionError("not called")

    before = signal.signal(signal.SIGINT, mine)
    try:
        assert cli.main(["info", "/dev/ttyNOPE0"]) == 1
        assert signal.getsignal(signal.SIGINT) is mine
    finally:
        signal.signal(signal.SIGINT, before)
    assert "rotorlink: error: no such port" in capsys.readouterr().err


class Cli:
    """`python -X importtime -m rotorlink ARGS` in its own process group."""

    def __init__(self, *args: str) -> None:
        self.proc = subprocess.Popen([PY, "-X", "importtime", "-m", "rotorlink", *args],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     start_new_session=True)
        assert self.proc.stderr is not None
        os.set_blocking(self.proc.stderr.fileno(), False)
        self.err = b""
        self.children: set[int] = set()

    def _read(self, timeout: float) -> None:
        assert self.proc.stderr is not None
        with selectors.DefaultSelector() as sel:
            sel.register(self.proc.stderr, selectors.EVENT_READ)
            if sel.select(timeout):
                self.err += self.proc.stderr.read() or b""

    def wait_for_import(self, module: str, timeout: float = 120) -> None:
        deadline = time.monotonic() + timeout
        pat = re.compile(rb"\| +" + re.escape(module.encode()) + rb"\n")
        while not pat.search(self.err):
            assert self.proc.poll() is None, self.err.decode()
            assert time.monotonic() < deadline, f"{module} never imported"
            self._read(0.5)

    def _kids(self) -> set[int]:
        try:
            with open(f"/proc/{self.proc.pid}/task/{self.proc.pid}/children") as f:
                return {int(p) for p in f.read().split()}
        except OSError:
            return set()

    def wait_for_child(self, timeout: float = 120) -> None:
        deadline = time.monotonic() + timeout
        while not self.children:
            assert self.proc.poll() is None, self.err.decode()
            assert time.monotonic() < deadline, "no emulator child started"
            self.children = self._kids()
            self._read(0.01)

    def interrupt(self, times: int = 1) -> None:
        for _ in range(times):
            os.killpg(self.proc.pid, signal.SIGINT)  # as Ctrl-C in a terminal: the whole group

    def finish(self) -> tuple[int, list[str]]:
        try:
            _, err = self.proc.communicate(timeout=120)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
        self.err += err
        lines = [ln for ln in self.err.decode().splitlines()
                 if ln.strip() and not IMPORT_LINE.match(ln)]
        return self.proc.returncode, lines

    def children_gone(self, timeout: float = 60) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if not [p for p in self.children if Path(f"/proc/{p}").exists()
                    and "Z" not in Path(f"/proc/{p}/stat").read_text().split()[2]]:
                return True
            time.sleep(0.05)
        return False


@pytest.mark.parametrize("stage", ["rotorlink.cliutil", "numpy", "rotorlink.board",
                                   "rotorlink.monitor", "rotorlink.sim.client"])
def test_ctrl_c_while_starting(stage: str) -> None:
    # three times each: where exactly the interrupt lands after the stage
    # varies, and one in five landed where CPython once turned it into a
    # death by SIGINT (-2) or an import error (see cli._exit_after_interrupt)
    for _ in range(3):
        run = Cli("monitor", "--sim", "stand")
        run.wait_for_import(stage)
        run.interrupt()
        rc, lines = run.finish()
        assert rc == 130, lines
        assert lines == ["rotorlink: interrupted"]


def test_ctrl_c_while_the_emulator_starts() -> None:
    run = Cli("monitor", "--sim", "stand")
    run.wait_for_child()
    run.interrupt()
    rc, lines = run.finish()
    assert rc == 130, lines
    assert lines == ["rotorlink: interrupted"]
    assert run.children_gone()


def _receiving(sock: socket.socket, timeout: float = 120) -> int:
    deadline = time.monotonic() + timeout
    n = 0
    while n < 50:
        assert time.monotonic() < deadline, "no telemetry forwarded"
        try:
            sock.recv(65536)
            n += 1
        except TimeoutError:
            pass
    return n


@pytest.mark.parametrize("presses", [1, 2])
def test_ctrl_c_mid_run(presses: int) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(0.5)
        port = sock.getsockname()[1]
        run = Cli("monitor", "--sim", "stand", "--forward", f"127.0.0.1:{port}")
        try:
            _receiving(sock)  # the session is open and telemetry flows
            run.children = run._kids()
        finally:
            run.interrupt(presses)
        rc, lines = run.finish()
    assert rc == 130, lines
    # the dashboard's final snapshot goes to stdout; stderr has the one line
    assert lines == ["rotorlink: interrupted"]
    assert run.children_gone()
