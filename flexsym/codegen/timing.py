"""The worst-case timing report of a generated evaluator (issue 21): operations per call, and measured latency.

Operations are counted in the generated C itself. casadi writes the SX function as straight-line code, one
statement per operation (`a012=(a010*a011);`), with no loop and no branch that skips statements (an if_else is
a ternary on values already computed): every call executes every statement, so the count is the worst case as
well as the typical one. The checked entry point adds its fixed loops over the arguments and outputs (one
isfinite each, and the clamp of the payload). `operation_count` refuses code with a loop, which would make the
count depend on the data.

The stack is bounded the same way: gcc's call graph of the two sources (-fcallgraph-info=su, the firmware flags)
gives each function's frame, "static" when it has no variable-length array or alloca; the graph must have no cycle
(no recursion), and the worst stack is its heaviest chain from flexsym_torque_eval (`stack_report`).

The latency is measured, as information, by the folder's `timing.c` (`make timing`): one clock reading around
each of 10^6 calls, median, 99.9th percentile and maximum, against the 250 us tick of the 4 kHz loop. On a shared
machine the maximum is mostly the operating system (preemption, interrupts), not the code.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import tempfile
from collections import Counter
from pathlib import Path

TICK_NS = 250_000.0  #: the 4 kHz control tick, ns
CALLS = 1_000_000

_BODY = re.compile(r"static int casadi_f0\([^)]*\) \{(.*?)\n\}", re.S)
_STATEMENT = re.compile(r"^\s*a\d+=(.*);$")
_KINDS = (  # (name, pattern on the right-hand side), first match wins
    ("select", re.compile(r"\?")),  # (c?a:0): if_else
    ("square", re.compile(r"casadi_sq\(")),
    ("call", re.compile(r"[a-z_]+\(")),  # sqrt, fabs, ... (none expected)
    ("logic", re.compile(r"&&|\|\||^\(!")),
    ("compare", re.compile(r"<=|>=|<|>|==|!=")),
    ("divide", re.compile(r"/")),
    ("multiply", re.compile(r"\*")),
    ("add", re.compile(r"[+]|[^e(]-")),  # binary + or - (not an exponent's sign, not a negation)
    ("negate", re.compile(r"^\(-")),
)


def operation_count(casadi_c: str) -> dict:
    """Operations per call of casadi's function in the generated source `casadi_c`, by kind (module docstring):
    {"total": int, "by_kind": {...}, "constants": int, "loads": int, "stores": int}."""
    found = _BODY.search(casadi_c)
    if found is None:
        raise ValueError("no casadi_f0 in the generated code")
    body = found.group(1)
    if re.search(r"\b(for|while|goto)\b", body):
        raise ValueError("the generated function has a loop: its operation count would depend on the data")
    kinds: Counter[str] = Counter()
    constants = loads = 0
    for line in body.splitlines():
        m = _STATEMENT.match(line)
        if m is None:
            continue
        rhs = m.group(1)
        if re.fullmatch(r"-?[0-9.]+(e[-+]?[0-9]+)?", rhs):
            constants += 1
        elif rhs.startswith("arg["):
            loads += 1
        else:
            kinds[next((name for name, pat in _KINDS if pat.search(rhs)), "other")] += 1
    stores = len(re.findall(r"if \(res\[\d+\]!=0\)", body))
    return {"total": sum(kinds.values()), "by_kind": dict(sorted(kinds.items())), "constants": constants,
            "loads": loads, "stores": stores}


_NODE = re.compile(r'node: \{ title: "([^"]+)" label: "[^"]*?\\n[^"]*?\\n(\d+) bytes \((\w+)\)"')
_EDGE = re.compile(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"')


def stack_report(folder: str | os.PathLike, entry: str = "flexsym_torque_eval") -> dict:
    """Frames and calls of the evaluator's two sources compiled with the firmware flags (module docstring):
    {"worst_stack_bytes": heaviest chain from `entry`, "frames": {function: bytes}, "all_static": bool,
    "recursive": bool}. Raises if a called function has no frame in the graph (outside the two sources)."""
    from flexsym.codegen.expressions import FUNCTION
    from flexsym.codegen.generate import CASADI_NAME
    from flexsym.codegen.loader import CFLAGS, compiler

    folder = Path(folder).resolve()
    frames: dict[str, int] = {}
    static: dict[str, bool] = {}
    calls: dict[str, set[str]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for src in (f"{FUNCTION}.c", f"{CASADI_NAME}.c"):
            cmd = [compiler(), *CFLAGS, "-c", "-fcallgraph-info=su", "-I", str(folder), str(folder / src)]
            done = subprocess.run(cmd, cwd=tmp, capture_output=True, text=True)
            if done.returncode != 0:
                raise RuntimeError(f"{' '.join(cmd)} failed:\n{done.stderr}")
            text = Path(tmp, Path(src).with_suffix(".ci").name).read_text()
            for name, size, kind in _NODE.findall(text):
                frames[name], static[name] = int(size), kind == "static"
            for a, b in _EDGE.findall(text):
                calls.setdefault(a, set()).add(b)

    def worst(fn: str, path: tuple[str, ...]) -> float:
        if fn in path:
            return float("inf")  # recursion: no bound
        if fn not in frames:
            raise RuntimeError(f"{fn}, called by {path[-1]}, is not in the generated sources")
        return frames[fn] + max((worst(g, (*path, fn)) for g in calls.get(fn, ())), default=0)

    bound = worst(entry, ())
    return {"worst_stack_bytes": None if bound == float("inf") else int(bound), "frames": frames,
            "all_static": all(static.values()), "recursive": bound == float("inf")}


def wrapper_operations(n_inputs: int, n_outputs: int, scheduled: bool) -> int:
    """Operations of the checked entry point around casadi's function (flexsym_torque.c), all in fixed loops: an
    isfinite per argument and output, the T > 0 test, the status tests, and for the scheduled one the payload's
    range test and clamp."""
    return n_inputs + n_outputs + 3 + (3 if scheduled else 0)


def measure(folder: str | os.PathLike, calls: int = CALLS) -> dict:
    """Build the folder's timing harness (`make timing`'s flags) and run it: the JSON line of timing.c."""
    from flexsym.codegen.expressions import FUNCTION
    from flexsym.codegen.generate import CASADI_NAME
    from flexsym.codegen.loader import CFLAGS, compiler

    folder = Path(folder)
    exe = folder / "flexsym_timing"
    cmd = [compiler(), *CFLAGS, "-o", str(exe), "timing.c", f"{FUNCTION}.c", f"{CASADI_NAME}.c", "-lm"]
    done = subprocess.run(cmd, cwd=folder, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed in {folder}:\n{done.stderr}")
    run = subprocess.run([str(exe), str(calls)], capture_output=True, text=True, check=True)
    return json.loads(run.stdout)


def timing_report(folder: str | os.PathLike, n_inputs: int, n_outputs: int, scheduled: bool,
                  calls: int = CALLS) -> dict:
    """The `timing` of `flexsym codegen --report --json`: ops (worst case, per call), max_ns, p999_ns, median_ns
    (measured over `calls` calls here, as information), the clock's own cost, and the tick they are against."""
    from flexsym.codegen.generate import CASADI_NAME

    ops = operation_count((Path(folder) / f"{CASADI_NAME}.c").read_text())
    wrapper = wrapper_operations(n_inputs, n_outputs, scheduled)
    m = measure(folder, calls)
    try:
        stack = stack_report(folder)
    except RuntimeError:  # a compiler without gcc's -fcallgraph-info: no stack figure, the rest stands
        stack = {"worst_stack_bytes": None, "recursive": None, "all_static": None}
    return {"ops": ops["total"] + wrapper, "ops_casadi": ops, "ops_entry_point": wrapper,
            "stack_bytes": stack["worst_stack_bytes"], "recursive": stack["recursive"],
            "stack_static": stack["all_static"],
            "median_ns": m["median_ns"], "p999_ns": m["p999_ns"], "max_ns": m["max_ns"], "timer_ns": m["timer_ns"],
            "calls": m["calls"], "tick_ns": TICK_NS, "max_fraction_of_tick": m["max_ns"] / TICK_NS,
            "note": "ops: counted in the generated code (straight-line, fixed bounds: the worst case). Latencies: "
                    "measured on this machine, one clock reading included per call (timer_ns); the maximum on a "
                    "shared machine is mostly the OS"}
