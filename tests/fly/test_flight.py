"""Closed-loop flights on the emulator's coaxial rig, accelerated in lockstep:
the reference mission, reproducibility, and the faults (link drop, GPS loss,
a controller that raises)."""

from __future__ import annotations

import bisect
import json
import math
from pathlib import Path

import pytest
from rotorlink.fly import FlightResult
from rotorlink.fly.control import Command, PidController, Reference
from rotorlink.fly.estimator import State

from tests.fly.conftest import (
    REFERENCE,
    TOLERANT,
    TOLERANT_SPEED,
    fly_on_emulator,
    lapsed,
    read_csv,
    short_mission,
)

pytestmark = pytest.mark.timeout(900)


def _no_lapse(result: FlightResult) -> None:
    lapses = lapsed(result)
    assert not lapses, ("the emulator stopped waiting for the host (its pacing gives up after "
                        f"0.25 s wall; docs/requests/fly.md), twice: {lapses[0]}")


@pytest.fixture(scope="module")
def reference_flight(tmp_path_factory: pytest.TempPathFactory) -> tuple[object, dict, Path]:
    d = tmp_path_factory.mktemp("reference")
    result, final = fly_on_emulator(REFERENCE, d, seed=1, config=TOLERANT,
                                    speed=TOLERANT_SPEED)
    return result, final, d


def test_reference_mission_completes_and_lands_at_home(reference_flight) -> None:  # type: ignore[no-untyped-def]
    result, final, _ = reference_flight
    assert result.outcome == "completed", [e["text"] for e in result.events][-5:]
    kinds = [e["kind"] for e in result.events]
    assert kinds.count("arrived") == 5  # takeoff, WP2-4, home
    assert "landed" in kinds and kinds[-1] == "disarmed"
    assert final["on_ground"] is True
    assert math.hypot(*final["position"][:2]) < 2.0
    assert all(r["throttle"] == 0.0 for r in final["rotors"])
    assert final["outputs"][0] == final["outputs"][1] == 1000


def test_settled_height_within_1_m_rms_at_each_waypoint(reference_flight) -> None:  # type: ignore[no-untyped-def]
    result, _, d = reference_flight
    assert result.outcome == "completed"
    rows = read_csv(d / "flight.csv")
    times = [int(r["t_us"]) for r in rows]
    truth = read_csv(d / "truth.csv")
    by_leg: dict[str, list[float]] = {}
    for t in truth:
        # the step in force at the truth's own board time (the emulator may be ahead)
        i = bisect.bisect_right(times, int(t["truth_t_us"])) - 1
        r = rows[i]
        if r["phase"] == "hold" and rows[min(i + 1, len(rows) - 1)]["phase"] == "hold":
            err = -float(t["down"]) - -float(r["ref_down"])
            by_leg.setdefault(r["leg"], []).append(err)
    assert sorted(by_leg) == ["1", "2", "3"]  # WP2, WP3, WP4
    for leg, errs in by_leg.items():
        assert len(errs) >= 35, leg  # 5 s of hold, truth every 5th step
        rms = math.sqrt(sum(e * e for e in errs) / len(errs))
        assert rms < 1.0, (leg, rms)
    refs = sorted({round(-float(r["ref_down"]), 3) for r in rows if r["phase"] == "hold"})
    assert refs == [10.0, 20.0, 30.0]


def test_reference_flight_log_timing_and_plots(reference_flight) -> None:  # type: ignore[no-untyped-def]
    result, _, d = reference_flight
    t = result.timing
    assert t["board_rate_hz"] == 50.0
    assert t["steps"] == result.steps > 5000
    # each step uses the samples stamped up to 4 ms before it (the data still on the wire)
    assert 4.0 <= t["age_imu_ms"]["mean"] <= 5.0
    assert 0 < t["age_gps_ms"]["mean"] < t["age_gps_ms"]["max"] <= 105.0
    assert t["wall_period_ms"]["p50"] > 0
    summary = json.loads((d / "summary.json").read_text())
    assert summary["flight_sha256"] == result.flight_sha256
    for name in ("track.png", "height.png", "attitude.png"):
        data = (d / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
    assert (d / "board.rlog").stat().st_size > 1_000_000


@pytest.mark.flaky(reruns=2, reruns_delay=1)  # host timing against the accelerated emulator
def test_same_seed_same_flight(tmp_path: Path) -> None:
    m = short_mission(tmp_path)
    a, _ = fly_on_emulator(m, tmp_path / "a", seed=3)
    b, _ = fly_on_emulator(m, tmp_path / "b", seed=3)
    _no_lapse(a)
    _no_lapse(b)
    assert a.outcome == b.outcome == "completed"
    assert a.steps == b.steps
    assert a.flight_sha256 == b.flight_sha256
    c, _ = fly_on_emulator(m, tmp_path / "c", seed=4)
    assert c.flight_sha256 != a.flight_sha256


@pytest.mark.flaky(reruns=2, reruns_delay=1)  # host timing against the accelerated emulator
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


@pytest.mark.flaky(reruns=2, reruns_delay=1)  # host timing against the accelerated emulator
def test_gps_loss_mid_flight_lands(tmp_path: Path) -> None:
    m = short_mission(tmp_path)
    result, final = fly_on_emulator(m, tmp_path / "log", seed=6, faults=("gps_loss@16000",),
                                    config=TOLERANT, speed=TOLERANT_SPEED)
    kinds = [e["kind"] for e in result.events]
    assert result.outcome == "gps_lost"
    gl = next(e for e in result.events if e["kind"] == "gps_lost")
    assert 16_000_000 < gl["t_us"] <= 16_000_000 + 1_000_000 + 150_000
    assert "landed" in kinds and kinds[-1] == "disarmed"
    assert final["on_ground"] is True
    assert final["outputs"][0] == final["outputs"][1] == 1000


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


@pytest.mark.flaky(reruns=2, reruns_delay=1)  # host timing against the accelerated emulator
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
