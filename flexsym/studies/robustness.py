"""Robustness maps: the residual vibration each planner leaves over a grid of plant variants, computed on Dask.

A planner is designed on the arm file's model; the plant it meets differs. `robustness` runs every planner of
`flexsym.studies.compare.PLANNERS` that is asked for (the law of `compare.planner_law`, the same joint PD and friction
compensation, the torque limit of `compare.torque_limit`) on the 8-mode bench with friction, encoder and
noise, for every plant variant of the grid

* ``freq``: every eigenfrequency x factor, mode shapes unchanged (`effects.frequency_factor`: EI x factor^2);
* ``payload``: a tip mass added to the arm file's, kg (the `tip_payload` effect: J, frequencies, phi_i'(0)
  and shapes of the beam with the mass at the tip; identified values scaled by the same ratios);
* ``friction``: the bench's Coulomb and viscous levels Fs, Fv x factor (`effects.friction_factor`; the
  compensation keeps the nominal ones),

each an effect setting of the bench (`variant_effects`),

and records what it leaves after T (`compare.Outcome`): `true_residual_tip_deflection_peak`, max |theta_t -
theta_c| of the true state over [T, T + window], and `residual_tip_deflection_peak`, the same from the
measured signals (`flexsym.bench.metrics`, encoder and tip-sensor noise included). The result is an xarray Dataset
with dims (freq, payload, friction, planner).

Engine. The grid is cut into chunks of variants, payload by payload (a payload's modes are computed once
per chunk and scaled for the frequency factors: `effects.arm_modes`); each chunk is one Dask task that runs all
its variants and planners through the batched bench (`flexsym.bench.batch`). The tasks run on Dask's local
process pool (the default; no server) or, given a scheduler address, on a `dask.distributed` cluster whose workers have
flexsym installed. Planning is done once, before the tasks, on the nominal model, and so is the sampling of
each planner's references on the tick grid. A task keeps only the two peaks of each run (`batch.residual_peaks`).
"""

from __future__ import annotations

import math
import multiprocessing
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from threadpoolctl import threadpool_limits

from flexsym.bench import effects
from flexsym.bench.batch import residual_peaks, sample_references
from flexsym.bench.controllers import LawController
from flexsym.bench.effects import EffectSetting, frequency_factor, setting
from flexsym.bench.kernel import compiled_ticks
from flexsym.bench.laws import planner_law
from flexsym.bench.metrics import WINDOW
from flexsym.bench.plant import PLANT_MODES, Bench
from flexsym.errors import InputError
from flexsym.files.atomic import atomic_path
from flexsym.model.arm import Arm
from flexsym.paper import DEGREE
from flexsym.studies.compare import nominal_peaks, planner_task, torque_limit

if TYPE_CHECKING:
    import xarray as xr

METRICS = ("true_residual_tip_deflection_peak", "residual_tip_deflection_peak")
DIMS = ("freq", "payload", "friction", "planner")
#: default size of a Dask task (variants x planners): the batch shares its per-tick cost, and the tick matrices of
#: 256 runs (1 MB) stay in a core's cache (a batch several times larger is slower per run)
RUNS_PER_TASK = 256
CONNECT_TIMEOUT_S = 5.0  #: a scheduler that does not answer within this is reported, not waited for
ENGINES = ("dask-local", "dask-distributed")


def variant_effects(payload_kg: float, freq_factor: float, friction_factor: float) -> tuple[EffectSetting, ...]:
    """The bench effects of a plant variant (module docstring), none where it is the arm file's: the payload first,
    so that the variants of one payload share its modes (`flexsym.bench.effects.arm_modes`) and a frequency factor
    scales them."""
    return (payload_effect(payload_kg) + ((frequency_factor(freq_factor, "--freq"),) if freq_factor != 1.0 else ())
            + ((effects.friction_factor(friction_factor, "--friction"),) if friction_factor != 1.0 else ()))


def payload_effect(payload_kg: float) -> tuple[EffectSetting, ...]:
    """The bench effects of a tip payload added to the arm's (none for 0)."""
    return (setting("tip_payload", {"Mp": payload_kg, "Jp": 0.0}, "--payload"),) if payload_kg else ()


@dataclass(frozen=True)
class _Job:
    """What every task needs: the controllers of the planned laws (torque limit set, references sampled on the tick
    grid once, here: `LawController` keeps them) and the bench's settings."""

    arm: Arm
    controllers: tuple[LawController, ...]
    plant_modes: int
    torque_max: float
    theta_i: float
    window: float
    seed: int


def _outcomes(job: _Job, variants: Sequence[tuple[float, float, float]]) -> np.ndarray:
    """One task: the metrics (len(variants), planners, METRICS) of the variants (payload, freq_factor,
    friction_factor), every planner on each, in one batch per run length. BLAS on one thread: the matrices
    are about 20 x 20, too small for threads, and on a shared 2-core machine two BLAS threads spinning in each
    worker make the matrix exponentials of the variants' steppers the largest cost of a task."""
    with threadpool_limits(limits=1, user_api="blas"):
        return _task(job, variants)


def _task(job: _Job, variants: Sequence[tuple[float, float, float]]) -> np.ndarray:
    # no strain gauges: the metrics do not read them
    benches = [Bench(job.arm, job.plant_modes, torque_max=job.torque_max, effects=variant_effects(p, f, k),
                     kappa_positions_m=()) for p, f, k in variants]
    out = np.empty((len(variants), len(job.controllers), len(METRICS)))
    fs = job.arm.sensors.sample_rate_hz
    by_length: dict[int, list[int]] = {}
    for j, c in enumerate(job.controllers):
        by_length.setdefault(round((c.law.T + job.window) * fs), []).append(j)
    for group in by_length.values():
        # a bench's runs side by side (meant to reuse its tick matrices from the cache; no gain was measured)
        cases = [(i, j) for i in range(len(benches)) for j in group]
        duration = job.controllers[group[0]].law.T + job.window
        # the Outcome of `experiment.experiment`: `true_residual_tip_deflection` and the metrics' measured peak
        peaks = residual_peaks([benches[i] for i, _ in cases], [job.controllers[j] for _, j in cases], duration,
                               window=job.window, theta0=job.theta_i, seed=job.seed)
        for (i, j), row in zip(cases, peaks, strict=True):
            out[i, j] = row
    return out


def check_factors(values: Sequence[float], name: str, *, zero_ok: bool = False) -> tuple[float, ...]:
    """The grid values of one axis, refused unless finite and > 0 (>= 0 where zero is allowed)."""
    vals = tuple(float(v) for v in values)
    if not vals:
        raise InputError(f"{name}: at least one value is needed")
    for v in vals:
        if not math.isfinite(v) or v < 0 or (v == 0 and not zero_ok):
            raise InputError(f"{name}: {v!r} must be a finite number {'>= 0' if zero_ok else '> 0'}")
    return vals


def _chunks(nf: int, npay: int, nk: int, size: int, workers: int = 1) -> list[list[tuple[int, int, int]]]:
    """Tasks: lists of at most `size` grid cells (freq, payload, friction index), payload by payload (a task
    computes the modes of each of its payloads once), as many as a multiple of `workers` and of nearly equal
    size (no worker waits for the last, smaller task of another)."""
    cells = [(a, p, b) for p in range(npay) for b in range(nk) for a in range(nf)]
    count = min(len(cells), workers * math.ceil(math.ceil(len(cells) / size) / workers))
    return [cells[len(cells) * i // count : len(cells) * (i + 1) // count] for i in range(count)]


def _connect(address: str) -> Any:
    from distributed import Client

    try:
        return Client(address, timeout=f"{CONNECT_TIMEOUT_S}s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise InputError(f"scheduler: no Dask scheduler answers at '{address}' within {CONNECT_TIMEOUT_S:g} s "
                         f"({exc.__class__.__name__}: {str(exc).splitlines()[0] if str(exc) else 'no reply'})"
                         ) from None


def _compute(tasks: list[Any], scheduler: str | None, progress: Callable[[int, int], None]) -> list[np.ndarray]:
    """Run the delayed tasks: Dask's local process pool, or the distributed cluster at `scheduler`."""
    import dask

    total = len(tasks)
    if scheduler is None:
        progress(0, total)
        from dask.callbacks import Callback

        keys = {t.key for t in tasks}
        done = [0]

        def posttask(key: Any, result: Any, dsk: Any, state: Any, worker_id: Any) -> None:
            if key in keys:
                done[0] += 1
                progress(done[0], total)

        # fork, where there is one: spawned workers would re-run a caller's script that has no __main__ guard
        context = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
        with Callback(posttask=posttask), dask.config.set({"multiprocessing.context": context}):
            return list(dask.compute(*tasks, scheduler="processes", num_workers=os.cpu_count()))
    from distributed import as_completed

    client = _connect(scheduler)
    progress(0, total)
    try:
        futures = client.compute(tasks)
        for n, _ in enumerate(as_completed(futures), 1):
            progress(n, total)
        return client.gather(futures)
    finally:
        client.close()


def robustness(arm: Arm, T: float, theta_f: float, theta_i: float = 0.0, *,
               planners: Sequence[str] = ("polynomial", "zvd"), freq_factors: Sequence[float] = (1.0,),
               payloads: Sequence[float] = (0.0,), friction_factors: Sequence[float] = (1.0,),
               degree: int = DEGREE, plant_modes: int = PLANT_MODES, torque_max: float | None = None,
               window: float = WINDOW, seed: int = 0, shaper_modes: str = "closed_loop", scheduler: str | None = None,
               runs_per_task: int = RUNS_PER_TASK, progress: Callable[[int, int], None] | None = None) -> xr.Dataset:
    """The robustness map of the planners for the move theta_i -> theta_f (rad) in T (s) on the arm (module
    docstring): a Dataset with dims (freq, payload, friction, planner) and one variable per metric of METRICS
    (rad). payloads: tip mass added to the arm's, kg; factors: multiples of the nominal (1 = the arm file).
    torque_max: the bench's limit, N m (default: `compare.torque_limit`); scheduler: address of a dask.distributed
    scheduler (default: Dask's local process pool); progress(done, total) is called as tasks finish."""
    start = time.perf_counter()
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError(f"seed must be an integer >= 0, got {seed!r}")
    if isinstance(runs_per_task, bool) or not isinstance(runs_per_task, int) or runs_per_task < 1:
        raise InputError(f"runs_per_task must be an integer >= 1, got {runs_per_task!r}")
    freqs = check_factors(freq_factors, "--freq")
    pays = check_factors(payloads, "--payload", zero_ok=True)
    fricts = check_factors(friction_factors, "--friction")
    for p in pays:
        payload_effect(p)  # the effect's own range check, before anything runs
    move = planner_task(arm, T, theta_f, theta_i, degree=degree, planners=planners, plant_modes=plant_modes,
                        torque_max=torque_max, window=window, shaper_modes=shaper_modes)
    rate = arm.sensors.sample_rate_hz
    laws = {name: planner_law(name, move) for name in planners}
    used, lifted = torque_limit({n: nominal_peaks(law, rate)[1] for n, law in laws.items()},
                                arm.actuator.torque_max, torque_max)
    controllers = tuple(LawController(replace(law, torque_max=used), rate, name=n) for n, law in laws.items())
    sample_references(controllers)  # once, here, for every task
    if scheduler is None:
        compiled_ticks()  # here, once: the local pool's workers are forked from this process and inherit it
    job = _Job(arm, controllers, plant_modes, used, theta_i, window, seed)
    Bench(arm, plant_modes, torque_max=used)  # the bench's own checks, before the tasks

    import dask

    chunks = _chunks(len(freqs), len(pays), len(fricts), max(1, runs_per_task // len(planners)),
                     (os.cpu_count() or 1) if scheduler is None else 1)
    shared = dask.delayed(job, traverse=False)
    tasks = [dask.delayed(_outcomes, pure=False)(shared, [(pays[p], freqs[a], fricts[b]) for a, p, b in cells])
             for cells in chunks]
    results = _compute(tasks, scheduler, progress or (lambda done, total: None))
    data = np.empty((len(freqs), len(pays), len(fricts), len(planners), len(METRICS)))
    for cells, res in zip(chunks, results, strict=True):
        for (a, p, b), row in zip(cells, res, strict=True):
            data[a, p, b] = row
    elapsed = time.perf_counter() - start
    runs = data[..., 0].size
    import xarray as xr  # only when a map is made: `import flexsym` stays light

    ds = xr.Dataset(
        {name: (DIMS, data[..., m], {"units": "rad"}) for m, name in enumerate(METRICS)},
        coords={"freq": ("freq", np.array(freqs), {"long_name": "frequency factor", "units": "1"}),
                "payload": ("payload", np.array(pays), {"long_name": "added tip payload", "units": "kg"}),
                "friction": ("friction", np.array(fricts), {"long_name": "friction factor (Fs, Fv)", "units": "1"}),
                "planner": ("planner", list(planners))},
        attrs={"arm": arm.name, "T_s": T, "theta_i_rad": theta_i, "theta_f_rad": theta_f, "degree": degree,
               "plant_modes": plant_modes, "torque_max_used": used, "torque_max_lifted": int(lifted),
               "window_s": window, "seed": seed, "shaper_modes": shaper_modes, "runs": runs,
               "elapsed_s": elapsed, "runs_per_s": runs / elapsed,
               "engine": ENGINES[0] if scheduler is None else ENGINES[1]})
    ds["true_residual_tip_deflection_peak"].attrs["long_name"] = "peak tip deflection after T, true state"
    ds["residual_tip_deflection_peak"].attrs["long_name"] = "peak tip deflection after T, measured"
    return ds


def as_dict(ds: xr.Dataset, with_friction: bool = True) -> dict[str, Any]:
    """The map as JSON-able values: the axes, and per metric {planner: nested lists [freq][payload]([friction])}
    in rad; without `with_friction` the friction axis (one value) is left out."""
    out: dict[str, Any] = {"planners": [str(p) for p in ds.planner.values], "freq_factors": ds.freq.values.tolist(),
                           "payloads_kg": ds.payload.values.tolist()}
    if with_friction:
        out["friction_factors"] = ds.friction.values.tolist()
    for name in METRICS:
        var = ds[name] if with_friction else ds[name].isel(friction=0)
        out[name] = {str(p): var.sel(planner=p).values.tolist() for p in ds.planner.values}
    out.update({k: ds.attrs[k] for k in ("runs", "elapsed_s", "runs_per_s", "engine")})
    out["torque_max_used"] = ds.attrs["torque_max_used"]
    return out


def write_netcdf(ds: xr.Dataset, path: str | os.PathLike) -> None:
    """Write the map as netCDF (scipy's netCDF3 writer), whole or not at all (`flexsym.files.atomic.atomic_path`)."""
    p = Path(path)
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(p) as temporary:
            ds.to_netcdf(temporary, engine="scipy")
    except OSError as exc:
        raise InputError(f"out: cannot write '{p}' ({exc.strerror})") from None
