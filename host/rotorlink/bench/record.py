"""Bench run files: a CSV row per sample, streamed and flushed, and the JSON summary.

Native CSV (`rotorlink-bench-csv` version 1)::

    # rotorlink-bench-csv 1
    # meta {"profile": ..., "stand": {...}, "raw": false, ...}
    t_board (s),t_host (s),segment,step,phase,throttle upper (%),esc upper (us),...

Units are SI and in each column's name: time s, thrust N, torque N*m, rpm
rpm, voltage V, current A, power W (with `raw` calibration the loads are
HX711 counts). `phase` is zero | settle | sample | ramp_up | ramp_down |
hold | abort. With `rcbenchmark=True` the columns and units are RCbenchmark's
(`Time (s)`, `ESC signal (µs)`, `Thrust (kgf)`, `Torque (N·m)`, ...), with
our segment/step/phase columns appended, so existing spreadsheets open it.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from rotorlink.bench.calibration import G0
from rotorlink.bench.errors import NotABenchRun

MAGIC = "# rotorlink-bench-csv"
VERSION = 1


def native_columns(rotors: Sequence[str], raw: bool) -> list[str]:
    lu = "counts" if raw else "N"
    qu = "counts" if raw else "N*m"
    cols = ["t_board (s)", "t_host (s)", "segment", "step", "phase"]
    for r in rotors:
        cols += [f"throttle {r} (%)", f"esc {r} (us)", f"pitch {r} (-1..1)", f"servo {r} (us)",
                 f"rpm {r} (rpm)"]
    cols += [f"thrust ({lu})", f"torque ({qu})", "thrust raw (counts)", "torque raw (counts)",
             "voltage (V)", "current (A)", "power (W)", "settled"]
    return cols


def rcb_columns(rotors: Sequence[str]) -> list[str]:
    cols = ["Time (s)"]
    for i, _ in enumerate(rotors):
        cols.append("ESC signal (µs)" if i == 0 else f"ESC signal {i + 1} (µs)")
    for i, _ in enumerate(rotors):
        cols.append(f"Servo {i + 1} (µs)")
    cols += ["Torque (N·m)", "Thrust (kgf)", "Voltage (V)", "Current (A)"]
    for i, _ in enumerate(rotors):
        cols.append("Motor Optical Speed (RPM)" if i == 0
                    else f"Motor Optical Speed {i + 1} (RPM)")
    cols += ["Electrical Power (W)", "Mechanical Power (W)", "Motor Efficiency (%)",
             "Propeller Mech. Efficiency (kgf/W)", "Overall Efficiency (kgf/W)",
             "Segment", "Step", "Phase"]
    return cols


@dataclass
class Row:
    t_board_s: float
    t_host_s: float
    segment: int
    step: int
    phase: str
    throttle: list[float]
    esc_us: list[int]
    pitch: list[float]
    servo_us: list[int]
    rpm: list[float]
    thrust: float
    torque: float
    thrust_raw: int
    torque_raw: int
    voltage: float
    current: float
    settled: bool

    @property
    def power(self) -> float:
        return self.voltage * self.current


ZERO_TOLERANCE_NOISE = 3.0
"""Default `run.zero_tolerance_noise`: two consecutive zero brackets may
differ by this many times the load cell's noise (the scatter of single
readings in a bracket) before the run is reported as disagreeing."""


@dataclass
class BracketStat:
    """One zero bracket per load cell: mean, scatter of single readings
    (standard deviation) and number of readings, in the run's load units."""

    t_board_s: float
    mean: tuple[float, float]
    noise: tuple[float, float]
    samples: int


def bracket_stat(t_board_s: float, readings: Sequence[tuple[float, float]]) -> BracketStat:
    n = len(readings)
    means = tuple(sum(r[k] for r in readings) / n for k in (0, 1))
    sds = tuple(math.sqrt(sum((r[k] - means[k]) ** 2 for r in readings) / (n - 1))
                if n > 1 else 0.0 for k in (0, 1))
    return BracketStat(t_board_s, (means[0], means[1]), (sds[0], sds[1]), n)


def zero_agreement(brackets: Sequence[BracketStat], tolerance_noise: float,
                   units: tuple[str, str], floor: tuple[float, float]) -> dict[str, Any]:
    """Whether consecutive zero brackets agree. A pair disagrees on a cell
    when their means differ by more than `tolerance_noise` times the larger
    single-reading noise, and by more than 5 standard errors of the
    difference (short brackets), and by more than `floor` (one count: a
    cell whose readings do not scatter). Drift correction draws the zero
    linearly between brackets; a bracket taken with a rotor still turning,
    or a stand that moved, shows up here and must not be corrected silently."""
    names = ("thrust", "torque")
    out: list[dict[str, Any]] = []
    for i in range(1, len(brackets)):
        a, b = brackets[i - 1], brackets[i]
        for k in (0, 1):
            d = b.mean[k] - a.mean[k]
            se = math.sqrt(a.noise[k] ** 2 / max(1, a.samples)
                           + b.noise[k] ** 2 / max(1, b.samples))
            noise = max(a.noise[k], b.noise[k])
            limit = max(tolerance_noise * noise, 5 * se, floor[k])
            if abs(d) > limit:
                out.append({"brackets": [i - 1, i], "cell": names[k], "unit": units[k],
                            "t_board_s": [a.t_board_s, b.t_board_s], "diff": d, "limit": limit,
                            "noise": noise, "diff_over_noise": abs(d) / noise if noise else None})
    return {"ok": not out, "brackets": len(brackets), "tolerance_noise": tolerance_noise,
            "disagreements": out}


def describe_disagreement(check: dict[str, Any]) -> str:
    """One sentence per disagreeing pair, for messages."""
    parts = []
    for d in check["disagreements"]:
        i, j = d["brackets"]
        times = d["t_board_s"]
        ratio = (f" ({d['diff_over_noise']:.1f}x its noise)" if d["diff_over_noise"] is not None
                 else "")
        parts.append(f"{d['cell']} zero of bracket {j} (board time {times[1]:.3f} s) is "
                     f"{d['diff']:+.4g} {d['unit']} from bracket {i} ({times[0]:.3f} s){ratio}, "
                     f"more than the {d['limit']:.3g} {d['unit']} allowed")
    return "; ".join(parts)


def check_output_path(path: str | Path) -> Path:
    """Refuse a CSV path the run could not write, before anything connects
    or moves: a directory, a folder that does not exist or is not writable,
    a summary path (`.json`) that is a directory. An existing file is
    overwritten (the default name carries the time, so only a name the user
    chose is reused)."""
    from rotorlink.bench.errors import BenchError

    p = Path(path)
    if p.suffix.lower() == ".json":
        raise BenchError(f"-o {p}: the CSV path ends in .json, the name of the run's summary "
                         "(use RUN.csv; the summary is written next to it as RUN.json)")
    for q, what in ((p, "the CSV"), (p.with_suffix(".json"), "the run's summary")):
        if q.is_dir():
            raise BenchError(f"-o {p}: {q} is a directory, not a file for {what} "
                             f"(name a file, e.g. {q / 'run.csv'})")
        if q.exists() and not os.access(q, os.W_OK):
            raise BenchError(f"-o {p}: {q} exists and is not writable ({what})")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.exists():
        raise BenchError(f"-o {p}: the folder {parent} does not exist (create it first)")
    if not parent.is_dir():
        raise BenchError(f"-o {p}: {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise BenchError(f"-o {p}: the folder {parent} is not writable")
    return p


class RunWriter:
    """Streams rows to a CSV file, flushing each one (a crash keeps them all)."""

    def __init__(self, path: str | Path, rotors: Sequence[str], meta: dict[str, Any],
                 rcbenchmark: bool = False) -> None:
        self.path = Path(path)
        self.rotors = list(rotors)
        self.rcbenchmark = rcbenchmark
        self.raw = bool(meta.get("raw"))
        self.rows = 0
        self._f: IO[str] = open(self.path, "w", encoding="utf-8", newline="")  # noqa: SIM115
        if not rcbenchmark:
            self._f.write(f"{MAGIC} {VERSION}\n# meta {json.dumps(meta, sort_keys=True)}\n")
            cols = native_columns(self.rotors, self.raw)
        else:
            cols = rcb_columns(self.rotors)
        self._w = csv.writer(self._f)
        self._w.writerow(cols)
        self._f.flush()

    def write(self, r: Row) -> None:
        if self.rcbenchmark:
            vals: list[Any] = [f"{r.t_board_s:.6f}", *r.esc_us, *r.servo_us,
                               f"{r.torque:.6g}", f"{r.thrust / G0:.6g}", f"{r.voltage:.4f}",
                               f"{r.current:.3f}"]
            vals += [f"{x:.2f}" for x in r.rpm]
            omega = [x * 2 * math.pi / 60 for x in r.rpm]
            p_mech = abs(r.torque) * sum(omega) if len(omega) == 1 else float("nan")
            p_el = r.power
            vals += [f"{p_el:.4f}", "" if math.isnan(p_mech) else f"{p_mech:.4f}"]
            eff = p_mech / p_el * 100 if p_el > 0 and not math.isnan(p_mech) else float("nan")
            prop = (r.thrust / G0) / p_mech if p_mech > 0 else float("nan")
            tot = (r.thrust / G0) / p_el if p_el > 0 else float("nan")
            vals += ["" if math.isnan(x) else f"{x:.5g}" for x in (eff, prop, tot)]
            vals += [r.segment, r.step, r.phase]
        else:
            vals = [f"{r.t_board_s:.6f}", f"{r.t_host_s:.6f}", r.segment, r.step, r.phase]
            for i in range(len(self.rotors)):
                vals += [f"{r.throttle[i]:.3f}", r.esc_us[i], f"{r.pitch[i]:.4f}", r.servo_us[i],
                         f"{r.rpm[i]:.3f}"]
            vals += [f"{r.thrust:.7g}", f"{r.torque:.7g}", r.thrust_raw, r.torque_raw,
                     f"{r.voltage:.4f}", f"{r.current:.3f}", f"{r.power:.4f}", int(r.settled)]
        self._w.writerow(vals)
        self._f.flush()
        self.rows += 1

    def close(self) -> None:
        if not self._f.closed:
            self._f.flush()
            self._f.close()


# ------------------------------------------------------------------ reading


@dataclass
class RunData:
    """A bench CSV read back: one numpy-free column dict (lists of floats or
    strings), the rotor names and the meta table (empty for RCbenchmark)."""

    path: Path
    rotors: list[str]
    meta: dict[str, Any]
    columns: dict[str, list[Any]]
    fmt: str  # "native" | "rcbenchmark"

    def __len__(self) -> int:
        return len(self.columns["t"])


def read_run(path: str | Path) -> RunData:
    """Read a bench CSV (native or RCbenchmark columns); NotABenchRun if it is neither."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise NotABenchRun(f"{p}: cannot read it as a text CSV: {exc}") from exc
    lines = text.splitlines()
    if lines and lines[0].startswith(MAGIC):
        return _read_native(p, lines)
    if lines and lines[0].startswith("Time (s)"):
        return _read_rcb(p, lines)
    first = lines[0][:60] if lines else "(empty file)"
    raise NotABenchRun(f"{p}: not a bench run: the first line is {first!r}, expected "
                       f"'{MAGIC} {VERSION}' or RCbenchmark's 'Time (s),...' header")


def _num(v: str, p: Path, line: int, col: str) -> float:
    if v == "":
        return float("nan")
    try:
        return float(v)
    except ValueError:
        raise NotABenchRun(f"{p}:{line}: column {col!r}: not a number: {v!r}") from None


def _read_native(p: Path, lines: list[str]) -> RunData:
    try:
        ver = int(lines[0][len(MAGIC):].strip())
    except ValueError:
        raise NotABenchRun(f"{p}:1: malformed header {lines[0]!r}") from None
    if ver != VERSION:
        raise NotABenchRun(f"{p}:1: bench CSV version {ver}, this tool reads {VERSION}")
    if len(lines) < 3 or not lines[1].startswith("# meta "):
        raise NotABenchRun(f"{p}:2: missing the '# meta' line")
    try:
        meta = json.loads(lines[1][len("# meta "):])
    except ValueError as exc:
        raise NotABenchRun(f"{p}:2: meta is not JSON: {exc}") from exc
    rotors = [r["name"] for r in meta.get("stand", {}).get("rotors", [])]
    if not rotors:
        raise NotABenchRun(f"{p}:2: meta names no rotors")
    reader = csv.reader(io.StringIO("\n".join(lines[2:])))
    header = next(reader)
    want = native_columns(rotors, bool(meta.get("raw")))
    if header != want:
        missing = [c for c in want if c not in header]
        raise NotABenchRun(f"{p}:3: columns do not match a bench run of rotors "
                           f"{', '.join(rotors)} (missing: {', '.join(missing) or 'order'})")
    cols: dict[str, list[Any]] = {k: [] for k in ("t", "t_host", "segment", "step", "phase",
                                                 "thrust", "torque", "voltage", "current",
                                                 "settled", "thrust_raw", "torque_raw")}
    for r in rotors:
        for k in ("throttle", "pitch", "rpm", "esc"):
            cols[f"{k}:{r}"] = []
    idx = {c: i for i, c in enumerate(header)}
    for no, row in enumerate(reader, start=4):
        if not row:
            continue
        if len(row) != len(header):
            raise NotABenchRun(f"{p}:{no}: {len(row)} fields, the header has {len(header)}")
        def g(c: str, row: list[str] = row, no: int = no) -> float:
            return _num(row[idx[c]], p, no, c)

        cols["t"].append(g("t_board (s)"))
        cols["t_host"].append(g("t_host (s)"))
        cols["segment"].append(int(g("segment")))
        cols["step"].append(int(g("step")))
        cols["phase"].append(row[idx["phase"]])
        for r in rotors:
            cols[f"throttle:{r}"].append(g(f"throttle {r} (%)"))
            cols[f"pitch:{r}"].append(g(f"pitch {r} (-1..1)"))
            cols[f"rpm:{r}"].append(g(f"rpm {r} (rpm)"))
            cols[f"esc:{r}"].append(g(f"esc {r} (us)"))
        cols["thrust"].append(g(header[-8]))
        cols["torque"].append(g(header[-7]))
        cols["thrust_raw"].append(g("thrust raw (counts)"))
        cols["torque_raw"].append(g("torque raw (counts)"))
        cols["voltage"].append(g("voltage (V)"))
        cols["current"].append(g("current (A)"))
        cols["settled"].append(int(g("settled")))
    if not cols["t"]:
        raise NotABenchRun(f"{p}: a bench run header but no samples")
    return RunData(p, rotors, meta, cols, "native")


def _read_rcb(p: Path, lines: list[str]) -> RunData:
    reader = csv.reader(io.StringIO("\n".join(lines)))
    header = next(reader)
    n = sum(1 for c in header if c.startswith("ESC signal"))
    rotors = ["upper", "lower"][:n] if n <= 2 else [f"rotor{i}" for i in range(n)]
    need = ["Time (s)", "Torque (N·m)", "Thrust (kgf)", "Voltage (V)", "Current (A)",
            "Motor Optical Speed (RPM)", "Segment", "Step", "Phase"]
    missing = [c for c in need if c not in header]
    if n == 0 or missing:
        raise NotABenchRun(f"{p}:1: an RCbenchmark-style header without "
                           f"{', '.join(missing) or 'ESC signal (µs)'}: not a rotorlink bench run")
    idx = {c: i for i, c in enumerate(header)}
    cols: dict[str, list[Any]] = {k: [] for k in ("t", "t_host", "segment", "step", "phase",
                                                 "thrust", "torque", "voltage", "current",
                                                 "settled")}
    for r in rotors:
        for k in ("throttle", "pitch", "rpm", "esc"):
            cols[f"{k}:{r}"] = []
    for no, row in enumerate(reader, start=2):
        if not row:
            continue
        if len(row) != len(header):
            raise NotABenchRun(f"{p}:{no}: {len(row)} fields, the header has {len(header)}")
        def g(c: str, row: list[str] = row, no: int = no) -> float:
            return _num(row[idx[c]], p, no, c)

        cols["t"].append(g("Time (s)"))
        cols["t_host"].append(float("nan"))
        cols["segment"].append(int(g("Segment")))
        cols["step"].append(int(g("Step")))
        phase = row[idx["Phase"]]
        cols["phase"].append(phase)
        for i, r in enumerate(rotors):
            esc = g("ESC signal (µs)" if i == 0 else f"ESC signal {i + 1} (µs)")
            cols[f"esc:{r}"].append(esc)
            cols[f"throttle:{r}"].append((esc - 1000.0) / 10.0)
            servo = g(f"Servo {i + 1} (µs)")
            cols[f"pitch:{r}"].append((servo - 1500.0) / 500.0)
            cols[f"rpm:{r}"].append(g("Motor Optical Speed (RPM)" if i == 0
                                      else f"Motor Optical Speed {i + 1} (RPM)"))
        cols["thrust"].append(g("Thrust (kgf)") * G0)
        cols["torque"].append(g("Torque (N·m)"))
        cols["voltage"].append(g("Voltage (V)"))
        cols["current"].append(g("Current (A)"))
        cols["settled"].append(1 if phase == "sample" else 0)
    if not cols["t"]:
        raise NotABenchRun(f"{p}: an RCbenchmark header but no samples")
    meta = {"stand": {"rotors": [{"name": r} for r in rotors]}, "raw": False}
    return RunData(p, rotors, meta, cols, "rcbenchmark")
