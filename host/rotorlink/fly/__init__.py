"""`rotorlink.fly`: the closed loop through the board (issue 9).

    from rotorlink.fly import fly, load_mission, FlyConfig
    result = fly("socket://127.0.0.1:40123", load_mission("mission.waypoints"), "flight-log")

Modules: `mission` (QGC WPL 110 via pymavlink, validated), `geo` (WGS84
geodesics, local NED), `estimator` (IMU attitude, IMU+GPS+sonar position and
height), `control` (the controller interface and the default PID cascade),
`mixer` (Command -> pulses, from `coaxial.toml`), `guidance` (mission phases
in board time), `flight` (the loop, faults, log), `simfly` (the emulated
helicopter started at the mission's home), `plots`, `cli`.
"""

from __future__ import annotations

from rotorlink.fly.control import Command, Controller, PidController, PidGains, Reference
from rotorlink.fly.errors import (
    ConfigError,
    ControllerError,
    FlightAborted,
    FlyError,
    MissionError,
)
from rotorlink.fly.estimator import Estimator, EstimatorConfig, State
from rotorlink.fly.flight import FlightResult, FlyConfig, flight_figures, fly, lockstep_lead_ms
from rotorlink.fly.mission import Mission, load_mission
from rotorlink.fly.mixer import Mixer, load_mixer
from rotorlink.fly.simfly import fly_sim, reference_mission, site_params

__all__ = [
    "Command", "ConfigError", "Controller", "ControllerError", "Estimator", "EstimatorConfig",
    "FlightAborted", "FlightResult", "FlyConfig", "FlyError", "Mission", "MissionError", "Mixer",
    "PidController", "PidGains", "Reference", "State", "flight_figures", "fly", "fly_sim",
    "load_mission", "load_mixer", "lockstep_lead_ms", "reference_mission", "site_params",
]
