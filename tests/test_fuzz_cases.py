"""Fuzz (issue 8): mutants of the shipped cases and of ``--set`` strings never crash.

``check`` exits 0 or 2, ``run`` (a few rigid mutants, 20 us of simulated time) 0, 2 or 3, never
with a traceback, and writes nothing on exit 2.  Fixed seeds; a failure prints the mutant."""
from __future__ import annotations

import random
import tomllib
from pathlib import Path

import pytest
from typer.testing import CliRunner

from railcosim.cli import app
from railcosim.io.case import shipped_case

runner = CliRunner()
CASES = sorted(shipped_case("paper").glob("*.toml"))
NUMBERS = ["inf", "-inf", "nan", "+nan", "1e308", "-1e308", "5e-324", "-5e-324", "0", "-0.0",
           "-1", "1", "2", "1e-300", "1e300", "9223372036854775807", "-9223372036854775808",
           "0x10", "1_000", "3.0", "0.5", "1e-5", "100000", "81"]
STRINGS = ["''", "'x'", "'middle'", "'soil'", "'rigid'", "'cosim'", "'two_step'", "'halfcar'",
           "'wheel'", "'X-X'", "'T-X'", "'gauss_seidel'", "'\\u001b[2J'", "'\u00e9\u4e2d'",
           "'a\\nb'", "\"\\t\"", "'1e-5'", "'true'"]
OTHERS = ["true", "false", "[]", "[1, 2]", "[-1, 99]", "[0.1, 'a']", "{}", "{a = 1}",
          "[{name='p', x=24.0}]", "[{name='p', x=1e308}]", "[{name='p'}]", "1979-05-27",
          "[[1]]", "[" * 40 + "]" * 40]
GARBAGE = ["", "=", "==", "[", "]", "'", '"', "{", "1 2", "x y", "\x00", "\x1b[31m", "\ud800",
           "a\nb", "1e5\nsolver.dt=1", "# comment", "\t", "\\", "\u2028"]
VALUES = NUMBERS + STRINGS + OTHERS + GARBAGE


def _keys(table: dict, prefix: str = "") -> list[str]:
    keys = []
    for k, v in table.items():
        keys.append(prefix + k)
        if isinstance(v, dict):
            keys += _keys(v, f"{prefix}{k}.")
    return keys


def _schema_keys() -> list[str]:
    from test_case_validation import FIELDS
    return [p for p, _, _ in FIELDS] + ["vehicle.type", "foundation.type", "solver.method",
                                        "cosim.split", "cosim.coupling", "cosim.scheme",
                                        "foundation.probes", "title", "track.gravity"]


def mutate_text(rng: random.Random, text: str) -> bytes:
    """A mutant of a case file: lines deleted, duplicated or given other values; bytes."""
    lines = text.splitlines(keepends=True)
    for _ in range(rng.randint(1, 3)):
        op = rng.choice(["delete", "duplicate", "value", "value", "value", "section", "bytes",
                         "truncate", "key"])
        i = rng.randrange(len(lines)) if lines else 0
        if not lines:
            lines = ["\n"]
        if op == "delete":
            del lines[i]
        elif op == "duplicate":
            lines.insert(i, lines[i])
        elif op == "value" and "=" in lines[i]:
            lines[i] = lines[i].split("=", 1)[0] + "= " + rng.choice(VALUES) + "\n"
        elif op == "section":
            lines.insert(i, rng.choice(["[vehicle]\n", "[cosim.upper]\n", "[track.rail]\n",
                                        "[x]\n", "[[solver]]\n", "[solver.dt]\n"]))
        elif op == "key" and "=" in lines[i]:
            lines[i] = rng.choice(["mass", "radius", "\"\\u001b\"", "a.b", "dt"]) + " =" \
                + lines[i].split("=", 1)[1]
        elif op == "truncate":
            lines = lines[:i]
    data = "".join(lines).encode("utf-8", "surrogatepass")
    if rng.random() < 0.15:
        k = rng.randrange(len(data) + 1)
        data = data[:k] + bytes(rng.randrange(256) for _ in range(rng.randint(1, 4))) + data[k:]
    return data


def mutate_sets(rng: random.Random, keys: list[str]) -> list[str]:
    """Random ``--set`` strings: known keys, near misses and garbage, with random values."""
    sets = []
    for _ in range(rng.randint(1, 3)):
        key = rng.choice(keys)
        r = rng.random()
        if r < 0.1:
            key = key.upper()
        elif r < 0.2:
            key = key + "." + rng.choice(["x", "0", ""])
        elif r < 0.25:
            key = rng.choice(GARBAGE)
        value = rng.choice(VALUES)
        sets.append(rng.choice([f"{key}={value}", f"{key} = {value}", f"{key}{value}"])
                    if rng.random() < 0.1 else f"{key}={value}")
    return sets


FAST = {"dt": (1e-7, None), "dt_max": (1e-7, None), "macro_step": (1e-6, None),
        "flush_rows": (None, 10_000)}  # the run stays short (2e-5 s: at most 200 steps)


def plausible_sets(rng: random.Random) -> list[str]:
    """One or two numeric fields of a rigid case at an end of their range or log-uniformly
    inside it (most random values are rejected: these reach the run)."""
    from test_case_validation import FIELDS, bounds
    fields = [(p, info) for p, info, _ in FIELDS if not p.startswith(("foundation", "track.n_"))
              and not p.endswith(("snapshot_times", "t_end")) and not p.startswith("vehicle.")]
    sets = []
    for _ in range(rng.randint(1, 2)):
        path, info = rng.choice(fields)
        lo, _, hi, _ = bounds(info)
        fast_lo, fast_hi = FAST.get(path.rsplit(".", 1)[1], (None, None))
        low, high = max(lo, 1e-12 * hi, fast_lo or 0), min(hi, fast_hi or hi)
        value = rng.choice([low, high, low * (high / low) ** rng.random()])
        sets.append(f"{path}={int(value) if info.annotation is int else value!r}")
    return sets


def _args(sets: list[str]) -> list[str]:
    return [a for s in sets for a in ("--set", s)]


def _no_crash(res, mutant, codes) -> None:
    crashed = res.exception is not None and not isinstance(res.exception, SystemExit)
    assert not crashed and res.exit_code in codes and "Traceback" not in res.output, (
        f"exit {res.exit_code} {res.exception!r} for the mutant:\n{mutant!r}\n{res.output}")


def _safe_sets(sets: list[str]) -> list[str]:
    """Click cannot pass NUL or lone surrogates in arguments: such a --set is given readable."""
    return [s.replace("\x00", "0").encode("utf-8", "replace").decode() for s in sets]


@pytest.mark.parametrize("seed", range(4))
def test_check_on_mutated_case_files(tmp_path, seed):
    rng = random.Random(seed)
    for n in range(40):
        base = rng.choice(CASES)
        data = mutate_text(rng, base.read_text(encoding="utf-8"))
        p = tmp_path / f"m{n}.toml"
        p.write_bytes(data)
        _no_crash(runner.invoke(app, ["check", str(p)]), (base.name, data), (0, 2))


@pytest.mark.parametrize("seed", range(4))
def test_check_with_mutated_sets(seed):
    rng = random.Random(100 + seed)
    keys = _schema_keys()
    for _ in range(60):
        base = rng.choice(CASES)
        sets = _safe_sets(mutate_sets(rng, keys + _keys(tomllib.loads(base.read_text()))))
        _no_crash(runner.invoke(app, ["check", str(base)] + _args(sets)), (base.name, sets),
                  (0, 2))


RIGID = [c for c in CASES if "_rigid_" in c.name]
SHORT = ["solver.t_end=2e-5", "motion.reference_time=0", "output.snapshot_times=[]",
         "cosim.macro_step=1e-5"]


@pytest.mark.slow
def test_run_mutants(tmp_path):
    """Rigid cases with a mutated ``--set``: exit 0, 2 or 3; nothing written on exit 2."""
    rng = random.Random(2026)
    keys = [k for k in _schema_keys() if not k.startswith(("foundation", "track.n_sleepers"))]
    codes = {}
    for n in range(40):
        base = rng.choice(RIGID)
        mutant = mutate_sets(rng, keys) if n % 3 == 0 else plausible_sets(rng)
        sets = SHORT + _safe_sets(mutant)
        out = tmp_path / f"run{n}"
        out.mkdir()
        res = runner.invoke(app, ["run", str(base), "-o", str(out / "r.nc"), "--no-plot"]
                            + _args(sets))
        _no_crash(res, (base.name, sets), (0, 2, 3))
        if res.exit_code == 2:
            assert list(out.iterdir()) == [], (base.name, sets, list(out.iterdir()))
        codes[res.exit_code] = codes.get(res.exit_code, 0) + 1
    assert codes.get(0, 0) >= 3 and codes.get(2, 0) >= 3, codes  # the mutants reach both ends


def test_mutants_are_reproducible():
    a = mutate_text(random.Random(1), Path(CASES[0]).read_text())
    assert a == mutate_text(random.Random(1), Path(CASES[0]).read_text())
