"""Mutation fuzz of records (issue 20): clean records broken one way at a time, the way real ones go wrong, through
`flexsym diagnose` and `flexsym identify`.

    .venv/bin/python tests/fuzz_records.py [--count 200] [--seed 0] [--timeout 120] [--out FILE]

(results of a run: benchmarks/results/fuzz_records.json)

Each case takes a clean record (a two-slew record of the second bench for the diagnosis, a sweep of flexsym's
bench for the identification; the example records of another simulator too, where FLEXSYM_EXAMPLE_RECORDS names
their folder), applies one mutation of a random kind and runs the command in this process, with a time limit.
Counted: tracebacks (any exception that escapes the command line, or its `internal error` line), hangs (past the
time limit), and faults left unflagged: a mutation that breaks a channel (absurd cells, a spike, a stuck stretch,
a scaled channel) must end in exit 2 with a message naming that column, or in exit 0 with a `data_quality` finding
on it. The other mutations (header, metadata, rows, sample rate) only have to end in exit 0 with valid JSON or in
exit 1/2 with one line on stderr. tests/test_fuzz_records.py runs a few dozen of them (slow).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import os
import re
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

FAULTS = ("glitch", "spike", "stuck_whole", "stuck_stretch", "scale")
BENIGN = ("header", "metadata", "rows", "sample_rate", "cell", "offset")
KINDS = FAULTS + BENIGN
#: the diagnosis's candidates in the fuzz: a friction, an actuator and a structural effect, each fitted by the same
#: least squares (the whole catalogue takes three times as long and goes through the same numerical layers)
EFFECTS = "coulomb_friction,torque_gain,beam_stiffness"
SCALES = (1e12, 1e-12, -1.0, 1e3, 1e-3, 180 / math.pi, math.pi / 180, 10.0, 0.1, -3.0, 5.0, 1e6)


@dataclass(frozen=True)
class Case:
    """One mutated record: its text, what was done, and the channel it broke (None: no channel fault)."""

    text: str
    kind: str
    what: str
    channel: str | None


def _split(text: str) -> tuple[list[str], list[str], np.ndarray]:
    lines = text.splitlines()
    at = next(i for i, line in enumerate(lines) if not line.startswith("#"))
    names = lines[at].split(",")
    data = np.loadtxt(lines[at + 1:], delimiter=",", ndmin=2)
    return lines[:at], names, data


def _join(meta: list[str], names: list[str], data: np.ndarray) -> str:
    rows = [",".join(repr(float(v)) for v in row) for row in data]
    return "\n".join([*meta, ",".join(names), *rows]) + "\n"


def _changed(before: np.ndarray, after: np.ndarray, name: str) -> bool:
    """Whether a mutation changed a channel materially: by more than 20 times its sample-to-sample noise (a
    stuck stretch where the channel did not move anyway is no fault of the data)."""
    noise = float(np.median(np.abs(np.diff(before)))) + 1e-12 * float(np.max(np.abs(before)) + 1e-300)
    if name == "theta_c":
        noise = max(noise, 2 * math.pi / 16000)
    if name == "tau":
        noise = max(noise, 0.02)
    return bool(np.max(np.abs(after - before)) > 20 * noise)


def mutate(text: str, rng: np.random.Generator, kind: str | None = None) -> Case:
    """One random mutation of the record `text` (kinds: FAULTS break a channel, BENIGN the rest)."""
    kind = kind or str(rng.choice(KINDS))
    meta, names, data = _split(text)
    n = len(data)
    channels = [c for c in names if c in ("tau", "theta_c", "theta_t", "tip_acc") or c.startswith("kappa_")]
    c = str(rng.choice(channels))
    j = names.index(c)
    col = data[:, j].copy()
    fs = 1 / float(data[1, 0] - data[0, 0])
    if kind in FAULTS:
        new = col.copy()
        if kind == "glitch":
            value = float(rng.choice([1e30, -1e30, 1e308, -1e308, 1e12, 1e20]))
            rows = rng.choice(n, size=int(rng.integers(1, 4)), replace=False)
            new[rows] = value
            what = f"{c}: {len(rows)} cell(s) set to {value:g}"
        elif kind == "spike":
            k, m = int(rng.integers(0, n - 3)), int(rng.integers(1, 4))
            height = float(rng.choice([10, 100, 1000])) * (np.ptp(col) + 1e-9) * float(rng.choice([-1, 1]))
            new[k:k + m] += height
            what = f"{c}: rows {k + 1}-{k + m} off by {height:.3g}"
        elif kind == "stuck_whole":
            value = float(rng.choice([0.0, col[0], col[n // 2]]))
            new[:] = value
            what = f"{c}: constant {value:g} over the record"
        elif kind == "stuck_stretch":
            L = int(round(0.5 * fs))
            k = int(rng.integers(0, max(n - L, 1)))
            new[k:k + L] = 0.0 if rng.random() < 0.5 else col[k]
            what = f"{c}: rows {k + 1}-{k + L} held at {new[k]:g}"
        else:
            factor = float(rng.choice(SCALES))
            new = col * factor
            what = f"{c}: scaled by {factor:g}"
        data[:, j] = new
        broken = c if _changed(col, new, c) else None
        return Case(_join(meta, names, data), kind, what, broken)
    if kind == "header":
        i = int(rng.integers(0, len(names)))
        old = names[i]
        names[i] = str(rng.choice([old.upper(), old + " ", old[:-1], old.replace("_", ""), "", names[(i + 1) %
                                   len(names)], old + "x"]))
        return Case(_join(meta, names, data), kind, f"header {old!r} -> {names[i]!r}", None)
    if kind == "metadata":
        i = int(rng.integers(0, len(meta))) if meta else 0
        choice = int(rng.integers(0, 5))
        if choice == 0 and meta:
            gone = meta.pop(i)
            what = f"metadata line removed: {gone[:40]!r}"
        elif choice == 1:
            meta.append(str(rng.choice(["# sample_rate_hz: 4000", "# note", "#", "# kappa_positions_m: [1, 2]",
                                        "# arm: 3", "# controller: {\"feedback\": 1}"])))
            what = f"metadata line added: {meta[-1]!r}"
        elif choice == 2 and meta:
            key = meta[i].split(":")[0]
            meta[i] = key + ": " + str(rng.choice(["NaN", "[]", "{}", "\"x\"", "-1", "1e400", "true", "null"]))
            what = f"metadata value changed: {meta[i]!r}"
        elif choice == 3:
            meta = [m.replace("kappa_positions_m: [", "kappa_positions_m: [0.0, ") for m in meta]
            what = "one gauge position too many"
        else:
            meta = [m.replace("controller: {", "controller: {\"experiment\": {\"kind\": \"sweep\", \"f0\": 50, "
                              "\"f1\": 1}, ") for m in meta]
            what = "a sweep band f0 > f1 in the controller metadata"
        return Case(_join(meta, names, data), kind, what, None)
    if kind == "rows":
        choice = int(rng.integers(0, 4))
        if choice == 0:
            keep = int(rng.integers(1, n))
            data, what = data[:keep], f"truncated to {keep} rows"
        elif choice == 1:
            k = int(rng.integers(1, n))
            data, what = np.insert(data, k, data[k], axis=0), f"row {k + 1} repeated"
        elif choice == 2:
            k = int(rng.integers(1, n - 1))
            data, what = np.delete(data, k, axis=0), f"row {k + 1} dropped"
        else:
            text_rows = _join(meta, names, data).splitlines()
            k = int(rng.integers(len(meta) + 1, len(text_rows)))
            text_rows[k] = text_rows[k].rsplit(",", 1)[0]
            return Case("\n".join(text_rows) + "\n", kind, f"line {k + 1} lost its last cell", None)
        return Case(_join(meta, names, data), kind, what, None)
    if kind == "sample_rate":
        factor = float(rng.choice([2.0, 0.5, 1000.0, 1.001, 4.0]))
        meta = [re.sub(r"sample_rate_hz: .*", f"sample_rate_hz: {fs * factor!r}", m) for m in meta]
        if rng.random() < 0.5:  # the time column follows: a consistent but wrong rate
            data[:, names.index("t")] = data[:, names.index("t")] / factor
            what = f"sample rate x {factor:g}, t with it"
        else:
            what = f"sample rate x {factor:g}"
        return Case(_join(meta, names, data), kind, what, None)
    if kind == "cell":
        text_rows = _join(meta, names, data).splitlines()
        k = int(rng.integers(len(meta) + 1, len(text_rows)))
        cells = text_rows[k].split(",")
        i = int(rng.integers(0, len(cells)))
        cells[i] = str(rng.choice(["nan", "inf", "-inf", "", "1,2", "x", "1e999", "0x10", "1_000", " 1 "]))
        text_rows[k] = ",".join(cells)
        return Case("\n".join(text_rows) + "\n", kind, f"line {k + 1}, cell {i + 1} -> {cells[i]!r}", None)
    # offset: a constant added (an encoder's zero, a gauge's bias): not a fault of the channel's scale
    delta = float(rng.choice([0.1, -2.0, 100.0])) * (np.ptp(col) + 1e-9)
    data[:, j] = col + delta
    return Case(_join(meta, names, data), kind, f"{c}: offset by {delta:.3g}", None)


class Hang(Exception):
    pass


def run_cli(argv: list[str], timeout: float) -> tuple[str, int | None, str, str]:
    """Run the command line in this process: (outcome, exit status, stdout, stderr); outcome is ok, traceback
    (an exception escaped, or an internal error line) or hang."""
    from flexsym.cli import main

    out, err = io.StringIO(), io.StringIO()

    def alarm(signum, frame):
        raise Hang

    old = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, timeout)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            rc = main(argv)
    except Hang:
        return "hang", None, out.getvalue(), err.getvalue()
    except BaseException as exc:  # noqa: BLE001 - the point is to count every escape
        return "traceback", None, out.getvalue(), f"{type(exc).__name__}: {exc}"
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    if "internal error" in err.getvalue() or "Traceback" in err.getvalue():
        return "traceback", rc, out.getvalue(), err.getvalue()
    return "ok", rc, out.getvalue(), err.getvalue()


def judge(case: Case, rc: int | None, stdout: str, stderr: str) -> str | None:
    """Why the outcome breaks the property (None: it holds)."""
    errors = [line for line in stderr.splitlines() if line.startswith("error:")]
    if rc == 0:
        try:
            result = json.loads(stdout)
        except ValueError:
            return "exit 0 without valid JSON"
        if case.channel is not None:
            quality = result.get("data_quality")
            qualities = quality if isinstance(quality, list) else [quality]
            named = any(q and q["channels"].get(case.channel, {}).get("findings") for q in qualities)
            if not named:
                return f"unflagged: exit 0 without a data_quality finding on {case.channel}"
        return None
    if rc in (1, 2):
        if len(errors) != 1:
            return f"exit {rc} with {len(errors)} error lines"
        if case.channel is not None and (rc != 2 or not re.search(rf"\b{case.channel}\b", errors[0])):
            return f"unflagged: exit {rc} without naming {case.channel}: {errors[0][:160]}"
        return None
    return f"exit status {rc}"


def base_records(folder: Path) -> dict[str, list[Path]]:
    """The clean records the cases start from: {command: [paths]}, made once into `folder`."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import bench2

    from flexsym.bench.experiment import Move
    from flexsym.bench.plant import Bench
    from flexsym.files.armfile import preset
    from flexsym.files.record import Record, write_record
    from flexsym.studies.identify.experiments import SweepDesign, run_profile, sweep_gains

    folder.mkdir(parents=True, exist_ok=True)
    arm = preset("dma")
    slews = folder / "two_slews.csv"
    if not slews.exists():
        a = bench2.record(arm, Move(theta_f=math.pi, T=2.2))
        b = bench2.record(arm, Move(theta_i=math.pi, theta_f=0.0, T=2.2), seed=1)
        cols = {k: np.concatenate([a.columns[k], b.columns[k]]) for k in a.columns}
        cols["t"] = np.arange(len(cols["t"])) / a.sample_rate_hz
        write_record(slews, Record(dict(a.metadata), cols))
    sweep = folder / "sweep.csv"
    if not sweep.exists():
        design = SweepDesign(2.0, 80.0, 6.0, 0.15, 5.0)
        profile = design.profile(arm)
        run_profile(Bench(arm, 8), profile, sweep_gains(design), 0).write(sweep, profile.description)
    bases = {"diagnose": [slews], "identify": [sweep]}
    shared = os.environ.get("FLEXSYM_EXAMPLE_RECORDS")
    if shared and Path(shared).is_dir():
        bases["diagnose"] += sorted(Path(shared).glob("*.csv"))
    return bases


def fuzz(count: int, seed: int, timeout: float, folder: Path,
         say: Callable[[str], None] = print) -> dict[str, int]:
    """`count` cases, alternating diagnose and identify; the tallies."""
    bases = base_records(folder)
    texts = {cmd: [p.read_text() for p in paths] for cmd, paths in bases.items()}
    rng = np.random.default_rng(seed)
    tally = {"cases": 0, "tracebacks": 0, "hangs": 0, "unflagged": 0, "other_violations": 0, "faults": 0,
             "faults_refused": 0, "faults_found": 0, "exit_0": 0, "exit_1": 0, "exit_2": 0}
    path = folder / "case.csv"
    for i in range(count):
        cmd = ("diagnose", "identify")[i % 2]
        text = texts[cmd][int(rng.integers(0, len(texts[cmd])))]
        case = mutate(text, rng)
        path.write_text(case.text)
        argv = ([cmd, str(path), "--no-experiment", "--effects", EFFECTS, "--json"] if cmd == "diagnose" else
                [cmd, str(path), "--modes", "2", "--preset", "dma", "--json"])
        start = time.perf_counter()
        outcome, rc, stdout, stderr = run_cli(argv, timeout)
        took = time.perf_counter() - start
        tally["cases"] += 1
        tally["faults"] += case.channel is not None
        verdict = None
        if outcome == "traceback":
            tally["tracebacks"] += 1
            verdict = "TRACEBACK " + stderr.strip().splitlines()[-1][:200]
        elif outcome == "hang":
            tally["hangs"] += 1
            verdict = f"HANG past {timeout:g} s"
        else:
            tally[f"exit_{rc}"] = tally.get(f"exit_{rc}", 0) + 1
            problem = judge(case, rc, stdout, stderr)
            if problem and problem.startswith("unflagged"):
                tally["unflagged"] += 1
            elif problem:
                tally["other_violations"] += 1
            elif case.channel is not None:
                tally["faults_refused" if rc == 2 else "faults_found"] += 1
            verdict = problem
        status = f"exit {rc}" if rc is not None else outcome
        say(f"{i + 1:4d} {cmd:8s} {case.kind:13s} {case.what[:60]:60s} -> {status} {took:5.1f} s"
            + (f"  !! {verdict}" if verdict else ""))
    return tally


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--count", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--timeout", type=float, default=120.0, help="s per command (a hang past it is counted)")
    p.add_argument("--work", default="out/fuzz", help="folder for the base records and the case file")
    p.add_argument("--out", help="write the tallies as JSON")
    args = p.parse_args()
    start = time.perf_counter()
    tally = fuzz(args.count, args.seed, args.timeout, Path(args.work))
    tally["elapsed_s"] = round(time.perf_counter() - start, 1)
    print(json.dumps(tally, indent=1))
    if args.out:
        Path(args.out).write_text(json.dumps(tally, indent=1) + "\n")


if __name__ == "__main__":
    main()
