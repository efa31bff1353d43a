"""Telemetry in the formats researchers already look at: MCAP (Foxglove,
PlotJuggler), MAVLink tlogs (Mission Planner, QGroundControl, mavlogdump)
and Parquet (pandas, polars).

The heavy libraries (``mcap``, ``pyarrow``) are imported by the module that
needs them: ``rotorlink.export.mcapfile``, ``rotorlink.export.parquet``,
``rotorlink.export.tlog``."""

from __future__ import annotations

from .errors import ExportError

__all__ = ["ExportError"]
