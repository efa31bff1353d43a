"""The README's Python examples, as a user would paste them into a script;
tests/typing/test_readme_types.py checks that every ```python block of the
README is here verbatim and that this file passes `mypy --strict`.

Each example is the body of a function so that nothing runs on import."""

# ruff: noqa: F841  (the examples name what they compute, as a script would)

from __future__ import annotations


def the_library_in_20_lines() -> None:
    import rotorlink

    with rotorlink.connect("socket://127.0.0.1:PORT") as board:   # HELLO + TIMESYNC
        print(board.info.firmware, sorted(board.info.sensors))
        board.configure_output(0, "MOTOR", 1000, 2000, 1000, 1000, 1000)
        board.configure_stream("IMU", 500)                          # waits for ACK
        imu = board.subscribe("IMU")                                # typed samples
        board.set_outputs({0: 1000})
        board.arm()                  # raises RefusedSafety etc. with the reason named
        for _ in range(250):
            board.set_outputs({0: 1150})                            # unacknowledged stream
            s = imu.get(timeout=1.0)
            if s is None:                                           # none within 1 s
                break
            host_ns = board.clock.to_host_ns(s.t_board_us)          # +- clock.uncertainty_ns
            ax, ay, az = s.msg.scaled("accel")                      # m/s^2
            print(s.t_board_us, host_ns, ax, ay, az, s.msg.scaled("temp"))
        print(board.counters, board.board_counters)
    # leaving the block disarms the board and closes the port, also on Ctrl-C


def record_from_python() -> None:
    import time

    import rotorlink
    from rotorlink.protocol import decode_log

    with rotorlink.connect("socket://127.0.0.1:PORT") as board:
        with rotorlink.record(board, "run.rlog") as rec:           # in the background
            board.configure_stream("IMU", 500)
            time.sleep(5)
        print(rec.records, rec.bytes_logged)
    cap = decode_log("run.rlog")                                    # numpy, per message type
    print(cap.scaled("IMU", "accel").mean(axis=0))


def decode_a_capture() -> None:
    from rotorlink.protocol import decode_log
    cap = decode_log("flight.rlog")         # a `rotorlink log` file, or the raw bytes of a capture
    accel = cap.scaled("IMU", "accel")      # (n, 3) array in m/s^2


def the_emulator_from_python() -> None:
    from rotorlink import sim
    with sim.launch(rig="stand", seed=1, speed="max") as emu:
        print(emu.url, emu.pty)              # socket://127.0.0.1:PORT, /dev/pts/N
        print(emu.truth()["rotors"])         # ground truth of the physics
        emu.fault("imu_absent")
