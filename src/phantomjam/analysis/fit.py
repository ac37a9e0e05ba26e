"""Estimate a driver's car-following parameters from the recordings of their drives
(``phantomjam fit``; docs/validation.md, "Parameter recovery").

**The model fitted.** The human driver of phantomjam.driver.human: at step t the driver acts on
what they perceived k steps before (the reaction time T_r = k·dt), extrapolated over T_r at the
perceived closing speed when they anticipate (the HDM), through the car-following intent of the
IDM family, a_wish = accel(s − T_r·Δv, v, v_l, a_l; T, a, b, s0, v0, …) ≥ −b_max. The intent goes
to the pedals through the driver's steady-state model of the car
(:func:`phantomjam.vehicle.pedals_for_accel`) at the current speed.

**What is compared.** The pedals sit between the intent and the car: the car's acceleration
lags the pedals (powertrain lag, brake), so it is not the intent. The recorded pedal positions
are the intent mapped through the car's steady-state inverse: so each recorded sample is mapped
back through that inverse (exact where the pedal is neither released nor saturated) to the
acceleration the driver asked for, and the model's a_wish is compared with it. Samples where
neither pedal is pressed (the foot moving between the pedals, or an intent in the brake's dead
zone) or a pedal is at its stop (the intent beyond it is censored) say nothing about the size of
the intent and are left out.

**The estimate.** Least squares (``scipy.optimize.least_squares``) of the intent's residual over
the time headway T and the maximum acceleration a (a nuisance parameter, reported too), for each
reaction delay k = 0 … 3 s / dt: the delay is discrete in steps, so it is profiled, and the
estimate is the k of least squared error. b, s0, v0, δ and the coolness are the recording's
(a choice: the fit names them in ``method``).

**The uncertainty.** The perception errors of the HDM are slow (τ̃ = 20 s), so the residuals are
correlated over tens of seconds and the least-squares standard errors would be far too small.
The confidence intervals are a block bootstrap: every run is cut into blocks of ``block_s``
(20 s, one error correlation time: a choice), the blocks are resampled with replacement, and the
whole fit (the profile over the delay included, within ±``profile_halfwidth`` steps of the
estimate) is repeated; the interval is the 2.5–97.5 % percentiles of the replicates.

**What is not identified.** Foot stiffness and compliance act only against the haptic guidance:
in a manual drive the foot's stiffness moves the pedal only during the milliseconds the pedal
takes to settle (below the 10 Hz recording), and there is no guidance to comply with. They are
reported with ``"identified": false``; a haptic drive is refused rather than fitted with a model
that leaves the guidance out.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from phantomjam.io import DataFileError
from phantomjam.recording import Recording

FIT_CONDITIONS = ("manual", "direct")  # no guidance moves the pedals
MAX_REACTION_S = 3.0  # ego.human.reaction_time_s's upper bound (phantomjam.config)
MIN_USABLE_S = 30.0  # a run with less car following than this is refused
PEDAL_ON = 1e-4  # a pedal below this is released
PEDAL_STOP = 1.0 - 1e-4  # a pedal above this is at its stop
# the fitted parameters: name, scenario field, lower and upper bound, start
FREE = (
    ("time_headway_s", "ego.human.time_headway_s", 0.1, 5.0, 1.2),
    ("max_accel_mps2", "ego.human.max_accel_mps2", 0.1, 5.0, 1.4),
)
NOT_IDENTIFIED = {
    "foot_stiffness_npr": "in a manual drive the foot's stiffness acts only while the pedal"
    " settles (milliseconds, below the recording's rate)",
    "compliance": "compliance acts only against the haptic guidance, absent in a manual drive",
}


class FitError(DataFileError):
    """A recording cannot be fitted; the message names the run folder."""


@dataclasses.dataclass(frozen=True)
class RunData:
    """One manual drive, step by step (the ego's perception and its intent from the pedals)."""

    directory: Path
    condition: str
    seed: int
    dt_s: float
    model: str
    gap_m: np.ndarray
    speed_mps: np.ndarray
    lead_speed_mps: np.ndarray
    lead_accel_mps2: np.ndarray
    intent_mps2: np.ndarray  # the acceleration the recorded pedals ask for (NaN: not usable)
    fixed: dict[str, float]  # v0, b, s0, delta, coolness, b_max

    @property
    def usable_s(self) -> float:
        k = round(MAX_REACTION_S / self.dt_s)
        return float(np.isfinite(self.intent_mps2[k:]).sum() * self.dt_s)


def intent_from_pedals(vehicle, accel_pedal, brake_pedal, v) -> np.ndarray:
    """The acceleration a driver asks for with these pedal positions at speed v: the inverse of
    :func:`phantomjam.vehicle.pedals_for_accel` (same car, same steady state); NaN where neither
    pedal is pressed or one is at its stop (there the intent is not determined)."""
    from phantomjam.vehicle.dynamics import max_drive_force, resistance

    m = float(vehicle.mass_kg)
    eb = float(vehicle.engine_brake_nspm) * v
    res = np.asarray(resistance(vehicle, v), float)
    fmax = np.asarray(max_drive_force(vehicle, v), float)
    # accelerator: s = (need + eb)/(F_max + eb); brake: s = (−eb − need)/(m·b_max)
    need_accel = accel_pedal * (fmax + eb) - eb
    need_brake = -eb - brake_pedal * m * float(vehicle.max_brake_decel_mps2)
    need = np.where(accel_pedal >= PEDAL_ON, need_accel, need_brake)
    intent = (need - res) / m
    pressed = (accel_pedal >= PEDAL_ON) | (brake_pedal >= PEDAL_ON)
    stopped = (accel_pedal > PEDAL_STOP) | (brake_pedal > PEDAL_STOP)
    return np.where(pressed & ~stopped, intent, np.nan)


def load_run(directory: str | Path, model: str | None = None) -> RunData:
    """A drive's recording, checked: a manual (or direct) drive, with the traffic at every
    step or interpolated to it, and enough car following to fit."""
    from phantomjam.engine.params import vehicle_params

    d = Path(directory)
    rec = Recording.read(d)
    sc = rec.scenario
    cond = sc.ego.condition
    if cond not in FIT_CONDITIONS:
        raise FitError(
            f"{d}: a {cond} drive (ego.condition = {cond!r}); the fit needs drives without"
            f" guidance (allowed: {', '.join(FIT_CONDITIONS)})"
        )
    n = len(rec.time_s)
    dt = sc.time.dt_s
    if n * dt < MAX_REACTION_S + MIN_USABLE_S:
        raise FitError(
            f"{d}: {n * dt:g} s recorded, too short to fit (allowed: at least"
            f" {MAX_REACTION_S + MIN_USABLE_S:g} s)"
        )
    leader = sc.ring.vehicles - 1
    if leader < 1:
        raise FitError(f"{d}: the ego drives alone on the ring (ring.vehicles = 1): no leader")
    t_tr = rec.traffic_time_s
    lead_v = np.interp(rec.time_s, t_tr, rec.traffic["speed_mps"][:, leader])
    lead_a = np.interp(rec.time_s, t_tr, rec.traffic["accel_mps2"][:, leader])
    vp = vehicle_params(sc)
    v = rec.ego["speed_mps"].astype(float)
    intent = intent_from_pedals(
        vp, rec.ego["accel_pedal"].astype(float), rec.ego["brake_pedal"].astype(float), v
    )
    # the intent is asked at the step's start and reaches the car during it: the recorded
    # position (at the step's end) is the intent of the same step
    tr = sc.traffic
    run = RunData(
        directory=d,
        condition=cond,
        seed=sc.seed,
        dt_s=dt,
        model=model or sc.ego.human.model or tr.model,
        gap_m=rec.ego["gap_m"].astype(float),
        speed_mps=v,
        lead_speed_mps=lead_v,
        lead_accel_mps2=lead_a,
        intent_mps2=intent,
        fixed={
            "v0": sc.desired_speed_mps,
            "b": tr.comfort_decel_mps2,
            "s0": tr.min_gap_m,
            "delta": tr.delta,
            "coolness": tr.coolness,
            "b_max": sc.ego.vehicle.max_brake_decel_mps2,
            "a": sc.ego.human.max_accel_mps2 or tr.max_accel_mps2,
        },
    )
    if run.usable_s < MIN_USABLE_S:
        raise FitError(
            f"{d}: only {run.usable_s:g} s with a pedal pressed and not at its stop, too little"
            f" to fit (allowed: at least {MIN_USABLE_S:g} s)"
        )
    return run


# ----------------------------------------------------------------------------- the model


@dataclasses.dataclass(frozen=True)
class Samples:
    """Every run's usable samples, concatenated: the index of each sample's step in the
    concatenated perception, the block of every step (for the bootstrap and the perception
    errors) and each sample's intent."""

    gap: np.ndarray
    v: np.ndarray
    vl: np.ndarray
    al: np.ndarray
    fixed: np.ndarray  # (steps, 7): v0, b, s0, delta, coolness, b_max, a per step
    step_block: np.ndarray  # (steps,) block of each step
    index: np.ndarray  # (samples,) step of each sample
    intent: np.ndarray  # (samples,)
    dt_s: float
    model: str
    blocks: int

    @property
    def block(self) -> np.ndarray:
        return self.step_block[self.index]


def samples_of(runs: Sequence[RunData], block_s: float) -> Samples:
    dts = {r.dt_s for r in runs}
    if len(dts) > 1:
        raise FitError(f"the runs have different time steps ({sorted(dts)} s): fit them apart")
    models = {r.model for r in runs}
    if len(models) > 1:
        raise FitError(f"the runs' drivers follow different models {sorted(models)}: give --model")
    dt = dts.pop()
    k_max = round(MAX_REACTION_S / dt)
    per_block = max(1, round(block_s / dt))
    cols: dict[str, list] = {k: [] for k in ("gap", "v", "vl", "al", "fixed", "index",
                                             "step_block", "intent")}  # fmt: skip
    offset, block0 = 0, 0
    for r in runs:
        n = len(r.speed_mps)
        cols["gap"].append(r.gap_m)
        cols["v"].append(r.speed_mps)
        cols["vl"].append(r.lead_speed_mps)
        cols["al"].append(r.lead_accel_mps2)
        f = r.fixed
        row = [f["v0"], f["b"], f["s0"], f["delta"], f["coolness"], f["b_max"], f["a"]]
        cols["fixed"].append(np.tile(np.asarray(row, float), (n, 1)))
        cols["step_block"].append(block0 + np.arange(n) // per_block)
        t = np.arange(k_max, n)
        t = t[np.isfinite(r.intent_mps2[t])]
        cols["index"].append(offset + t)
        cols["intent"].append(r.intent_mps2[t])
        offset += n
        block0 += (n + per_block - 1) // per_block
    out = {k: np.concatenate(v) for k, v in cols.items()}
    return Samples(
        gap=out["gap"], v=out["v"], vl=out["vl"], al=out["al"], fixed=out["fixed"],
        step_block=out["step_block"].astype(np.int32), index=out["index"].astype(np.int32),
        intent=out["intent"], dt_s=dt, model=models.pop(), blocks=block0,
    )  # fmt: skip


# Levenberg–Marquardt steps: from the start values the fit converges (to 1e-6 s in T) within
# about ten; the bootstrap's replicates start at the estimate
LM_ITERATIONS = 25
BOOTSTRAP_ITERATIONS = 10


def _solver(model: str, anticipates: bool, free_accel: bool, iterations: int):
    """A jitted solver: (ks, weights (R, samples), start, data) → (θ, weighted SSE) of shape
    (R, K, p) and (R, K): the least-squares fit at every delay k for every weighting (bootstrap
    replicate), by Levenberg–Marquardt within the bounds (projected). θ = (T,) or (T, a)."""
    import jax
    import jax.numpy as jnp

    from phantomjam.traffic.models import CarFollowing, accel

    lo = jnp.asarray([p[2] for p in FREE[: 1 + free_accel]])
    hi = jnp.asarray([p[3] for p in FREE[: 1 + free_accel]])

    def residual(theta, k, data):
        gap, v, vl, al, fixed, index, intent, dt = data
        j = index - k
        s, vj, vlj, alj = gap[j], v[j], vl[j], al[j]
        if anticipates:
            s = s - k * dt * (vj - vlj)
        f = fixed[index]
        a = theta[1] if free_accel else f[:, 6]
        cf = CarFollowing(desired_speed_mps=f[:, 0], time_headway_s=theta[0], max_accel_mps2=a,
                          comfort_decel_mps2=f[:, 1], min_gap_m=f[:, 2], delta=f[:, 3],
                          coolness=f[:, 4])  # fmt: skip
        return jnp.maximum(accel(model, s, vj, vlj, alj, cf), -f[:, 5]) - intent

    jac = jax.jacfwd(residual)

    def solve(k, w, start, data):
        def cost(th):
            r = residual(th, k, data)
            return jnp.sum(w * r * r)

        def step(_, carry):
            th, c, lam = carry
            r, jm = residual(th, k, data), jac(th, k, data)
            g = jm.T @ (w * r)
            h = jm.T @ (w[:, None] * jm)
            trial = jnp.clip(th - jnp.linalg.solve(h + lam * jnp.diag(jnp.diag(h) + 1e-12), g),
                             lo, hi)  # fmt: skip
            ct = cost(trial)
            better = ct < c
            return (jnp.where(better, trial, th), jnp.where(better, ct, c),
                    jnp.where(better, lam * 0.3, lam * 10.0))  # fmt: skip

        th, c, _ = jax.lax.fori_loop(0, iterations, step, (start, cost(start), 1e-3))
        return th, c

    over_k = jax.vmap(solve, in_axes=(0, None, None, None))
    over_w = jax.vmap(over_k, in_axes=(None, 0, None, None))
    residuals = jax.jit(residual)
    return jax.jit(over_w), residuals


@dataclasses.dataclass(frozen=True)
class Fit:
    k: int
    theta: np.ndarray
    sse: float
    profile: list[tuple[int, float, np.ndarray]]  # (k, sse, θ) of every delay tried


class Fitter:
    """The least-squares fit of one driver's samples at given delays and weightings."""

    def __init__(self, samples: Samples, anticipates: bool, free_accel: bool):
        self.s = samples
        self.solve, self.res = _solver(samples.model, anticipates, free_accel, LM_ITERATIONS)
        self.refine, _ = _solver(samples.model, anticipates, free_accel, BOOTSTRAP_ITERATIONS)
        self.start = np.array([p[4] for p in FREE[: 1 + free_accel]], np.float32)
        s = samples
        self.data = (s.gap, s.v, s.vl, s.al, s.fixed, s.index, s.intent, s.dt_s)

    def intent_residual(self, theta, k) -> np.ndarray:
        """The intent's residual [m/s²] of every sample."""
        return np.asarray(self.res(np.asarray(theta, np.float32), k, self.data), float)

    def fit(self, ks: Sequence[int], weights: np.ndarray | None = None, start=None) -> list[Fit]:
        """The best delay of ``ks`` and its θ, for each row of ``weights`` (R, samples); from
        ``start`` (an earlier estimate: fewer steps) or the default start."""
        w = np.ones((1, len(self.s.intent))) if weights is None else weights
        ks = np.asarray(list(ks), np.int32)
        solve = self.solve if start is None else self.refine
        th0 = self.start if start is None else np.asarray(start, np.float32)
        theta, sse = (np.asarray(x, float) for x in solve(ks, w.astype(np.float32), th0,
                                                          self.data))  # fmt: skip
        out = []
        for r in range(w.shape[0]):
            i = int(np.argmin(sse[r]))
            profile = [(int(k), float(sse[r, j]), theta[r, j]) for j, k in enumerate(ks)]
            out.append(Fit(int(ks[i]), theta[r, i], float(sse[r, i]), profile))
        return out


def fit_runs(
    directories: Sequence[str | Path],
    bootstrap: int = 100,
    block_s: float = 20.0,
    seed: int = 0,
    anticipates: bool = True,
    model: str | None = None,
    profile_halfwidth: int = 3,
    free_accel: bool = False,
) -> dict[str, Any]:
    """The fit of one driver's drives as the JSON-ready dict ``phantomjam fit`` writes."""
    if not directories:
        raise FitError("no run folders given")
    if bootstrap < 0:
        raise FitError(f"bootstrap = {bootstrap}: the number of replicates (allowed: ≥ 0)")
    runs = [load_run(d, model) for d in directories]
    return fit_samples(runs, samples_of(runs, block_s), bootstrap, block_s, seed, anticipates,
                       profile_halfwidth, free_accel)  # fmt: skip


BOOTSTRAP_CHUNK = 50  # replicates per solver call (memory: chunk × delays × samples)


def fit_samples(runs, samples, bootstrap, block_s, seed, anticipates, profile_halfwidth,
                free_accel) -> dict[str, Any]:  # fmt: skip
    fitter = Fitter(samples, anticipates, free_accel)
    k_max = round(MAX_REACTION_S / samples.dt_s)
    (best,) = fitter.fit(range(0, k_max + 1))
    # block bootstrap: resample blocks with replacement, refit (delay profiled near the best)
    rng = np.random.default_rng(seed)
    near = range(max(0, best.k - profile_halfwidth), min(k_max, best.k + profile_halfwidth) + 1)
    draws = rng.integers(0, samples.blocks, (bootstrap, samples.blocks))
    counts = (
        np.stack([np.bincount(d, minlength=samples.blocks) for d in draws]) if bootstrap else []
    )
    reps = []
    for i in range(0, bootstrap, BOOTSTRAP_CHUNK):
        w = counts[i : i + BOOTSTRAP_CHUNK][:, samples.block].astype(float)
        reps += [[f.k * samples.dt_s, *f.theta] for f in fitter.fit(near, w, best.theta)]
    names = ["reaction_time_s", *(p[0] for p in FREE[: len(best.theta)])]
    estimates = [best.k * samples.dt_s, *best.theta]
    reps_a = np.asarray(reps, float).reshape(-1, len(names))
    edge = [f for f in reps_a[:, 0] if round(f / samples.dt_s) in (near[0], near[-1])]
    params: dict[str, Any] = {}
    for i, name in enumerate(names):
        lo, hi = np.percentile(reps_a[:, i], [2.5, 97.5]) if bootstrap else (math.nan,) * 2
        params[name] = {"estimate": _num(estimates[i]), "ci_low": _num(lo), "ci_high": _num(hi)}
    if not free_accel:
        params["max_accel_mps2"] = {"estimate": None, "ci_low": None, "ci_high": None,
                                    "identified": False, "reason": "held at the recording's"
                                    f" value, {_num(runs[0].fixed['a'])} m/s² (--free-accel"
                                    " fits it)"}  # fmt: skip
    for name, why in NOT_IDENTIFIED.items():
        params[name] = {"estimate": None, "ci_low": None, "ci_high": None,
                        "identified": False, "reason": why}  # fmt: skip
    res = fitter.intent_residual(best.theta, best.k)
    run_rows, start = [], 0
    for r in runs:
        n_used = int(np.isfinite(r.intent_mps2[k_max:]).sum())
        part = res[start : start + n_used]
        start += n_used
        run_rows.append({
            "directory": str(r.directory), "condition": r.condition, "seed": r.seed,
            "duration_s": _num(len(r.speed_mps) * r.dt_s), "samples_used": n_used,
            "rms_residual_mps2": _num(float(np.sqrt(np.mean(part**2)))),
        })  # fmt: skip
    fixed_names = ("v0_mps", "comfort_decel_mps2", "min_gap_m", "delta", "coolness",
                   "max_brake_decel_mps2", "max_accel_mps2")  # fmt: skip
    fixed = dict(zip(fixed_names, map(_num, runs[0].fixed.values()), strict=True))
    if free_accel:
        fixed.pop("max_accel_mps2")
    method = {
        "description": "least squares of the car-following intent (the recorded pedals through"
        " the car's steady-state inverse) against the model on the recorded perception,"
        " delayed by the reaction time (profiled over whole steps); confidence intervals:"
        " block bootstrap over the runs' blocks (phantomjam.analysis.fit)",
        "model": samples.model,
        "anticipates": anticipates,
        "fixed": fixed,
        "ci_level": 0.95,
        "bootstrap_replicates": bootstrap,
        "bootstrap_block_s": block_s,
        "bootstrap_seed": seed,
        "bootstrap_at_profile_edge": len(edge),
        "samples": len(samples.intent),
        "rms_residual_mps2": _num(float(np.sqrt(np.mean(res**2)))),
        "profile": [
            {
                "reaction_time_s": _num(k * samples.dt_s),
                "sse_m2ps4": _num(sse),
                **{names[i + 1]: _num(x) for i, x in enumerate(th)},
            }
            for k, sse, th in best.profile
        ],  # fmt: skip
    }
    return {"parameters": params, "runs": run_rows, "method": method}


def _num(x) -> float | None:
    x = float(x)
    return round(x, 6) if math.isfinite(x) else None


# ----------------------------------------------------------------------------- a population

# the fitted parameters' scenario fields
FIELDS = {"reaction_time_s": "ego.human.reaction_time_s", **{p[0]: p[1] for p in FREE}}


def fit_population(study_dir: str | Path, **options: Any) -> dict[str, Any]:
    """Every participant of a study folder fitted from their manual drive(s): a population
    file (``format`` POPULATION_FORMAT) that a study config reads as ``population_file``
    (phantomjam.study.config): participant i of that study takes person ((i − 1) mod n)'s
    fitted parameters over the ones it draws."""
    from phantomjam.study.config import POPULATION_FORMAT
    from phantomjam.study.folder import RUNS, open_study

    study = open_study(study_dir)
    manual = study.sessions[study.sessions["condition"] == "manual"]
    if manual.empty:
        raise FitError(f"{study.directory}: no manual drives to fit (conditions:"
                       f" {', '.join(sorted(set(study.sessions['condition'])))})")  # fmt: skip
    people, method = [], None
    for number, rows in manual.groupby("participant", sort=True):
        dirs = [study.directory / RUNS / run for run in rows["run"]]
        result = fit_runs(dirs, **options)
        method = result["method"]
        fitted = {k: v for k, v in result["parameters"].items() if v["estimate"] is not None}
        people.append({
            "participant": int(number),
            "parameters": {FIELDS[k]: v["estimate"] for k, v in fitted.items()},
            "intervals": {FIELDS[k]: [v["ci_low"], v["ci_high"]] for k, v in fitted.items()},
            "runs": [str(d) for d in dirs],
        })  # fmt: skip
    assert method is not None
    method = {k: v for k, v in method.items() if k not in ("profile", "samples",
                                                          "rms_residual_mps2")}  # fmt: skip
    return {
        "format": POPULATION_FORMAT,
        "study": str(study.directory),
        "description": "participants fitted by phantomjam fit --population: each person's"
        " parameters, the 95 % block-bootstrap interval of each, and the drives fitted",
        "people": people,
        "method": method,
    }
