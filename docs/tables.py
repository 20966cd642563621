"""The manual's generated tables: performance from benchmarks/results/*.json, the paper's numbers from flexsym.

`make docs` runs this before Sphinx reads the pages (conf.py calls `write_all`); standalone,
`python docs/tables.py [OUT_DIR]` writes the same files (default docs/_generated/). Nothing here is typed by
hand: a number on those pages is either read from a benchmark's JSON (re-run the benchmark to change it) or
computed by flexsym when the manual is built.
"""

from __future__ import annotations

import json
import math
import re
import statistics
import sys
from collections.abc import Callable, Iterable
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
RESULTS = ROOT / "benchmarks" / "results"
BENCHMARKS = ROOT / "benchmarks"


def fmt(value: float, digits: int = 3) -> str:
    """A number to `digits` significant figures, as a table shows it."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return str(value)
    if value == 0 or not math.isfinite(value):
        return f"{value:g}"
    return f"{value:.{digits}g}" if abs(value) < 10 ** digits else f"{value:.0f}"


def median(value) -> float:
    return statistics.median(value) if isinstance(value, list) else value


def table(header: Iterable[str], rows: Iterable[Iterable[str]]) -> list[str]:
    header = list(header)
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return lines


# A row of a benchmark's table: label, value(data) -> str, goal, baseline(data) -> str.
Row = tuple[str, Callable[[dict], str], str, Callable[[dict], str]]


def _robustness(d: dict) -> list[Row]:
    single = d["single_runs_per_s_with_bench"]
    return [
        (f"robustness map: {d['runs']} closed-loop runs of {fmt(d['run_length_s'])} s on Dask, planning included, "
         f"{d['cores']} cores",
         lambda d: f"{fmt(d['batched_runs_per_s'])} runs/s wall clock (median of {len(d['map_wall_s'])}); "
                   f"{fmt(d['batched_runs_per_s_from_cpu_time'])} from the CPU time",
         ">= 150 runs/s wall clock",
         lambda d: f"one at a time, bench built per run: {fmt(single)} runs/s "
                   f"({fmt(d['batched_runs_per_s'] / single)}x)"),
        ("the batch loop compiled by numba",
         lambda d: f"{fmt(d['compile_s_empty_cache'])} s into an empty cache, {fmt(d['compile_s_from_cache'])} s "
                   "to load it",
         "", lambda d: ""),
    ]


def _diagnose(d: dict) -> list[Row]:
    rows: list[Row] = [(f"diagnosis of {d['records']} slews, {d['samples']} samples, {d['channels']} channels",
                        lambda d: f"{fmt(d['median_diagnose_wall_s'])} s wall clock, "
                                  f"{fmt(d['median_diagnose_cpu_s'])} s CPU (median of {d['runs']})",
                        "< 10 s",
                        lambda d: f"one prediction pass {fmt(d['median_prediction_pass_wall_s'])} s "
                                  f"({fmt(d['ratio_wall'])}x)")]
    if "second_bench" in d:
        rows.append((f"diagnosis of {d['second_bench']['records']} slews of the second bench (a pair to find)",
                     lambda d: f"{fmt(d['second_bench']['median_diagnose_wall_s'])} s wall clock, "
                               f"{fmt(d['second_bench']['median_diagnose_cpu_s'])} s CPU (median of {d['runs']})",
                     "< 10 s", lambda d: f"answer {d['second_bench']['answer']}"))
    return rows


def _import(d: dict) -> list[Row]:
    m, base = d["median_s"], "baseline: numpy + scipy.linalg"
    return [(label, lambda d, k=key: f"{fmt(d['median_s'][k])} s (median of {d['repeat']})", "",
             lambda d, k=key: f"numpy + scipy.linalg {fmt(d['median_s'][base])} s "
                              f"({fmt(d['ratio_to_baseline'][k])}x)")
            for key, label in ((k, f"`{k}`, fresh process") for k in m if k != base)]


def _family(d: dict) -> list[Row]:
    return [("a payload-scheduled plan at one payload (Chebyshev degree "
             f"{d['chebyshev_degree']}) against planning that payload exactly",
             lambda d: f"{fmt(1e6 * d['median_s']['at'])} us (median of {d['runs']})",
             f">= {fmt(d['goal'])}x faster",
             lambda d: f"exact plan {fmt(1e3 * d['median_s']['exact'])} ms ({fmt(d['ratio_exact_over_at'])}x)")]


def _timing(d: dict) -> list[Row]:
    return [(f"C evaluator, {name}: one call, {v['ops']} operations, {v['stack_bytes']} bytes of stack",
             lambda d, n=name: f"{fmt(d[n]['median_ns'])} ns median, {fmt(d[n]['p999_ns'])} ns at 99.9 % "
                               f"({d[n]['calls']} calls)",
             f"within the {fmt(v['tick_ns'] / 1e3)} us tick" if "tick_ns" in v else "", lambda d: "")
            for name, v in d.items() if isinstance(v, dict) and "median_ns" in v]


# The benchmarks whose JSON has a headline row, with the load average it was measured at.
HEADLINES: dict[str, tuple[str, Callable[[dict], list[Row]], Callable[[dict], float | None]]] = {
    "robustness_speed.json": ("robustness_speed.py", _robustness, lambda d: median(d.get("map_load_average"))),
    "diagnose_speed.json": ("diagnose_speed.py", _diagnose, lambda d: d.get("load_average_1min_at_end")),
    "import_speed.json": ("import_speed.py", _import, lambda d: d.get("load_average")),
    "family_speed.json": ("family_speed.py", _family, lambda d: d.get("load_average")),
    "codegen_timing.json": ("codegen_timing.py", _timing, lambda d: d.get("load_average")),
}

#: benchmarks whose JSON is a study's result rather than a measurement of speed (they have pages of their own)
STUDIES = {"compare_planners", "payload_scheduling"}


def scripts(benchmarks: Path = BENCHMARKS) -> list[str]:
    """The benchmarks that measure speed: benchmarks/*.py but the studies."""
    return sorted(p.stem for p in benchmarks.glob("*.py") if p.stem not in STUDIES)


def speed_files(results: Path = RESULTS, benchmarks: Path = BENCHMARKS) -> list[Path]:
    """The speed benchmarks' JSON results: NAME.json for each benchmarks/NAME.py, and any file HEADLINES knows."""
    names = set(scripts(benchmarks))
    return sorted(p for p in results.glob("*.json") if p.stem in names or p.name in HEADLINES)


def flat(data, prefix: str = "") -> list[tuple[str, str]]:
    """(key, value) of every number or string in a JSON object, lists of numbers as their median and range."""
    out = []
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out += flat(value, name + ".")
        elif isinstance(value, list) and value and all(isinstance(v, int | float) for v in value):
            out.append((name, f"median {fmt(statistics.median(value))}, "
                              f"{fmt(min(value))} .. {fmt(max(value))} ({len(value)} values)"))
        elif isinstance(value, int | float | str | bool):
            out.append((name, fmt(value)))
    return out


def performance(results: Path = RESULTS, benchmarks: Path = BENCHMARKS) -> str:
    """The performance page's tables, in MyST markdown."""
    files = speed_files(results, benchmarks)
    lines = [*planner_times(results), "## Headline figures", ""]
    rows = []
    for path in files:
        if path.name in HEADLINES:
            script, make_rows, load = HEADLINES[path.name]
            data = json.loads(path.read_text(encoding="utf-8"))
            la = load(data)
            where = f"`{script}`" + (f", load average {fmt(la, 2)}" if la is not None else "")
            rows += [[label, value(data), goal, base(data), where] for label, value, goal, base in make_rows(data)]
    lines += table(["what", "measured", "goal", "baseline in the same run", "benchmark"], rows) if rows else [
        "No benchmark result is stored yet: run `make bench`."]
    written = {p.stem for p in files}
    quiet = [f"{name}.py" for name in scripts(benchmarks) if name not in written]
    if quiet:
        lines += ["", "These benchmarks print their figures but store no JSON result, so they have no row here: "
                  + ", ".join(f"`{name}`" for name in quiet) + "."]
    for path in files:
        data = json.loads(path.read_text(encoding="utf-8"))
        lines += ["", f"## `{path.name}`", ""]
        lines += table(["key", "value"], ([f"`{k}`", v] for k, v in flat(data)))
    return "\n".join(lines) + "\n"


def planner_times(results: Path = RESULTS) -> list[str]:
    """Each planner's compute time (planning and its references on the control ticks), from the comparison's
    JSON (`benchmarks/compare_planners.py`), in ms; empty when the comparison has not been run."""
    path = results / "compare_planners.json"
    if not path.is_file():
        return []
    data = json.loads(path.read_text(encoding="utf-8"))
    moves = {key: d["closed_loop_shapers"] for key, d in data.items()}
    names = list(dict.fromkeys(n for d in moves.values() for n in d["planners"]))
    rows = [[f"`{n}`", *(fmt(1e3 * d["planners"][n]["compute_s"]) if n in d["planners"] else "-"
                         for d in moves.values())] for n in names]
    header = ["planner", *(f"T = {fmt(d['T'])} s [ms]" for d in moves.values())]
    return ["## Planning time", "",
            f"What each planner of the comparison takes to plan a {fmt(next(iter(moves.values()))['angle_deg'])} deg "
            "move and sample its references on the control ticks (the comparison's `compute_s`, median of its "
            "calls; `benchmarks/compare_planners.py` writes it to `compare_planners.json`):", "",
            *table(header, rows), ""]


def paper() -> str:
    """Sect. 4's numbers against flexsym's, computed now (a fraction of a second)."""
    import flexsym as fx

    m = fx.modes(fx.preset("dma"), 3)
    plan = fx.plan(fx.preset("dma-identified"), theta_f=math.pi, T=2.2, degree=19)
    paper_f, paper_dphi0 = (14.4, 34.2, 69.3), (11.7699, 16.4439, 8.6898)
    rows = [[f"$f_{i + 1}$ [Hz]", fmt(p, 3) + " (measured)", f"{f:.3f}", f"{100 * (f / p - 1):+.2f} %"]
            for i, (p, f) in enumerate(zip(paper_f, m.frequencies_hz, strict=True))]
    rows += [[f"$\\phi_{i + 1}'(0)$", f"{p:.4f}", f"{d:.5f}", f"{d / p - 1:+.1e} relative"]
             for i, (p, d) in enumerate(zip(paper_dphi0, m.dphi0, strict=True))]
    rows.append(["peak torque of the plan (`dma-identified`, $n_e = 3$, 180°, 2.2 s, degree 19)",
                 '"about 1 Nm" actuator', f"{plan.peak_torque:.4f} N m", ""])
    return "\n".join(table(["Sect. 4", "paper", "flexsym", "difference"], rows)) + "\n"


SUMMARY_CHARS = 140  #: the API table's summary of a name: its docstring's first sentence, at most this long


def public_api() -> str:
    """The table of `flexsym.__all__`: each public name, where it is defined, and its docstring's first line."""
    import inspect

    import flexsym

    rows = []
    for name in flexsym.__all__:
        obj = getattr(flexsym, name)
        if not (inspect.isclass(obj) or inspect.isfunction(obj)):
            continue
        role = "class" if inspect.isclass(obj) else "func"
        target = f"{obj.__module__}.{obj.__qualname__}"
        paragraph = " ".join((inspect.getdoc(obj) or "").split("\n\n")[0].split())
        summary = re.split(r"(?<=\.)\s(?=[A-Z])", paragraph, maxsplit=1)[0].rstrip(".")
        if len(summary) > SUMMARY_CHARS:  # the first sentence is the whole paragraph: its start, and the page
            summary = summary[:SUMMARY_CHARS].rsplit(" ", 1)[0] + " ..."
        summary = summary.replace("|", "\\|")
        rows.append([f"{{py:{role}}}`fx.{name} <{target}>`", summary])
    return "\n".join(table(["name", "what it is"], rows)) + "\n"


def write_all(out: Path = DOCS / "_generated") -> list[Path]:
    """Write every generated table into `out` (only files whose text changed, so Sphinx rebuilds no more)."""
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, text in (("performance.md", performance()), ("paper.md", paper()),
                       ("public-api.md", public_api())):
        path = out / name
        if not path.is_file() or path.read_text(encoding="utf-8") != text:
            path.write_text(text, encoding="utf-8")
        written.append(path)
    return written


if __name__ == "__main__":
    for p in write_all(*(Path(a) for a in sys.argv[1:])):
        print(p)
