"""The bench runner's errors, all under `BenchError` (a `RotorlinkError`).

    BenchError
    ├── ProfileError        a profile (TOML or CLI shortcut) that fails validation
    ├── CalibrationError    a calibration file that is missing, broken or lacks a cell
    ├── RunAborted          a run stopped on a limit, stall, lost link, Ctrl-C or error
    ├── NotABenchRun        a CSV that `bench fit` cannot read as a bench run
    └── ZeroDisagrees       a run whose zero brackets disagree beyond the cells' noise:
                            `bench fit` refuses it unless told to accept it (then flagged)
"""

from __future__ import annotations

from rotorlink.errors import RotorlinkError


class BenchError(RotorlinkError):
    """Root of the bench runner's errors."""


class ProfileError(BenchError):
    """A profile that fails validation; the message names file, line and field."""


class CalibrationError(BenchError):
    """No usable calibration for a load cell, or a calibration that failed."""


class NotABenchRun(BenchError):
    """A file that is not a rotorlink bench CSV (or RCbenchmark-style export)."""


class ZeroDisagrees(BenchError):
    """The zero-throttle brackets of a run differ by more than the load
    cells' noise allows, so drift correction would move every point by an
    amount nobody measured: the fit is refused (`accept_zero_drift=True`,
    `--accept-zero-drift` fits it anyway and flags it). `check` is the
    agreement check (`record.zero_agreement`)."""

    def __init__(self, message: str, check: dict[str, object]) -> None:
        self.check = check
        super().__init__(message)


class RunAborted(BenchError):
    """A run stopped before its end. `reason` is a short key (`limit`,
    `stall`, `link`, `interrupt`, `error`), `detail` the sentence the user
    sees, `csv_path` where every sample so far was kept."""

    def __init__(self, reason: str, detail: str, csv_path: str | None = None) -> None:
        self.reason = reason
        self.detail = detail
        self.csv_path = csv_path
        where = f"; samples kept in {csv_path}" if csv_path else ""
        super().__init__(f"run aborted ({reason}): {detail}; motors at zero, disarmed{where}")
