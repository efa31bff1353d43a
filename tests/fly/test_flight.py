"""Closed-loop flights on the emulator's coaxial rig in lockstep: the
reference mission (through the real `rotorlink fly - --sim coaxial` CLI),
reproducibility, and the faults (link drop, GPS loss, a controller that
raises). Every check is on board time or the emulator's truth; a loaded
machine only makes a flight take longer."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from rotorlink.fly.control import Command, PidController, Reference
from rotorlink.fly.estimator import State

from tests.fly.conftest import (
    fly_on_emulator,
    held_height_errors,
    rms,
    short_mission,
)

pytestmark = pytest.mark.timeout(900)
EXE = str(Path(sys.executable).with_name("rotorlink"))


@pytest.fixture(scope="module")
def reference_flight(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any],
                                                                        dict[str, Any], Path]:
    """The reference mission flown by the CLI as a user would: no parameter
    file, no pacing options; its --json report, summary.json and log dir."""
    d = tmp_path_factory.mktemp("reference") / "log"
    r = subprocess.run([EXE, "fly", "-", "--sim", "coaxial", "reference", "--log-dir", str(d),
                        "--json"], capture_output=True, text=True, timeout=850)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    report = json.loads(r.stdout, parse_constant=lambda c: pytest.fail(f"not strict JSON: {c}"))
    summary = json.loads((d / "summary.json").read_text())
    return report, summary, d


def test_reference_mission_completes_and_lands_at_home(reference_flight) -> None:  # type: ignore[no-untyped-def]
    report, summary, _ = reference_flight
    assert report["outcome"] == "completed", [e["text"] for e in summary["events"]][-5:]
    kinds = [e["kind"] for e in summary["events"]]
    assert "lockstep_lapse" not in kinds and "late_start" not in kinds
    assert kinds.count("arrived") == 5  # takeoff, WP2-4, home
    assert "landed" in kinds and kinds[-1] == "disarmed"
    final = summary["truth_final"]
    assert final["on_ground"] is True
    assert all(r["throttle"] == 0.0 for r in final["rotors"])
    assert final["outputs"][0] == final["outputs"][1] == 1000
    # the figure the CLI reports is the true distance from home (the site is home)
    assert report["figures_from"] == "truth"
    assert report["landed_from_home_m"] == pytest.approx(math.hypot(*final["position"][:2]))
    assert report["landed_from_home_m"] < 2.0


def test_settled_height_within_1_m_rms_at_each_waypoint(reference_flight) -> None:  # type: ignore[no-untyped-def]
    report, _, d = reference_flight
    by_leg = held_height_errors(d)
    assert sorted(by_leg) == ["1", "2", "3"]  # WP2, WP3, WP4
    for leg, errs in by_leg.items():
        assert len(errs) >= 45, leg  # 5 s of hold, truth every 5th 20 ms step
    # one figure per waypoint, in mission order, the same as read from the logs
    assert report["height_rms_m"] == pytest.approx([rms(by_leg[k]) for k in ("1", "2", "3")],
                                                   rel=1e-9)
    assert all(0.0 < h < 1.0 for h in report["height_rms_m"]), report["height_rms_m"]
    rows = (d / "flight.csv").read_text().splitlines()
    head = rows[0].split(",")
    ph, ref = head.index("phase"), head.index("ref_down")
    refs = sorted({round(-float(r.split(",")[ref]), 3) for r in rows[1:]
                   if r.split(",")[ph] == "hold"})
    assert refs == [10.0, 20.0, 30.0]


def test_reference_flight_log_timing_and_plots(reference_flight) -> None:  # type: ignore[no-untyped-def]
    report, summary, d = reference_flight
    t = report["timing"]
    assert t["board_rate_hz"] == 50.0
    assert t["lockstep"] is True and t["lockstep_lapses"] == 0 and t["missed_steps"] == 0
    assert t["steps"] == report["steps"] > 5000
    # in lockstep each step uses the IMU samples up to 4 ms before it (the bytes
    # still on the wire); its board time is known to one 250 us pass
    assert 4.0 <= t["age_imu_ms"]["mean"] <= 5.25
    assert 0 < t["age_gps_ms"]["mean"] < t["age_gps_ms"]["max"] <= 105.0
    assert summary["flight_sha256"] == report["flight_sha256"]
    for name in ("track.png", "height.png", "attitude.png"):
        data = (d / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
    assert (d / "board.rlog").stat().st_size > 1_000_000
    truth = (d / "truth.csv").read_text().splitlines()
    assert truth[0] == "t_us,truth_t_us,north,east,down,roll,pitch,yaw,on_ground"
    assert len(truth) - 1 == -(-report["steps"] // 5)  # every 5th step


def test_same_seed_same_flight(tmp_path: Path) -> None:
    m = short_mission(tmp_path)
    a, _ = fly_on_emulator(m, tmp_path / "a", seed=3)
    b, _ = fly_on_emulator(m, tmp_path / "b", seed=3)
    assert a.outcome == b.outcome == "completed"
    assert a.steps == b.steps
    assert a.flight_sha256 == b.flight_sha256
    assert (tmp_path / "a" / "flight.csv").read_bytes() == (tmp_path / "b" / "flight.csv"
                                                           ).read_bytes()
    c, _ = fly_on_emulator(m, tmp_path / "c", seed=4)
    assert c.outcome == "completed"
    assert c.flight_sha256 != a.flight_sha256


def test_link_drop_board_failsafe_within_its_timeout(tmp_path: Path) -> None:
    m = short_mission(tmp_path)
    drop_ms = 14_000  # climbing to the waypoint
    result, final = fly_on_emulator(m, tmp_path / "log", seed=5,
                                    faults=(f"link_drop:dir=rx@{drop_ms}",))
    assert result.outcome == "board_failsafe"
    ev = next(e for e in result.events if e["kind"] == "board_failsafe")
    # the board holds for hold_ms (100), then failsafe values and disarm by failsafe_ms
    # (300) after the last frame it got (one 20 ms step before the drop at the most);
    # OUTPUTS reports at 50 Hz (20 ms)
    assert 80_000 <= ev["HOLD"] - drop_ms * 1000 <= 100_000 + 20_000 + 1000
    assert 280_000 <= ev["FAILSAFE"] - drop_ms * 1000 <= 300_000 + 20_000 + 1000
    assert ev["disarmed"] == ev["FAILSAFE"]
    assert final["outputs"][0] == final["outputs"][1] == 1000
    assert all(r["throttle"] == 0.0 for r in final["rotors"])
    lines = (tmp_path / "log" / "events.jsonl").read_text().splitlines()
    assert any("board_failsafe" in line for line in lines)


def test_gps_loss_mid_flight_lands(tmp_path: Path) -> None:
    m = short_mission(tmp_path)
    result, final = fly_on_emulator(m, tmp_path / "log", seed=6, faults=("gps_loss@18000",))
    kinds = [e["kind"] for e in result.events]
    assert result.outcome == "gps_lost", [e["text"] for e in result.events][-5:]
    gl = next(e for e in result.events if e["kind"] == "gps_lost")
    # the host notices at the first 20 ms step more than gps_timeout_s (1 s) of board
    # time after the last fix, which came at most 100 ms (10 Hz) before the loss
    assert 18_900_000 < gl["t_us"] <= 18_000_000 + 1_000_000 + 20_000
    assert "landed" in kinds and kinds[-1] == "disarmed"
    assert final["on_ground"] is True
    assert final["outputs"][0] == final["outputs"][1] == 1000
    assert horizontal_speed(final) < 0.5


def horizontal_speed(final: dict[str, Any]) -> float:
    return math.hypot(*final["velocity"][:2])


class Raising:
    """The default controller, until it raises on its 800th call (mid-climb)."""

    def __init__(self) -> None:
        self.inner = PidController()
        self.calls = 0

    def reset(self) -> None:
        self.inner.reset()
        self.calls = 0

    def update(self, state: State, ref: Reference, dt: float) -> Command:
        self.calls += 1
        if self.calls == 800:
            raise ZeroDivisionError("gain schedule hit an empty table")
        return self.inner.update(state, ref, dt)


def test_controller_exception_hands_over_to_the_board_failsafe(tmp_path: Path) -> None:
    m = short_mission(tmp_path)
    result, final = fly_on_emulator(m, tmp_path / "log", seed=7, controller=Raising())
    assert result.outcome == "controller_error"
    err = next(e for e in result.events if e["kind"] == "controller_error")
    assert "ZeroDivisionError: gain schedule hit an empty table" in err["text"]
    res = next(e for e in result.events if e["kind"] == "controller_stopped_result")
    assert 100 <= res["HOLD_after_ms"] <= 121
    assert 300 <= res["FAILSAFE_after_ms"] <= 321
    assert final["outputs"][0] == final["outputs"][1] == 1000

