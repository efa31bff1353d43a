"""The `rotorlink` subcommands as subprocesses: against the emulator, and
every bad input (one line, exit 1, no traceback unless --debug)."""

from __future__ import annotations

import json
import os
import resource
import signal
import socket
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import CLI, drop_file_override, run_cli
from peer import PtyPeer
from rotorlink.protocol.catalogue import CATALOGUE_HASH
from rotorlink.protocol.log import LogReader


def one_error_line(r: subprocess.CompletedProcess[str]) -> str:
    """The single `rotorlink: error:` line of a failed run."""
    assert r.returncode == 1, (r.returncode, r.stdout, r.stderr)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("rotorlink: error: ")
    assert "Traceback" not in r.stderr
    return lines[0]


# ------------------------------------------------------------ bad inputs


def test_no_such_port() -> None:
    line = one_error_line(run_cli(["info", "/dev/ttyNOPE0"]))
    assert "no such port: /dev/ttyNOPE0" in line


def test_unknown_scheme() -> None:
    line = one_error_line(run_cli(["info", "bluetooth://00:11"]))
    assert "unknown transport scheme 'bluetooth'" in line


def test_permission_denied_says_dialout(tmp_path: Path) -> None:
    dev = tmp_path / "ttyLOCKED"
    dev.write_bytes(b"")
    dev.chmod(0)
    line = one_error_line(run_cli(["info", str(dev)], preexec_fn=drop_file_override))
    assert f"permission denied opening {dev}" in line
    assert "dialout group" in line


def test_port_with_no_board_says_what_was_sent() -> None:
    with PtyPeer(answer=False) as peer:
        line = one_error_line(run_cli(["info", peer.path, "--timeout", "0.6"]))
        assert f"no board answered on {peer.path}" in line
        assert "sent HELLO_REQ 3 times (00 01" in line
        assert "nothing came back" in line
        assert [m.name for m in peer.received] == ["HELLO_REQ"] * 3


def test_catalogue_mismatch() -> None:
    with PtyPeer(catalogue_hash=0xCAFEF00D) as peer:
        line = one_error_line(run_cli(["info", peer.path]))
        assert f"{CATALOGUE_HASH:#010x}" in line and "0xcafef00d" in line


def test_debug_shows_the_traceback() -> None:
    r = run_cli(["--debug", "info", "/dev/ttyNOPE0"])
    assert r.returncode == 1
    assert "Traceback" in r.stderr and "NoSuchPort" in r.stderr
    assert r.stderr.rstrip().splitlines()[-1].startswith("rotorlink: error: no such port")


def test_usage_errors_exit_2() -> None:
    r = run_cli(["outputs", "--config", "0:motor:1000:2000", "-"])
    assert r.returncode == 1 and "CH:KIND:MIN:MAX" in r.stderr
    r = run_cli(["monitor", "--duration", "soon"])
    assert r.returncode == 2 and "invalid float value" in r.stderr


def test_motor_test_needs_props_off_confirmation() -> None:
    with PtyPeer() as peer:
        line = one_error_line(run_cli(["outputs", peer.path, "--test", "0", "--pulse", "1200"]))
        assert "propellers are off" in line and "--props-off" in line
        assert peer.received == []  # nothing was even opened


def test_missing_feature_is_reported_not_fatal(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from rotorlink import cli

    teleport = cli.Subcommand("teleport", "rotorlink.nonexistent.cli", "move the board")
    monkeypatch.setattr(cli, "SUBCOMMANDS", (*cli.SUBCOMMANDS, teleport))
    assert cli.main(["teleport", "--now"]) == 1
    err = capsys.readouterr().err
    assert "rotorlink: error: `rotorlink teleport` is unavailable: rotorlink.nonexistent.cli " \
        "failed to import (ModuleNotFoundError" in err
    # the others are untouched: listed, and each imports only when it runs
    parser = cli.build_parser("info")
    choices = parser._subparsers._group_actions[0].choices  # type: ignore[union-attr]
    assert {"ports", "info", "monitor", "log", "decode", "outputs", "teleport"} <= set(choices)


def test_decode_rejects_a_file_that_is_not_a_log(tmp_path: Path) -> None:
    f = tmp_path / "notes.txt"
    f.write_text("hello")
    line = one_error_line(run_cli(["decode", str(f)]))
    assert "is not a rotorlink log" in line and "--raw" in line
    line = one_error_line(run_cli(["decode", str(tmp_path / "missing.rlog")]))
    assert "cannot read" in line and "No such file" in line


# ------------------------------------------------------ against the emulator


def test_info_against_emulator(still: Any) -> None:
    r = run_cli(["info", still.url, "--json"])
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["platform"] == "HOST_EMULATOR"
    assert rep["catalogue_hash"] == f"0x{CATALOGUE_HASH:08x}"
    assert rep["status"] is not None
    assert rep["status"]["arm_state"] == "DISARMED"
    assert rep["status"]["sensors"]["IMU"] == "healthy"
    text = run_cli(["info", still.pty])
    assert text.returncode == 0, text.stderr
    assert "firmware" in text.stdout and "IMU healthy" in text.stdout


def test_ports_finds_the_emulator_pty(still: Any) -> None:
    r = run_cli(["ports", still.pty])
    assert r.returncode == 0, r.stderr
    line = next(ln for ln in r.stdout.splitlines() if ln.startswith(still.pty))
    assert "rotorlink board 0x0405" in line and "HOST_EMULATOR" in line


def test_monitor_once_shows_every_stream(still: Any) -> None:
    r = run_cli(["monitor", still.url, "--once", "--width", "220"])
    assert r.returncode == 0, r.stderr
    out = r.stdout
    for stream in ("IMU", "STATUS", "OUTPUTS"):
        assert stream in out
    assert "m/s^2" in out and "rad/s" in out
    assert "host link" in out and "board link" in out
    assert "IMU ok" in out
    imu_row = next(ln for ln in out.splitlines() if ln.startswith("│ IMU "))
    rate = float(imu_row.split("│")[2])
    assert 500 < rate < 1500  # the 1 kHz default stream


def test_log_then_decode_csv_and_npz(still: Any, tmp_path: Path) -> None:
    log = tmp_path / "run.rlog"
    r = run_cli(["log", still.url, "-o", str(log), "--duration", "1.5"])
    assert r.returncode == 0, r.stderr
    assert "the file is complete up to its last record" in r.stdout
    reader = LogReader(log)
    assert len(reader) > 10 and reader.ignored_bytes == 0
    r = run_cli(["decode", str(log)])
    assert r.returncode == 0, r.stderr
    imu_csv = tmp_path / "run.IMU.csv"
    lines = imu_csv.read_text().splitlines()
    assert lines[0].startswith("t_host_ns (ns),t_board_us (us),seq,t_us (us),accel[0] (m/s^2)")
    assert len(lines) > 500  # 1.5 s of a 1 kHz stream
    assert (tmp_path / "run.HELLO.csv").exists()  # recorded from before the handshake
    r = run_cli(["decode", str(log), "--format", "npz", "-o", str(tmp_path / "npz")])
    assert r.returncode == 0, r.stderr
    imu = np.load(tmp_path / "npz" / "run.IMU.npz")
    assert imu["accel"].shape[1] == 3
    # the still rig reads 1 g of specific force, up, in FRD axes
    assert np.median(imu["accel"][:, 2]) == pytest.approx(-9.80665, abs=0.3)
    t = imu["t_board_us"]
    assert np.all(np.diff(t) > 0)
    assert json.loads(str(imu["units"]))["accel"] == "m/s^2"


def test_log_ctrl_c_keeps_a_valid_file(still: Any, tmp_path: Path) -> None:
    log = tmp_path / "ctrlc.rlog"
    proc = subprocess.Popen(
        [*CLI, "log", still.url, "-o", str(log)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 120  # a hang guard, not a deadline
    while (not log.exists() or log.stat().st_size < 20000) and time.monotonic() < deadline:
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=20)
    assert proc.returncode == 130, err
    assert "stopped by Ctrl-C" in out and "complete up to its last record" in out
    reader = LogReader(log)
    assert reader.ignored_bytes == 0 and len(reader) > 0


FULL_DISK_BYTES = 16000
"""The "disk" the full-disk log test writes to. Small against what the still
rig sends (about 3 kB of log a second: records are compressed, and with the
reader's 20 ms pauses each is larger and packs better, 57 kB in 20 s), and the
run is long (120 s): it ends when the write fails, however fast the log grows."""


def _limit_file_size() -> None:
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (FULL_DISK_BYTES, FULL_DISK_BYTES))


def test_log_full_disk_says_so_and_keeps_valid_records(still: Any, tmp_path: Path) -> None:
    log = tmp_path / "full.rlog"
    r = run_cli(["log", still.url, "-o", str(log), "--duration", "120"],
                preexec_fn=_limit_file_size)
    line = one_error_line(r)
    assert f"{log}: write failed: File too large" in line
    assert "valid up to its last whole record" in line
    reader = LogReader(log)
    assert len(reader) > 0
    assert log.stat().st_size <= FULL_DISK_BYTES
    r = run_cli(["decode", str(log)])
    assert r.returncode == 0, r.stderr


def test_servo_output_test_reads_back(still: Any) -> None:
    r = run_cli([
        "outputs", still.url, "--config", "4:servo:1000:2000:1500:1500:1500",
        "--test", "4", "--pulse", "1800", "--time", "1", "--props-off",
    ])
    assert r.returncode == 0, r.stderr
    assert "channel 4: servo 1000-2000 us" in r.stdout and "ACK" in r.stdout
    assert "commanded 1800 us for 1.0 s" in r.stdout
    assert "read back [1500, 1800]" in r.stdout or "read back [1800]" in r.stdout
    assert "back to 1500 us" in r.stdout


def test_motor_test_arms_spins_and_disarms(stand: Any) -> None:
    r = run_cli([
        "outputs", stand.url, "--config", "0:motor:1000:2000:1000:1000:1000",
        "--test", "0", "--pulse", "1300", "--time", "1.5", "--props-off",
    ])
    assert r.returncode == 0, r.stderr
    assert "1300" in r.stdout.split("read back", 1)[1]
    assert "back to 1000 us, disarmed" in r.stdout
    truth = stand.truth()
    assert truth["outputs"][0] == 1000


def test_outputs_rejects_bad_channel_config() -> None:
    line = one_error_line(run_cli(["outputs", "-", "--config", "0:turbo:1000:2000:1500:1500:1500"]))
    assert "kind 'turbo' is not one of servo, motor, disabled" in line
    line = one_error_line(run_cli(["outputs", "-", "--config", "0:servo:1000:2000:2500:1500:1500"]))
    assert "neutral 2500 us outside 1000..2000 us" in line


def test_board_disappearing_mid_monitor() -> None:
    from rotorlink import sim

    emu = sim.launch(rig="still", seed=3, speed="real")
    with emu:
        proc = subprocess.Popen(
            [*CLI, "monitor", emu.url, "--duration", "30"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        # kill it once the monitor's session is up: HELLO_REQ and 8 TIMESYNC_REQ in
        deadline = time.monotonic() + 120  # a hang guard, not a deadline
        while emu.stats()["link_bytes_in"] < 142:
            assert time.monotonic() < deadline and proc.poll() is None, "monitor never connected"
            time.sleep(0.05)
        time.sleep(0.3)
        os.kill(emu.pid, signal.SIGKILL)
        out, err = proc.communicate(timeout=20)
    assert proc.returncode == 1, (out, err)
    assert "rotorlink: error: board lost" in err
    assert "Traceback" not in err


def test_sim_url_is_needed() -> None:
    line = one_error_line(run_cli(["info"]))
    assert "give the board's URL (or --sim RIG" in line


def test_socket_nobody_listening() -> None:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    line = one_error_line(run_cli(["monitor", f"socket://127.0.0.1:{port}", "--once"]))
    assert f"nothing listens at socket://127.0.0.1:{port}" in line



def test_killed_motor_test_is_stopped_by_the_boards_dead_man(stand: Any) -> None:
    proc = subprocess.Popen(
        [*CLI, "outputs", stand.url, "--config", "1:motor:1000:2000:1000:1000:1000",
         "--test", "1", "--pulse", "1400", "--time", "30", "--failsafe-ms", "300",
         "--props-off"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 120  # a hang guard, not a deadline
        while stand.truth()["outputs"][1] != 1400:
            assert time.monotonic() < deadline, "the motor test never drove the output"
            time.sleep(0.05)
        proc.kill()  # no chance to clean up: only the board can stop the motor
        proc.wait(timeout=5)
        t_kill = stand.board_time()
        while stand.truth()["outputs"][1] != 1000:
            assert stand.board_time() - t_kill < 2_000_000, "failsafe did not act"
            time.sleep(0.02)
        assert stand.board_time() - t_kill < 1_000_000  # within hold + failsafe, with slack
    finally:
        proc.kill()
        proc.wait()


def test_live_monitor_on_a_terminal(still: Any) -> None:
    import pty

    master, slave = pty.openpty()
    env = {**os.environ, "COLUMNS": "160", "LINES": "50", "TERM": "xterm"}
    proc = subprocess.Popen(
        [*CLI, "monitor", still.url, "--duration", "1.5"],
        stdout=slave, stderr=subprocess.PIPE, stdin=slave, env=env,
    )
    os.close(slave)
    out = b""
    try:
        while True:
            try:
                chunk = os.read(master, 65536)
            except OSError:
                break
            if not chunk:
                break
            out += chunk
    finally:
        proc.wait(timeout=20)
        os.close(master)
    assert proc.returncode == 0
    text = out.decode("utf-8", "replace")
    assert "\x1b[" in text  # drawn live with terminal escapes
    assert "rotorlink monitor" in text and "IMU" in text and "STATUS" in text


def test_info_with_sim_starts_its_own_emulator() -> None:
    r = run_cli(["info", "--sim", "still", "--json"])
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["platform"] == "HOST_EMULATOR" and rep["url"].startswith("socket://127.0.0.1:")


def test_output_rate_groups(still: Any) -> None:
    # a group with a servo channel (both, by default) runs at 50-333 Hz
    r = run_cli(["outputs", still.url, "--rate", "0:300", "--rate", "1:50"])
    assert r.returncode == 0, r.stderr
    assert "rate group 0: 300 Hz: ACK" in r.stdout and "rate group 1: 50 Hz: ACK" in r.stdout
    line = one_error_line(run_cli(["outputs", still.url, "--rate", "1:400"]))
    assert "NACK OUT_OF_RANGE" in line
    line = one_error_line(run_cli(["outputs", still.url, "--rate", "0:5000"]))
    assert "board refused CONFIG_OUTPUT_RATE" in line and "NACK OUT_OF_RANGE" in line
    line = one_error_line(run_cli(["outputs", still.url, "--rate", "fast"]))
    assert "--rate 'fast': expected GROUP:HZ" in line
