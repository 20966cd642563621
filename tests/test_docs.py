"""docs/arm-format.md and docs/record-format.md against the code that reads the formats.

The lists compared are taken from the code (the arm writer and dataclasses, the effects catalogue, the record
module's column constants and refusal messages) and from the loaders' behaviour (which keys are refused when
absent, what an absent key defaults to), never from a list kept in this file.
"""

from __future__ import annotations

import copy
import dataclasses
import inspect
import math
import re
import tomllib
from pathlib import Path

import pytest

from flexsym.bench.effects import EFFECTS, arm_effects
from flexsym.errors import InputError
from flexsym.files import record as record_module
from flexsym.files.armfile import (
    TERM_UNITS,
    arm_from_dict,
    arm_from_toml,
    arm_to_toml,
    discovered_term,
    load_arm,
    preset,
    preset_toml,
)
from flexsym.files.record import OUTPUT_COLUMNS, REQUIRED_COLUMNS, read_record
from flexsym.model.arm import Joint

DOCS = Path(__file__).resolve().parent.parent / "docs"
ARM_DOC = (DOCS / "arm-format.md").read_text(encoding="utf-8")
RECORD_DOC = (DOCS / "record-format.md").read_text(encoding="utf-8")


def blocks(text: str, lang: str) -> list[str]:
    """The fenced code blocks of one language, in page order."""
    return re.findall(rf"^```{lang}\n(.*?)^```", text, re.S | re.M)


def table(text: str, first_column: str) -> list[dict[str, str]]:
    """The rows of the markdown table whose first header cell is `first_column`, backticks stripped."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(f"| {first_column} |"))
    names = [c.strip() for c in lines[start].strip("|").split("|")]
    rows = []
    for line in lines[start + 2:]:
        if not line.startswith("|"):
            break
        cells = [c.strip().replace("`", "") for c in line.strip().strip("|").split("|")]
        assert len(cells) == len(names), line
        rows.append(dict(zip(names, cells, strict=True)))
    return rows


# ---------------------------------------------------------------------------------------------
# Arm files

ARM_KEYS = {row["key"]: row for row in table(ARM_DOC, "key") if not row["key"].startswith("effects.")}


def toml_paths(data: dict, prefix: str = "") -> set[str]:
    """'table.key' of every value in parsed TOML (sub-tables flattened)."""
    out = set()
    for k, v in data.items():
        out |= toml_paths(v, f"{prefix}{k}.") if isinstance(v, dict) else {prefix + k}
    return out


def full_arm_data() -> dict:
    """Parsed TOML of an arm with every table and optional key written (identified modes, a joint, one effect)."""
    arm = dataclasses.replace(preset("dma-identified"), effects={"input_delay": {"delay": 1e-3}},
                              joint=Joint(100.0, 1.0, 0.5))
    return tomllib.loads(arm_to_toml(arm))


def without(data: dict, path: str) -> dict:
    out = copy.deepcopy(data)
    *tables, key = path.split(".")
    node = out
    for t in tables:
        node = node[t]
    del node[key]
    return out


def value_at(data: dict, path: str):
    for part in path.split("."):
        data = data[part]
    return data


def test_every_key_the_arm_writer_writes_is_documented_and_no_other():
    written = {p for p in toml_paths(full_arm_data()) if not p.startswith("effects.")}
    assert written == set(ARM_KEYS)


def test_every_arm_dataclass_field_is_documented():
    # The dataclasses are what a loaded arm holds: a field the writer forgot would escape the test above.
    arm = dataclasses.replace(preset("dma"), joint=Joint(100.0, 1.0))
    leaves = set()
    for f in dataclasses.fields(arm):
        value = getattr(arm, f.name)
        leaves |= {g.name for g in dataclasses.fields(value)} if dataclasses.is_dataclass(value) else {f.name}
    documented = {key.split(".")[-1] for key in ARM_KEYS} | {"effects"}
    assert leaves <= documented, leaves - documented
    assert "effects.NAME.PARAM" in {row["key"] for row in table(ARM_DOC, "key")}


@pytest.mark.parametrize("key", sorted(ARM_KEYS))
def test_documented_required_flag_and_default_are_the_loaders(key):
    row = ARM_KEYS[key]
    data = full_arm_data()
    if key == "modes.frequencies_hz":
        data = without(data, "modes.dphi0")  # dphi0 is refused without it (tested in test_arm.py)
    if row["required"] == "yes":
        with pytest.raises(InputError, match=re.escape(f"key '{key}' is required but missing")):
            arm_from_dict(without(data, key))
        return
    assert row["required"] == "no", row
    loaded = tomllib.loads(arm_to_toml(arm_from_dict(without(data, key))))
    if row["default"] == "-":
        with pytest.raises(KeyError):
            value_at(loaded, key)
    else:
        assert value_at(loaded, key) == tomllib.loads(f"v = {row['default']}")["v"]


@pytest.mark.parametrize("key", sorted(k for k, row in ARM_KEYS.items() if re.search(r"(?<![\w.])>=? 0\b", row[
    "meaning and allowed values"])))
def test_documented_lower_bounds_are_the_loaders(key):
    bound = re.search(r"(?<![\w.])(>=?) 0\b", ARM_KEYS[key]["meaning and allowed values"]).group(1)
    data = full_arm_data()
    *tables, leaf = key.split(".")

    def load(value):
        d = copy.deepcopy(data)
        value_at(d, ".".join(tables))[leaf] = value
        return arm_from_dict(d, "arm.toml")

    if bound == ">":
        with pytest.raises(InputError, match=re.escape(f"key '{key}' must be > 0")):
            load(0)
    else:
        load(0)
        with pytest.raises(InputError, match=re.escape(f"key '{key}'")):
            load(-1)


def test_quoted_refusal_message_is_the_loaders(tmp_path):
    message, key, value = re.search(r"for example\s+`(arm\.toml: key '([\w.]+)' must be > 0, got (\S+))`",
                                    ARM_DOC).groups()
    leaf = key.split(".")[-1]
    text, n = re.subn(rf"^{leaf} = .*$", f"{leaf} = {value}", preset_toml("dma"), flags=re.M)
    assert n == 1
    (tmp_path / "arm.toml").write_text(text, encoding="utf-8")
    with pytest.raises(InputError) as err:
        load_arm(tmp_path / "arm.toml")
    assert str(err.value) == message.replace("arm.toml", str(tmp_path / "arm.toml"))


EFFECT_ROWS = table(ARM_DOC, "effect")


def test_every_effect_and_parameter_is_documented_once():
    documented = [(row["effect"], row["parameter"]) for row in EFFECT_ROWS]
    catalogue = [(e.name, p.name) for e in EFFECTS.values() for p in e.params]
    assert sorted(documented) == sorted(catalogue)


@pytest.mark.parametrize("row", EFFECT_ROWS, ids=lambda r: f"{r['effect']}.{r['parameter']}")
def test_documented_effect_parameters_are_the_catalogues(row):
    effect = EFFECTS[row["effect"]]
    p = effect.param(row["parameter"])
    assert row["kind"] == effect.kind
    assert row["unit"] == p.unit
    assert float(row["default"]) == pytest.approx(p.default, rel=1e-5, abs=0.0)
    if row["allowed"] == "any":
        assert (p.lo, p.hi) == (-math.inf, math.inf)
    else:
        lo, hi = (float(x) for x in row["allowed"].strip("[]").split(","))
        assert (lo, hi) == (pytest.approx(p.lo, rel=1e-5), pytest.approx(p.hi, rel=1e-5))


def test_arm_example_is_the_dma_preset_and_loads():
    example, effects, joint, _ = blocks(ARM_DOC, "toml")
    assert arm_from_toml(example + "\n" + joint, "docs example").joint == Joint(**tomllib.loads(joint)["joint"])
    assert arm_from_toml(example, "docs example") == preset("dma")
    augmented = arm_from_toml(example + "\n" + effects, "docs example")
    settings = arm_effects(augmented)  # the catalogue's own checks (names, parameters, ranges)
    given = tomllib.loads(effects)["effects"]
    assert [s.name for s in settings] == list(given)
    for s in settings:
        assert {k: s.values[k] for k in given[s.name]} == given[s.name]


def test_the_discovered_terms_example_loads_and_the_term_table_is_the_grammar():
    example, _, _, discovered = blocks(ARM_DOC, "toml")
    (s,) = arm_effects(arm_from_toml(example + "\n" + discovered, "docs example"))
    assert s.name == "discovered" and dict(s.values) == tomllib.loads(discovered)["effects"]["discovered"]
    lines = ARM_DOC.splitlines()
    start = lines.index("| term | coefficient unit | meaning |")
    families = set()
    for line in lines[start + 2:]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line.strip().strip("|"))]
        for name in re.findall(r"`([^`]+)`", cells[0]):
            family, _ = discovered_term(name.replace("\\|", "|").replace("k theta", "8 theta")
                                        .replace("/v)", "/0.1)").replace("d dt", "2 dt"))
            assert cells[1] == TERM_UNITS[family], line
            families.add(family)
    assert families == set(TERM_UNITS)


# ---------------------------------------------------------------------------------------------
# Records

COLUMN_ROWS = {row["column"]: row for row in table(RECORD_DOC, "column")}
META_ROWS = {row["key"]: row for row in table(RECORD_DOC, "key")}
CSV_EXAMPLE = blocks(RECORD_DOC, "csv")[0]


def test_every_column_the_record_module_knows_is_documented_and_no_other():
    assert set(COLUMN_ROWS) == {*REQUIRED_COLUMNS, *OUTPUT_COLUMNS, "kappa_k"}
    assert {c for c, row in COLUMN_ROWS.items() if row["required"] == "yes"} == set(REQUIRED_COLUMNS)


def test_every_metadata_key_the_record_module_names_is_documented():
    # record.py names each metadata key it checks in its refusals ("metadata key 'format'", "metadata 'x'").
    named = set(re.findall(r"metadata (?:key )?'(\w+)'", inspect.getsource(record_module)))
    assert {"format", "sample_rate_hz"} <= named  # the pattern still finds the messages
    assert named <= set(META_ROWS)


def test_record_example_reads(tmp_path):
    path = tmp_path / "example.csv"
    path.write_text(CSV_EXAMPLE, encoding="utf-8")
    rec = read_record(path)
    assert rec.metadata["format"] == record_module.FORMAT
    assert set(rec.metadata) == set(META_ROWS)  # the example shows every documented key
    kappa = [c for c in rec.columns if c.startswith("kappa_")]
    assert kappa and len(rec.kappa_positions_m) == len(kappa)
    assert set(rec.columns) - set(kappa) == set(COLUMN_ROWS) - {"kappa_k"}
    assert rec.n_samples >= 3


@pytest.mark.parametrize("key", sorted(META_ROWS))
def test_documented_required_metadata_is_the_readers(tmp_path, key):
    lines = [line for line in CSV_EXAMPLE.splitlines() if not line.startswith(f"# {key}:")]
    assert len(lines) == len(CSV_EXAMPLE.splitlines()) - 1
    path = tmp_path / "example.csv"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    if META_ROWS[key]["required"] == "no":
        read_record(path)
    else:  # "yes", or "with kappa_k" (the example has kappa_k columns)
        with pytest.raises(InputError, match=key):
            read_record(path)


@pytest.mark.parametrize("column", sorted(COLUMN_ROWS))
def test_documented_required_columns_are_the_readers(tmp_path, column):
    # Dropping one column of the example (all kappa_k for "kappa_k", with their positions) is refused for a
    # required column only; every output column can go because the example has others.
    header, *rows = [line for line in CSV_EXAMPLE.splitlines() if not line.startswith("#")]
    meta = [line for line in CSV_EXAMPLE.splitlines() if line.startswith("#")]
    names = header.split(",")
    keep = [i for i, n in enumerate(names) if not (n == column or (column == "kappa_k" and n.startswith("kappa_")))]
    if column == "kappa_k":
        meta = [line for line in meta if not line.startswith("# kappa_positions_m:")]
    text = "\n".join(meta + [",".join(line.split(",")[i] for i in keep) for line in [header, *rows]]) + "\n"
    path = tmp_path / "example.csv"
    path.write_text(text, encoding="utf-8")
    if COLUMN_ROWS[column]["required"] == "yes":
        with pytest.raises(InputError, match=f"required column '{column}' is missing"):
            read_record(path)
    else:
        assert column not in read_record(path).columns


def test_documented_time_step_tolerance_is_the_readers(tmp_path):
    percent = float(re.search(r"within (\d+(?:\.\d+)?) % of `1 / sample_rate_hz`", RECORD_DOC).group(1))
    rec = read_record_text(tmp_path, CSV_EXAMPLE)
    dt = 1.0 / rec.sample_rate_hz
    for factor, ok in ((0.9, True), (1.1, False)):
        t = rec.t.copy()
        t[1:] += factor * percent / 100 * dt  # only the first step is off
        columns = {**rec.columns, "t": t}
        if ok:
            record_module.Record(rec.metadata, columns)
        else:
            with pytest.raises(InputError, match="row 2: time step"):
                record_module.Record(rec.metadata, columns)


def read_record_text(tmp_path: Path, text: str) -> record_module.Record:
    path = tmp_path / "record.csv"
    path.write_text(text, encoding="utf-8")
    return read_record(path)


# ---------------------------------------------------------------------------------------------
# The manual (Sphinx): the build, its generated tables, the examples on its pages

ROOT = DOCS.parent


@pytest.mark.slow
def test_the_manual_builds_without_warnings(tmp_path):
    # As `make docs` builds it: -W turns every warning (a broken docstring, a missing page, a bad link target)
    # into a failure, and --keep-going lists them all.
    import subprocess
    import sys

    out = tmp_path / "html"
    done = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html", str(DOCS),
                           str(out)], cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-4000:]
    api = (out / "api.html").read_text(encoding="utf-8")
    for name in ("statespace", "simulate", "plan", "read_record", "identify"):
        assert f"fx.{name}" in api, name
    assert (out / "generated" / "flexsym.bench.experiment.html").is_file()
    assert (out / "notebooks" / "01_derivation.html").is_file()
    method = (out / "method.html").read_text(encoding="utf-8")
    assert method.count('class="math') >= 14  # eqs. (1)-(14) are typeset, not left as text


def load_tables():
    import importlib.util

    spec = importlib.util.spec_from_file_location("docs_tables", DOCS / "tables.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_performance_tables_are_read_from_the_benchmarks_json(tmp_path):
    tables = load_tables()
    results = ROOT / "benchmarks" / "results"
    page = tables.performance(results)
    for path in tables.speed_files(results):
        assert f"## `{path.name}`" in page
    # a copy with one number changed changes the page: the numbers are read, not typed
    copy = tmp_path / "results"
    copy.mkdir()
    for path in tables.speed_files(results):
        (copy / path.name).write_text(path.read_text(encoding="utf-8"), encoding="utf-8")
    import json

    data = json.loads((copy / "robustness_speed.json").read_text(encoding="utf-8"))
    data["batched_runs_per_s"] = 123.456
    (copy / "robustness_speed.json").write_text(json.dumps(data), encoding="utf-8")
    changed = tables.performance(copy)
    assert "123 runs/s wall clock" in changed and "123 runs/s wall clock" not in page


def test_a_benchmark_without_a_headline_still_gets_its_table(tmp_path):
    tables = load_tables()
    (tmp_path / "new_speed.json").write_text('{"calls": 10, "wall_s": [0.5, 0.25, 0.75], "machine": {"cores": 2}}',
                                             encoding="utf-8")
    (tmp_path / "new_speed.py").write_text("", encoding="utf-8")  # the benchmark that writes it
    page = tables.performance(tmp_path, benchmarks=tmp_path)
    assert "## `new_speed.json`" in page
    assert "| `wall_s` | median 0.5, 0.25 .. 0.75 (3 values) |" in page
    assert "| `machine.cores` | 2 |" in page


def test_the_public_api_table_names_every_public_function_and_class():
    import inspect

    import flexsym

    page = load_tables().public_api()
    for name in flexsym.__all__:
        obj = getattr(flexsym, name)
        if inspect.isclass(obj) or inspect.isfunction(obj):
            assert f"`fx.{name} <{obj.__module__}.{obj.__qualname__}>`" in page, name


def python_blocks(page: str) -> list[str]:
    return blocks((DOCS / page).read_text(encoding="utf-8"), "python")


@pytest.mark.parametrize("page", ["getting-started.md", "../README.md"])
def test_the_python_examples_of_the_manual_run(page, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # an example that writes a file writes it here
    examples = python_blocks(page)
    assert examples
    for code in examples:
        exec(compile(code, f"docs/{page}", "exec"), {})


# ---------------------------------------------------------------------------------------------
# Docstring examples are tests

# The public API's functions whose docstrings carry an Examples section (numpydoc), each a doctest here.
EXAMPLES = ["Arm", "preset", "load_arm", "modes", "statespace", "plan", "simulate", "generate_c", "read_record",
            "write_record", "identify"]
EXAMPLE_METHODS = [("Plan", "tau_d")]


def example_objects():
    import flexsym as fx

    return [getattr(fx, name) for name in EXAMPLES] + [getattr(getattr(fx, c), m) for c, m in EXAMPLE_METHODS]


@pytest.mark.parametrize("obj", example_objects(), ids=lambda o: o.__qualname__)
def test_the_docstring_examples_run(obj):
    import doctest

    (test,) = [t for t in doctest.DocTestFinder(recurse=False).find(obj, obj.__qualname__) if t.examples] or [None]
    assert test is not None, f"{obj.__qualname__} has no example"
    assert "Examples\n--------" in inspect.getdoc(obj), "numpydoc's Examples section"
    runner = doctest.DocTestRunner(optionflags=doctest.NORMALIZE_WHITESPACE)
    runner.run(test)
    assert runner.summarize(verbose=False).failed == 0


def resolves(dotted: str) -> bool:
    """Whether `flexsym.a.b.c` names a module or an attribute of one."""
    import importlib

    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        try:
            for name in parts[cut:]:
                obj = getattr(obj, name)
        except AttributeError:
            return False
        return True
    return False


def test_every_flexsym_name_the_manual_quotes_exists():
    # A page that names `flexsym.bench.plant.simulate` must not outlive a rename of it.
    names = set()
    for page in DOCS.glob("*.md"):
        names |= {(page.name, n.rstrip(".")) for n in re.findall(r"`(flexsym(?:\.\w+)+)", page.read_text("utf-8"))}
    assert len(names) > 20
    missing = sorted(f"{page}: {name}" for page, name in names if not resolves(name))
    assert not missing, missing
