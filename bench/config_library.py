"""msgspec or pydantic for tomlconf: load time and error messages (docs/benchmarks.md).

    python bench/config_library.py

Each library, in a fresh interpreter, builds one typed schema from the seven defaults files
(a field's type is its default's; tables are nested classes; unknown keys forbidden): its
import, building the schema, validating all seven tables (median of 200), and its messages
for four bad values of companion/defaults.toml.
"""

import json
import statistics
import subprocess
import sys
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FILES = ["companion/defaults.toml", "companion/humaq/defaults.toml", "sitl/defaults.toml",
         "mission/defaults.toml", "mission/replay/defaults.toml", "mission/gym/defaults.toml",
         "sitl/missions/indoor.toml"]  # fmt: skip
BAD = {"head": {"servo": "nine"}, "steering": {"method": 3}, "link": {"urll": "x"},
       "run": {"retake_guided": 1}}  # fmt: skip


def schema(table, make, name="T"):
    fields = {k: schema(v, make, k) if isinstance(v, dict) else type(v) for k, v in table.items()}
    return make(name, fields)


def with_msgspec():
    import msgspec

    def make(name, fields):
        return msgspec.defstruct(name, list(fields.items()), forbid_unknown_fields=True)

    return make, msgspec.convert, msgspec.ValidationError, str


def with_pydantic():
    import pydantic

    strict = pydantic.ConfigDict(extra="forbid", strict=True)

    def make(name, fields):
        return pydantic.create_model(
            name, __config__=strict, **{k: (t, ...) for k, t in fields.items()}
        )

    def explain(exc):
        return "; ".join(f"{e['loc']}: {e['msg']} (input {e['input']!r})" for e in exc.errors())

    return make, lambda data, s: s.model_validate(data), pydantic.ValidationError, explain


def measure(library: str) -> dict:
    tables = [tomllib.loads((ROOT / f).read_text()) for f in FILES]
    t0 = time.perf_counter()
    make, convert, error, explain = {"msgspec": with_msgspec, "pydantic": with_pydantic}[library]()
    t1 = time.perf_counter()
    schemas = [schema(t, make) for t in tables]
    t2 = time.perf_counter()
    runs = []
    for _ in range(200):
        start = time.perf_counter()
        for s, t in zip(schemas, tables, strict=True):
            convert(t, s)
        runs.append(time.perf_counter() - start)
    messages = []
    for key, value in BAD.items():
        try:
            convert({**tables[0], key: {**tables[0][key], **value}}, schemas[0])
        except error as exc:
            messages.append(explain(exc))
    return {"import_ms": (t1 - t0) * 1e3, "schema_ms": (t2 - t1) * 1e3,
            "validate_ms": statistics.median(runs) * 1e3, "errors": messages}  # fmt: skip


if __name__ == "__main__":
    if len(sys.argv) > 1:
        print(json.dumps(measure(sys.argv[1])))
        sys.exit()
    for library in ("msgspec", "pydantic"):
        cmd = [sys.executable, __file__, library]
        r = json.loads(subprocess.run(cmd, capture_output=True, check=True, text=True).stdout)
        print(f"{library}: import {r['import_ms']:.1f} ms, schema {r['schema_ms']:.1f} ms, "
              f"validate seven tables {r['validate_ms']:.3f} ms")  # fmt: skip
        print("".join(f"    {m}\n" for m in r["errors"]), end="")
