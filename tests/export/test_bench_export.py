"""`rotorlink bench step ... --parquet --mcap` on the emulated stand: the run's
samples and summary as Parquet (rows and units as in the CSV) and every board
message of the run as MCAP, whose LOADCELL messages hold each CSV sample's raw
counts at the same board time."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
from rotorlink import sim
from rotorlink.export.mcapfile import TOPIC_PREFIX, read_mcap

# the bench runner's test helpers: the same stand file and emulator pacing
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench_runner"))
from benchkit import LEAD, SPEED, stand_toml

ROTORLINK = str(Path(sys.executable).with_name("rotorlink"))
STAND = stand_toml()


def test_bench_step_writes_parquet_and_mcap(tmp_path: Path) -> None:
    stand = tmp_path / "stand.toml"
    stand.write_text(STAND)
    out = tmp_path / "run.csv"
    with sim.launch(rig="stand", seed=4, speed=SPEED, params={"rotor.lower.present": 0},
                    extra_args=LEAD) as emu:
        r = subprocess.run([ROTORLINK, "bench", "step", emu.url, "--levels", "30,45",
                            "--sample-s", "0.3", "--stand", str(stand), "--yes", "--raw",
                            "-o", str(out), "--parquet", "--mcap", "--timeout", "5"],
                           capture_output=True, text=True, timeout=300, check=False)
    assert r.returncode == 0, r.stderr
    assert f"Parquet: {tmp_path / 'run.parquet'}" in r.stdout
    assert f"in {tmp_path / 'run.mcap'}" in r.stdout
    summary = json.loads(out.with_suffix(".json").read_text())
    samples = pq.read_table(tmp_path / "run.parquet")
    assert samples.num_rows == summary["rows"]
    assert samples.schema.field("thrust").metadata[b"unit"] == b"counts"  # --raw
    assert samples.schema.field("t_board").metadata[b"unit"] == b"s"
    meta = samples.schema.metadata
    assert json.loads(meta[b"rotorlink.bench.summary"])["rows"] == summary["rows"]
    steps = pq.read_table(tmp_path / "run.summary.parquet")
    assert steps.num_rows == len(summary["settle"]) >= 2
    assert steps.schema.field("throttle upper").metadata[b"unit"] == b"%"
    cells = {obj["t_board_us"]: obj["raw"] for topic, _l, _p, obj in read_mcap(tmp_path /
             "run.mcap") if topic == TOPIC_PREFIX + "LOADCELL"}
    t_board = samples.column("t_board").to_pylist()
    raw = samples.column("thrust raw").to_pylist()
    found = [cells.get(round(t * 1e6)) for t in t_board]
    matched = [(f[0], q) for f, q in zip(found, raw, strict=True) if f is not None]
    assert len(matched) >= 0.95 * len(raw), (len(matched), len(raw))
    assert all(a == b for a, b in matched)
