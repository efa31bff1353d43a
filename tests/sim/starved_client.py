"""A link client run as its own process by test_host_pace.py: it opens the
emulator's link (URL or pty path, argv[1]), arms the board and streams
SET_OUTPUTS while it reads, prints "armed", and goes on until a line arrives
on stdin; then it prints one JSON line: the last STATUS's arm state and
failsafe count, and the frames it decoded. The test starves it with SIGSTOP."""

from __future__ import annotations

import json
import os
import select
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from simlink import ARM_MAGIC, Link

PULSES = [1000, 1000, 1500, 1500, 1500, 1500, 1500, 1500]


def main() -> int:
    ln = Link(sys.argv[1])
    ln.hello()
    ln.outputs(PULSES)
    if ln.command("ARM", magic=ARM_MAGIC).name != "ACK":
        print(json.dumps({"error": "ARM refused"}), flush=True)
        return 1
    ln.errors.clear()  # a pty opened mid-stream starts inside a frame
    print("armed", flush=True)
    frames = 0
    status = None
    while not select.select([sys.stdin], [], [], 0)[0]:
        for m in ln.messages(0.002):
            frames += 1
            if m.name == "STATUS":
                status = m
        ln.outputs(PULSES)
    st = ln.wait_for("STATUS")
    print(json.dumps({"arm_state": st.arm_state, "failsafe_events": st.failsafe_events,
                      "frames": frames, "seen_status": status is not None,
                      "decode_errors": len(ln.errors)}), flush=True)
    ln.close()
    time.sleep(0.05)
    return 0


if __name__ == "__main__":
    sys.exit(main())
