"""`bench fit`: rotor coefficients from a bench run, with their uncertainty.

Points: each step/grid sample window gives one point (the means of thrust,
torque and each rotor's Omega^2, after the load-cell zero is re-drawn
linearly between the zero-throttle brackets, which removes drift). A ramp
gives one point per 1 % throttle bin and direction; a hold one point.

Model, by ordinary least squares over the points, per load cell:

    T = sum_r k_T,r Omega_r^2 (1 + k_T_pitch,r delta_r)   [+ c]
    Q = sum_r s_r k_Q,r Omega_r^2 (1 + k_Q_pitch,r delta_r) [+ c]

(linear in k and k*k_pitch; pitch columns only when the pitch varied; the
torque sign s_r is the rotor's spin). 95 % intervals are Student t with
n - p degrees of freedom on the coefficient's standard error. For a coaxial
stand each rotor's coefficients come from points where the rotors' speeds
vary independently (a grid with `together = false`); the torque balance is
the throttle pair where the rotors' reaction torques cancel.

Aerodynamics (prop diameter D, air density rho = p / (R T)):
C_T = 4 pi^2 k_T / (rho D^4), C_Q = 4 pi^2 k_Q / (rho D^5), C_P = 2 pi C_Q,
figure of merit FM = C_T^1.5 / (sqrt(2) C_P).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from rotorlink import jsonutil
from rotorlink.bench.calibration import G0
from rotorlink.bench.errors import NotABenchRun, ZeroDisagrees
from rotorlink.bench.record import (
    ZERO_TOLERANCE_NOISE,
    RunData,
    bracket_stat,
    describe_disagreement,
    read_run,
    zero_agreement,
)

R_AIR = 287.05
"""Specific gas constant of dry air, J/(kg K)."""
SIM_ROTORS = ("upper", "lower")


def air_density(temperature_c: float, pressure_pa: float) -> float:
    """Dry-air density (ideal gas), kg/m^3."""
    if not -80 <= temperature_c <= 80:
        raise NotABenchRun(f"--temperature {temperature_c} degC is not an air temperature")
    if not 10_000 <= pressure_pa <= 120_000:
        raise NotABenchRun(f"--pressure {pressure_pa} Pa is not an air pressure "
                           "(sea level is 101325 Pa)")
    return pressure_pa / (R_AIR * (temperature_c + 273.15))


@dataclass
class Coef:
    value: float
    ci95: tuple[float, float]
    se: float

    def to_dict(self) -> dict[str, Any]:
        return {"value": self.value, "ci95": list(self.ci95), "se": self.se}


@dataclass
class LinFit:
    names: list[str]
    coef: dict[str, Coef]
    rmse: float
    dof: int
    residuals: np.ndarray
    fitted: np.ndarray

    def to_dict(self) -> dict[str, Any]:
        return {"coef": {k: v.to_dict() for k, v in self.coef.items()}, "rmse": self.rmse,
                "dof": self.dof}


def ols(columns: dict[str, np.ndarray], y: np.ndarray, intercept: bool,
        y_cov: np.ndarray | None = None) -> LinFit:
    """Least squares with Student-t 95 % intervals; columns without
    variation are left out. `y_cov` is a known covariance of the points'
    errors shared between them (the load-cell zero), added to the
    coefficients' covariance."""
    names = [k for k, v in columns.items() if np.any(np.abs(v) > 0)]
    cols = [columns[k] for k in names]
    if intercept:
        names = [*names, "offset"]
        cols.append(np.ones_like(y))
    X = np.column_stack(cols) if cols else np.zeros((len(y), 0))
    n, p = X.shape
    if p == 0 or n <= p:
        raise NotABenchRun(f"{n} points cannot fit {p} coefficients ({', '.join(names)}): "
                           "the run needs more steady points")
    beta, *_ = np.linalg.lstsq(X, y, rcond=None)
    fitted = X @ beta
    res = y - fitted
    dof = n - p
    s2 = float(res @ res) / dof
    xtx_inv = np.linalg.pinv(X.T @ X)
    cov = s2 * xtx_inv
    if y_cov is not None:
        a = xtx_inv @ X.T
        cov = cov + a @ y_cov @ a.T
    tq = float(stats.t.ppf(0.975, dof))
    coef = {}
    for i, k in enumerate(names):
        se = math.sqrt(max(cov[i, i], 0.0))
        coef[k] = Coef(float(beta[i]), (float(beta[i] - tq * se), float(beta[i] + tq * se)), se)
    return LinFit(names, coef, math.sqrt(float(res @ res) / n), dof, res, fitted)


@dataclass
class RotorFit:
    name: str
    k_T: Coef
    k_Q: Coef
    spin: int
    k_T_offset: Coef | None = None
    offset_T: Coef | None = None
    k_Q_offset: Coef | None = None
    offset_Q: Coef | None = None
    k_T_pitch: float | None = None
    k_Q_pitch: float | None = None
    omega_max: float | None = None
    tau_s: float | None = None
    C_T: float | None = None
    C_Q: float | None = None
    C_P: float | None = None
    figure_of_merit: float | None = None
    diameter_m: float | None = None

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {}
        for k, v in vars(self).items():
            d[k] = v.to_dict() if isinstance(v, Coef) else v
        return d


@dataclass
class FitResult:
    csv_path: Path
    rotors: dict[str, RotorFit]
    thrust_fit: LinFit
    torque_fit: LinFit
    thrust_fit_offset: LinFit | None
    torque_fit_offset: LinFit | None
    points: list[dict[str, Any]]
    rho: float
    hysteresis: dict[str, Any] | None
    torque_balance: dict[str, Any] | None
    plots: list[Path] = field(default_factory=list)
    params_path: Path | None = None
    json_path: Path | None = None
    zero_check: dict[str, Any] | None = None
    """record.zero_agreement of the run's brackets (None: fewer than two)."""
    warnings: list[str] = field(default_factory=list)
    """Why the fit should not be trusted as it is (a zero disagreement accepted)."""

    @property
    def zero_ok(self) -> bool:
        return self.zero_check is None or bool(self.zero_check["ok"])

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": "rotorlink-bench-fit", "version": 1, "csv": str(self.csv_path),
            "warnings": self.warnings, "zero_check": self.zero_check,
            "air_density": self.rho,
            "rotors": {k: v.to_dict() for k, v in self.rotors.items()},
            "thrust_fit": self.thrust_fit.to_dict(), "torque_fit": self.torque_fit.to_dict(),
            "thrust_fit_offset": None if self.thrust_fit_offset is None
            else self.thrust_fit_offset.to_dict(),
            "torque_fit_offset": None if self.torque_fit_offset is None
            else self.torque_fit_offset.to_dict(),
            "points": self.points, "hysteresis": self.hysteresis,
            "torque_balance": self.torque_balance,
            "plots": [str(p) for p in self.plots],
            "params": None if self.params_path is None else str(self.params_path),
        }


# ----------------------------------------------------------------- points


@dataclass
class Zero:
    """The load minus its zero, the zero drawn linearly between the
    zero-throttle brackets; `weights[i, j]` is bracket j's share of row i's
    zero and `var[j]` the variance of bracket j's mean (it moves every point
    together, so it enters the coefficients' intervals)."""

    y: np.ndarray
    weights: np.ndarray
    var: np.ndarray


def _zero_runs(run: RunData) -> list[tuple[int, int]]:
    """Row ranges [i, j) of the zero brackets."""
    zero = [p == "zero" for p in run.columns["phase"]]
    out: list[tuple[int, int]] = []
    i, n = 0, len(zero)
    while i < n:
        if zero[i]:
            j = i
            while j < n and zero[j]:
                j += 1
            out.append((i, j))
            i = j
        else:
            i += 1
    return out


def zero_check(run: RunData) -> dict[str, Any] | None:
    """The agreement of consecutive zero brackets (record.zero_agreement) in
    the run's load units, with the run's own tolerance (or the default)."""
    spans = _zero_runs(run)
    if len(spans) < 2:
        return None
    c = run.columns
    stats_ = [bracket_stat(float(np.mean(c["t"][i:j])),
                           list(zip(c["thrust"][i:j], c["torque"][i:j], strict=True)))
              for i, j in spans]
    k = float((run.meta.get("run") or {}).get("zero_tolerance_noise", ZERO_TOLERANCE_NOISE))
    raw = bool(run.meta.get("raw"))
    scale = (run.meta.get("calibration") or {}).get("scale")
    floor = (1.0, 1.0) if raw else ((abs(scale[0]), abs(scale[1])) if scale else (0.0, 0.0))
    units = ("counts", "counts") if raw else ("N", "N*m")
    return zero_agreement(stats_, k, units, floor)


def _drift_corrected(run: RunData, key: str) -> Zero:
    t = np.asarray(run.columns["t"], float)
    y = np.asarray(run.columns[key], float)
    bt: list[float] = []
    by: list[float] = []
    bv: list[float] = []
    n = len(t)
    for i, j in _zero_runs(run):
        seg = y[i:j]
        bt.append(float(t[i:j].mean()))
        by.append(float(seg.mean()))
        bv.append(float(seg.var(ddof=1)) / len(seg) if len(seg) > 1 else 0.0)
    if not bt:
        return Zero(y, np.zeros((n, 0)), np.zeros(0))
    w = np.zeros((n, len(bt)))
    for j in range(len(bt)):
        e = np.zeros(len(bt))
        e[j] = 1.0
        w[:, j] = np.interp(t, bt, e)
    return Zero(y - w @ np.asarray(by), w, np.asarray(bv))


def _points(run: RunData, zt: Zero, zq: Zero) -> list[dict[str, Any]]:
    thrust, torque = zt.y, zq.y
    c = run.columns
    t = np.asarray(c["t"], float)
    phase = c["phase"]
    seg = np.asarray(c["segment"])
    step = np.asarray(c["step"])
    omega = {r: np.asarray(c[f"rpm:{r}"], float) * 2 * math.pi / 60 for r in run.rotors}
    thr = {r: np.asarray(c[f"throttle:{r}"], float) for r in run.rotors}
    pit = {r: np.asarray(c[f"pitch:{r}"], float) for r in run.rotors}
    volt = np.asarray(c["voltage"], float)
    cur = np.asarray(c["current"], float)
    groups: dict[tuple[Any, ...], list[int]] = {}
    for i, ph in enumerate(phase):
        if ph in ("sample", "hold"):
            key: tuple[Any, ...] = (ph, int(seg[i]), int(step[i]))
        elif ph in ("ramp_up", "ramp_down"):
            b = round(float(max(thr[r][i] for r in run.rotors)))
            key = (ph, int(seg[i]), b)
        else:
            continue
        groups.setdefault(key, []).append(i)
    pts = []
    for key, idx in groups.items():
        ix = np.asarray(idx)
        if len(ix) < 2:
            continue
        p: dict[str, Any] = {"kind": key[0], "segment": key[1], "step": key[2], "n": len(ix),
                             "t_board_s": float(t[ix].mean()),
                             "thrust": float(thrust[ix].mean()),
                             "torque": float(torque[ix].mean()),
                             "voltage": float(volt[ix].mean()), "current": float(cur[ix].mean()),
                             "_wT": zt.weights[ix].mean(axis=0), "_wQ": zq.weights[ix].mean(axis=0)}
        for r in run.rotors:
            p[f"omega2:{r}"] = float((omega[r][ix] ** 2).mean())
            p[f"omega:{r}"] = float(omega[r][ix].mean())
            p[f"throttle:{r}"] = float(thr[r][ix].mean())
            p[f"pitch:{r}"] = float(pit[r][ix].mean())
        p["p_el"] = p["voltage"] * p["current"]
        pts.append(p)
    if len(pts) < 2:
        raise NotABenchRun(f"{run.path}: {len(pts)} steady point(s) (phases sample, hold, ramp): "
                           "not enough to fit; was the run aborted early?")
    return pts


def _columns(pts: list[dict[str, Any]], rotors: Sequence[str], sign: dict[str, float] | None
             ) -> dict[str, np.ndarray]:
    cols: dict[str, np.ndarray] = {}
    for r in rotors:
        x = np.array([p[f"omega2:{r}"] for p in pts])
        d = np.array([p[f"pitch:{r}"] for p in pts])
        cols[f"k:{r}"] = x
        cols[f"kp:{r}"] = x * d
    return cols


def _tau(run: RunData, rotors: Sequence[str]) -> dict[str, float]:
    """First-order time constant per rotor: time to 63 % of each step's RPM
    change, median over steps with a clear change."""
    c = run.columns
    t = np.asarray(c["t"], float)
    phase = c["phase"]
    out: dict[str, float] = {}
    for r in rotors:
        rpm = np.asarray(c[f"rpm:{r}"], float)
        thr = np.asarray(c[f"throttle:{r}"], float)
        taus = []
        starts = [i for i in range(1, len(t)) if phase[i] == "settle" and thr[i] != thr[i - 1]
                  and phase[i - 1] in ("sample", "settle", "zero")]
        for i0 in starts:
            j = i0
            while j < len(t) and phase[j] == "settle":
                j += 1
            k = j
            while k < len(t) and phase[k] == "sample":
                k += 1
            if k - j < 4 or i0 < 2:
                continue
            r0 = float(rpm[max(0, i0 - 3):i0].mean())
            r1 = float(rpm[j:k].mean())
            if abs(r1 - r0) < 0.05 * max(abs(r1), 1.0):
                continue
            target = r0 + 0.632 * (r1 - r0)
            seg = rpm[i0:k]
            cross = np.nonzero((seg - target) * np.sign(r1 - r0) >= 0)[0]
            if not len(cross) or cross[0] == 0:
                continue
            a = i0 + int(cross[0])
            frac = (target - rpm[a - 1]) / (rpm[a] - rpm[a - 1]) if rpm[a] != rpm[a - 1] else 1.0
            t_cross = t[a - 1] + frac * (t[a] - t[a - 1])
            # the command took effect between the previous sample and this one
            taus.append(float(t_cross - (t[i0] + t[i0 - 1]) / 2))
        if taus:
            out[r] = float(np.median(taus))
    return out


def _hysteresis(pts: list[dict[str, Any]], rotors: Sequence[str]) -> dict[str, Any] | None:
    up = {p["step"]: p for p in pts if p["kind"] == "ramp_up"}
    down = {p["step"]: p for p in pts if p["kind"] == "ramp_down"}
    common = sorted(set(up) & set(down))
    if not common:
        return None
    dT = [up[b]["thrust"] - down[b]["thrust"] for b in common]
    drpm = {r: [(up[b][f"omega:{r}"] - down[b][f"omega:{r}"]) * 60 / (2 * math.pi)
                for b in common] for r in rotors}
    return {"throttle_pct": common, "thrust_up_minus_down": dT,
            "max_abs_thrust_diff": float(max(abs(x) for x in dT)),
            "mean_thrust_diff": float(np.mean(dT)),
            "rpm_up_minus_down": drpm,
            "max_abs_rpm_diff": {r: float(max(abs(x) for x in v)) for r, v in drpm.items()}}


def _torque_balance(rotors: dict[str, RotorFit], pts: list[dict[str, Any]]
                    ) -> dict[str, Any] | None:
    if len(rotors) != 2:
        return None
    a, b = list(rotors.values())
    if a.spin == b.spin:
        return {"balanced": False, "note": "both rotors turn the same way: no balance"}
    # Q_a Omega_a^2 = Q_b Omega_b^2 -> Omega_b / Omega_a = sqrt(kQa / kQb)
    ratio = math.sqrt(a.k_Q.value / b.k_Q.value)
    tw = [p for p in pts if p[f"omega:{a.name}"] > 0 and p[f"omega:{b.name}"] > 0]
    res = [p["torque"] for p in tw]
    return {"omega_ratio_lower_over_upper": ratio,
            "thrust_share_upper_at_balance": a.k_T.value / (a.k_T.value + b.k_T.value * ratio**2),
            "net_torque_both_running": res}


# ----------------------------------------------------------------- the fit


def _widen(f: LinFit, rel_se: float) -> None:
    """Add a load cell's relative scale uncertainty (from its calibration)
    to every coefficient: all loads, and so every k, scale with it."""
    if rel_se <= 0:
        return
    tq = float(stats.t.ppf(0.975, f.dof))
    for k, c in f.coef.items():
        se = math.sqrt(c.se**2 + (c.value * rel_se) ** 2)
        f.coef[k] = Coef(c.value, (c.value - tq * se, c.value + tq * se), se)


def fit_run(csv_path: str | Path, *, temperature_c: float = 15.0, pressure_pa: float = 101325.0,
            diameter_m: float | None = None, out_dir: str | Path | None = None,
            plots: bool = True, params_path: str | Path | None = None,
            accept_zero_drift: bool = False) -> FitResult:
    """Fit a bench CSV; writes `<stem>.fit.json`, the PNG plots and the
    emulator parameter file `<stem>.params.toml` (or `params_path`).
    Raises ZeroDisagrees when consecutive zero brackets differ beyond the
    cells' noise (drift correction would then move every point by an
    unmeasured amount), unless `accept_zero_drift`: then the result, its
    JSON and its text carry the warning."""
    run = read_run(csv_path)
    zc = zero_check(run)
    warnings: list[str] = []
    if zc is not None and not zc["ok"]:
        what = (f"{run.path}: the zero brackets disagree beyond the load cells' noise: "
                f"{describe_disagreement(zc)}")
        if not accept_zero_drift:
            raise ZeroDisagrees(
                f"{what}. A rotor still turning, or a stand that moved, during a bracket "
                "would scale every point; the fit is refused (re-run the test, or "
                "--accept-zero-drift / accept_zero_drift=True to fit it anyway, flagged)", zc)
        warnings.append(f"{what}; fitted anyway (accept_zero_drift): the drift correction "
                        "may be wrong")
    rho = air_density(temperature_c, pressure_pa)
    zt = _drift_corrected(run, "thrust")
    zq = _drift_corrected(run, "torque")
    thrust, torque = zt.y, zq.y
    pts = _points(run, zt, zq)
    rotors = run.rotors
    active = [r for r in rotors if any(p[f"omega2:{r}"] > 0 for p in pts)]
    if not active:
        raise NotABenchRun(f"{run.path}: no rotor turned (every RPM reads 0)")
    yT = np.array([p["thrust"] for p in pts])
    yQ = np.array([p["torque"] for p in pts])
    cols = _columns(pts, active, None)
    wT = np.array([p.pop("_wT") for p in pts])
    wQ = np.array([p.pop("_wQ") for p in pts])
    covT = wT @ np.diag(zt.var) @ wT.T if zt.var.size else None
    covQ = wQ @ np.diag(zq.var) @ wQ.T if zq.var.size else None
    fT = ols(cols, yT, False, covT)
    fQ = ols(cols, yQ, False, covQ)
    base_cols = {k: v for k, v in cols.items() if k.startswith("k:")}
    fT1 = ols(base_cols, yT, True) if len(pts) > len(base_cols) + 1 else None
    fQ1 = ols(base_cols, yQ, True) if len(pts) > len(base_cols) + 1 else None
    rel = (run.meta.get("calibration") or {}).get("scale_rel_se") or [0.0, 0.0]
    _widen(fT, float(rel[0]))
    _widen(fQ, float(rel[1]))
    meta_rotors = {r["name"]: r for r in run.meta.get("stand", {}).get("rotors", [])}
    tau = _tau(run, active)
    v0 = _v_noload(run)
    out: dict[str, RotorFit] = {}
    for r in active:
        kt = fT.coef[f"k:{r}"]
        gq = fQ.coef[f"k:{r}"]
        spin = 1 if gq.value >= 0 else -1
        kq = Coef(abs(gq.value), tuple(sorted((spin * gq.ci95[0], spin * gq.ci95[1]))), gq.se)  # type: ignore[arg-type]
        rf = RotorFit(r, kt, kq, spin)
        if fT1 is not None and fQ1 is not None:
            kq1 = fQ1.coef[f"k:{r}"]
            rf.k_T_offset, rf.offset_T = fT1.coef[f"k:{r}"], fT1.coef["offset"]
            rf.k_Q_offset = Coef(abs(kq1.value), (min(spin * kq1.ci95[0], spin * kq1.ci95[1]),
                                                  max(spin * kq1.ci95[0], spin * kq1.ci95[1])),
                                 kq1.se)
            rf.offset_Q = fQ1.coef["offset"]
        if f"kp:{r}" in fT.coef:
            rf.k_T_pitch = fT.coef[f"kp:{r}"].value / kt.value
        if f"kp:{r}" in fQ.coef:
            rf.k_Q_pitch = fQ.coef[f"kp:{r}"].value / gq.value
        wm = [p[f"omega:{r}"] / (p[f"throttle:{r}"] / 100) * (v0 / p["voltage"])
              for p in pts if p[f"throttle:{r}"] > 1 and p["voltage"] > 0 and v0]
        rf.omega_max = float(np.median(wm)) if wm else None
        rf.tau_s = tau.get(r)
        d = diameter_m or meta_rotors.get(r, {}).get("prop_diameter_m")
        if d:
            rf.diameter_m = float(d)
            rf.C_T = 4 * math.pi**2 * kt.value / (rho * d**4)
            rf.C_Q = 4 * math.pi**2 * kq.value / (rho * d**5)
            rf.C_P = 2 * math.pi * rf.C_Q
            rf.figure_of_merit = rf.C_T**1.5 / (math.sqrt(2) * rf.C_P)
        out[r] = rf
    for p, res_t, res_q in zip(pts, fT.residuals, fQ.residuals, strict=True):
        p["thrust_residual"] = float(res_t)
        p["torque_residual"] = float(res_q)
        p_mech = sum(out[r].k_Q.value * p[f"omega:{r}"] ** 3 for r in active)
        p["p_mech"] = p_mech
        p["motor_efficiency"] = p_mech / p["p_el"] if p["p_el"] > 0 else None
        p["prop_N_per_W"] = p["thrust"] / p_mech if p_mech > 0 else None
        p["prop_g_per_W"] = p["thrust"] / G0 * 1000 / p_mech if p_mech > 0 else None
        p["overall_g_per_W"] = p["thrust"] / G0 * 1000 / p["p_el"] if p["p_el"] > 0 else None
    result = FitResult(run.path, out, fT, fQ, fT1, fQ1, pts, rho, _hysteresis(pts, active),
                       _torque_balance(out, pts), zero_check=zc, warnings=warnings)
    od = Path(out_dir) if out_dir is not None else run.path.parent
    od.mkdir(parents=True, exist_ok=True)
    stem = run.path.stem
    result.params_path = Path(params_path) if params_path else od / f"{stem}.params.toml"
    write_params(result, result.params_path, run)
    if plots:
        result.plots = _plots(result, run, thrust, torque, od / stem)
    result.json_path = od / f"{stem}.fit.json"
    result.json_path.write_text(jsonutil.dumps(result.to_dict(), indent=2) + "\n",
                                encoding="utf-8")
    return result


def _v_noload(run: RunData) -> float:
    v = [x for x, ph in zip(run.columns["voltage"], run.columns["phase"], strict=True)
         if ph == "zero" and x > 0]
    return float(np.mean(v[: max(1, len(v) // 4)])) if v else 0.0


def write_params(result: FitResult, path: Path, run: RunData) -> None:
    """The emulator's `--params` file (sim/README.md): [rotor.upper] (and
    [rotor.lower]) with the fitted coefficients; statistics under [meta]."""
    meta_rotors = {r["name"]: r for r in run.meta.get("stand", {}).get("rotors", [])}
    names = list(result.rotors)
    if len(names) > 2:
        raise NotABenchRun("the emulator's stand takes at most two rotors")
    sim_names = names if all(n in SIM_ROTORS for n in names) else list(SIM_ROTORS[: len(names)])
    lines = ["# written by `rotorlink bench fit` from " + str(result.csv_path), ""]
    for n, sn in zip(names, sim_names, strict=True):
        rf = result.rotors[n]
        lines.append(f"[rotor.{sn}]")
        lines.append(f"k_T = {rf.k_T.value:.8g}")
        lines.append(f"k_Q = {rf.k_Q.value:.8g}")
        if rf.k_T_pitch is not None and -10 <= rf.k_T_pitch <= 10:
            lines.append(f"k_T_pitch = {rf.k_T_pitch:.6g}")
        if rf.k_Q_pitch is not None and -10 <= rf.k_Q_pitch <= 10:
            lines.append(f"k_Q_pitch = {rf.k_Q_pitch:.6g}")
        if rf.tau_s is not None and 1e-3 <= rf.tau_s <= 10:
            lines.append(f"tau_s = {rf.tau_s:.4g}")
        if rf.omega_max is not None and 1 <= rf.omega_max <= 20000:
            lines.append(f"omega_max = {rf.omega_max:.6g}")
        ppr = meta_rotors.get(n, {}).get("pulses_per_rev")
        if ppr:
            lines.append(f"pulses_per_rev = {int(ppr)}")
        lines.append(f"spin = {rf.spin}")
        lines.append("")
    if len(names) == 1 and sim_names[0] == "lower":
        raise NotABenchRun("a one-rotor fit must map to the emulator's upper rotor")
    lines.append("[meta]")
    lines.append('generator = "rotorlink bench fit"')
    for n in names:
        rf = result.rotors[n]
        lines.append(f"{n}_k_T_ci95 = [{rf.k_T.ci95[0]:.8g}, {rf.k_T.ci95[1]:.8g}]")
        lines.append(f"{n}_k_Q_ci95 = [{rf.k_Q.ci95[0]:.8g}, {rf.k_Q.ci95[1]:.8g}]")
    lines.append(f"thrust_rmse_n = {result.thrust_fit.rmse:.6g}")
    lines.append(f"torque_rmse_nm = {result.torque_fit.rmse:.6g}")
    lines.append("")
    path.write_text("\n".join(lines), encoding="utf-8")


def _plots(result: FitResult, run: RunData, thrust: np.ndarray, torque: np.ndarray,
           base: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out: list[Path] = []
    pts = result.points
    names = list(result.rotors)
    run_name = run.path.stem  # every plot names the run it shows

    def save(fig: Any, suffix: str) -> None:
        # layout="constrained" and a tight bounding box: no label is clipped
        p = base.with_name(base.name + suffix)
        fig.savefig(p, dpi=90, bbox_inches="tight")
        plt.close(fig)
        out.append(p)

    fig, axes = plt.subplots(2, 2, figsize=(11, 8), layout="constrained")
    fig.suptitle(f"{run_name}: thrust and torque against rotor speed squared")
    for row, (key, fit, unit, coef, coef_unit) in enumerate((
            ("thrust", result.thrust_fit, "N", "k_T", "N·s²"),
            ("torque", result.torque_fit, "N·m", "k_Q", "N·m·s²"))):
        ax, axr = axes[row]
        for n in names:
            x = np.array([p[f"omega2:{n}"] for p in pts])
            y = np.array([p[key] for p in pts])
            ax.plot(x, y, "o", label=f"{n}: measured ({unit})")
            rf = result.rotors[n]
            k = rf.k_T.value if key == "thrust" else rf.spin * rf.k_Q.value
            xs = np.linspace(0, x.max(), 50)
            ax.plot(xs, k * xs, "-", label=f"{n}: {coef} = {abs(k):.4g} {coef_unit}")
            axr.plot(x, fit.residuals, "o", label=f"{n} ({unit})")
        ax.set_title(f"{key} fit")
        ax.set_xlabel("Ω² (rad²/s²)")
        ax.set_ylabel(f"{key} ({unit})")
        ax.legend(fontsize=8)
        axr.axhline(0, color="k", lw=0.5)
        axr.set_title(f"{key} residuals, RMSE {fit.rmse:.3g} {unit}")
        axr.set_xlabel("Ω² (rad²/s²)")
        axr.set_ylabel(f"{key} residual ({unit})")
        axr.legend(fontsize=8)
    save(fig, ".fit.png")
    # thrust against throttle over time: ramps (hysteresis) and steps
    fig, ax = plt.subplots(figsize=(7, 5), layout="constrained")
    c = run.columns
    for n in names:
        thr = np.asarray(c[f"throttle:{n}"], float)
        ph = np.asarray(c["phase"])
        for which, style in (("ramp_up", "-"), ("ramp_down", "--")):
            m = ph == which
            if m.any():
                ax.plot(thr[m], thrust[m], style, label=f"{n} {which} (N)")
        m = ph == "sample"
        if m.any():
            ax.plot(thr[m], thrust[m], ".", ms=2, label=f"{n} step samples (N)")
    ax.set_title(f"{run_name}: thrust against throttle")
    ax.set_xlabel("throttle (%)")
    ax.set_ylabel("thrust (N)")
    ax.legend(fontsize=8)
    save(fig, ".throttle.png")
    eff = [(p["thrust"], p["overall_g_per_W"], p["motor_efficiency"]) for p in pts
           if p["overall_g_per_W"] is not None and p["motor_efficiency"] is not None]
    if eff:
        # two panels on one thrust axis: each quantity on its own scale, none
        # hidden under the other (twin axes overlaid them)
        a = np.array(eff, float)
        fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 7), sharex=True,
                                          layout="constrained")
        fig.suptitle(f"{run_name}: efficiency against thrust")
        top.plot(a[:, 0], a[:, 1], "o-", label="overall efficiency (g/W)")
        top.set_ylabel("overall (g/W)")
        top.legend(fontsize=8)
        bottom.plot(a[:, 0], a[:, 2] * 100, "s-", color="C1",
                    label="motor + ESC efficiency (%)")
        bottom.set_ylabel("motor + ESC (%)")
        bottom.set_xlabel("thrust (N)")
        bottom.legend(fontsize=8)
        save(fig, ".efficiency.png")
    return out


def format_fit(r: FitResult) -> str:
    """The fit as text, one rotor a block."""
    lines = [f"fit of {r.csv_path} ({len(r.points)} points, air density {r.rho:.4f} kg/m^3)"]
    lines += [f"  WARNING: {w}" for w in r.warnings]
    for n, rf in r.rotors.items():
        lines.append(f"  rotor {n} (spin {rf.spin:+d}):")
        lines.append(f"    k_T = {rf.k_T.value:.6g} N*s^2  95% CI [{rf.k_T.ci95[0]:.6g}, "
                     f"{rf.k_T.ci95[1]:.6g}]")
        lines.append(f"    k_Q = {rf.k_Q.value:.6g} N*m*s^2  95% CI [{rf.k_Q.ci95[0]:.6g}, "
                     f"{rf.k_Q.ci95[1]:.6g}]")
        if rf.k_T_offset and rf.offset_T and rf.k_Q_offset and rf.offset_Q:
            lines.append(f"    with offset: k_T = {rf.k_T_offset.value:.6g} (+ "
                         f"{rf.offset_T.value:.3g} N), k_Q = {rf.k_Q_offset.value:.6g} (+ "
                         f"{rf.offset_Q.value:.3g} N*m)")
        if rf.k_T_pitch is not None:
            lines.append(f"    pitch: k_T_pitch = {rf.k_T_pitch:.4g}, k_Q_pitch = "
                         f"{rf.k_Q_pitch if rf.k_Q_pitch is not None else float('nan'):.4g}")
        if rf.tau_s is not None or rf.omega_max is not None:
            lines.append(f"    tau = {rf.tau_s or float('nan'):.4g} s, omega_max = "
                         f"{rf.omega_max or float('nan'):.5g} rad/s")
        if rf.C_T is not None:
            lines.append(f"    C_T = {rf.C_T:.4g}, C_Q = {rf.C_Q:.4g}, C_P = {rf.C_P:.4g}, "
                         f"FM = {rf.figure_of_merit:.3f} (D = {rf.diameter_m} m)")
    lines.append(f"  thrust RMSE {r.thrust_fit.rmse:.4g} N, torque RMSE "
                 f"{r.torque_fit.rmse:.4g} N*m")
    eff = [p for p in r.points if p.get("overall_g_per_W")]
    if eff:
        best = max(eff, key=lambda p: p["overall_g_per_W"])
        lines.append(f"  best overall efficiency {best['overall_g_per_W']:.3g} g/W at "
                     f"{best['thrust']:.3g} N (motor+ESC {best['motor_efficiency'] * 100:.1f} %)")
    if r.hysteresis:
        h = r.hysteresis
        lines.append(f"  ramp hysteresis: up - down thrust max {h['max_abs_thrust_diff']:.4g}"
                     f" N, mean {h['mean_thrust_diff']:.4g} N")
    if r.torque_balance and "omega_ratio_lower_over_upper" in r.torque_balance:
        lines.append(f"  torque balance at Omega_lower/Omega_upper = "
                     f"{r.torque_balance['omega_ratio_lower_over_upper']:.4f}")
    if r.params_path:
        lines.append(f"  emulator parameters: {r.params_path}")
    for p in r.plots:
        lines.append(f"  plot: {p}")
    return "\n".join(lines)
