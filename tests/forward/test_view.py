"""`rotorlink view`: raw and MAVLink streams from the emulator, rendered
headless to a PNG that must have content in every panel."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fwd_helpers import free_udp_port, run_cli, start_cli
from rotorlink.protocol import Encoder
from rotorlink.view import ViewState, parse_listen


def png_has_content(path: Path) -> None:
    import matplotlib.image

    img = matplotlib.image.imread(str(path))
    assert img.shape[0] >= 600 and img.shape[1] >= 900
    gray = img[..., :3].mean(axis=2)
    # plenty of non-white pixels (lines, text), and many distinct colours (the traces)
    assert (gray < 0.9).mean() > 0.02
    colours = np.unique((img[..., :3] * 255).astype(np.uint8).reshape(-1, 3), axis=0)
    assert len(colours) > 200


@pytest.mark.parametrize("fmt", ["raw", "mavlink"])
def test_view_renders_forwarded_stream(coaxial: Any, tmp_path: Path, fmt: str) -> None:
    port = free_udp_port()
    png = tmp_path / f"view-{fmt}.png"
    viewer = start_cli(["view", "--listen", f"127.0.0.1:{port}", "--png", str(png),
                        "--duration", "10"])
    try:
        # forward only once the viewer listens (its start-up takes what the machine allows);
        # its 10 s leave the forwarder's start-up and 2.5 s of forwarding room on a busy one
        assert viewer.stderr is not None
        head = ""
        while f"listening on 127.0.0.1:{port}" not in head:
            line = viewer.stderr.readline()
            assert line, f"the viewer exited: {head}"
            head += line
        r = run_cli(["forward", coaxial.url, "--to", f"127.0.0.1:{port}", "--format", fmt,
                     "--duration", "2.5"])
        assert r.returncode == 0, r.stderr
        _, err = viewer.communicate(timeout=60)
    finally:
        viewer.kill()
    assert viewer.returncode == 0, err
    line = next(ln for ln in err.splitlines() if "datagrams" in ln)
    n_messages = int(line.split("datagrams, ")[1].split()[0])
    lost = int(line.split("messages, ")[1].split()[0])
    # a stream, every message of it (how many depends on the board's pace, not checked here)
    assert n_messages > 200 and lost == 0, line
    assert png.exists()
    png_has_content(png)


def test_view_state_counts_loss_and_errors() -> None:
    st = ViewState()
    enc = Encoder()
    frames = [enc.encode("IMU", t_us=1000 * i, accel=(0, 0, -2048), gyro=(0, 0, 0), temp=0)
              for i in range(10)]
    for i, f in enumerate(frames):
        if i != 4:  # one datagram lost
            st.feed(f, i * 0.001, "a")
    st.feed(b"\x05garbage\x00", 0.02, "a")
    st.feed(b"\xfd\x03junk", 0.03, "b")
    series, link, _ = st.snapshot()
    assert link.messages == 9 and link.lost == 1
    assert link.errors >= 1
    assert link.formats == {"raw", "mavlink"}
    assert abs(series["az"][-1][1] + 9.80665) < 1e-9
    assert abs(series["roll"][-1][1]) < 1e-6


def test_view_bad_arguments(tmp_path: Path) -> None:
    r = run_cli(["view", "--listen", "127.0.0.1:notaport"])
    assert r.returncode == 1 and "is not a number" in r.stderr
    r = run_cli(["view", "--listen", "5000", "--png", str(tmp_path / "x.png")])
    assert r.returncode == 1 and "--png needs --duration" in r.stderr
    r = run_cli(["view", "--listen", "203.0.113.9:5000", "--png", "x.png", "--duration", "1"])
    assert r.returncode == 1 and "cannot listen on 203.0.113.9:5000" in r.stderr
    assert parse_listen("7000") == ("0.0.0.0", 7000)
    assert parse_listen("[::1]:7000") == ("::1", 7000)


@pytest.mark.parametrize("fmt", ["raw", "mavlink"])
def test_view_gets_bench_values_from_the_stand(stand: Any, fmt: str, tmp_path: Path) -> None:
    import rotorlink
    from rotorlink import forward
    from rotorlink.view import Listener, render_png

    with Listener(("127.0.0.1", 0)) as lis:
        with rotorlink.connect(stand.url) as board:
            sub = board.subscribe(["LOADCELL", "POWER"], maxlen=10000)
            with forward.attach(board, [f"127.0.0.1:{lis.address[1]}"], fmt):
                time.sleep(1.5)
            samples = sub.drain()
        time.sleep(0.2)
        series, link, _ = lis.state.snapshot()
        out = render_png(lis.state, tmp_path / "stand.png")
    assert link.lost == 0 and link.errors == 0 and link.formats == {fmt}
    for name in ("thrust", "torque", "rpm0", "rpm1", "voltage", "ax", "roll", "out0"):
        assert series[name], f"no {name} from a {fmt} stream"
    thrust = {round(float(s.msg.field("value")[0]), 3) for s in samples if s.name == "LOADCELL"}
    assert {round(v, 3) for _, v in series["thrust"]} <= thrust
    volts = [s.msg.field("voltage") / 1000 for s in samples if s.name == "POWER"]
    assert abs(series["voltage"][-1][1] - volts[-1]) < 0.01
    png_has_content(out)
