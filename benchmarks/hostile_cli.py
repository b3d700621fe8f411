"""Hostile inputs for the ``choiceset`` command, each run out of process.

A seeded generator writes several hundred bad (or odd but valid) inputs into a temporary
folder: malformed specs, demonstration and trajectory files, CSV/Parquet imports, study files,
ratings tables, option values and paths. Every case runs as its own ``python -m choiceset``
process with stdin from ``/dev/null`` (or a given file) and a timeout. The contract of the
command (``src/choiceset/cli/_app.py``) decides each outcome:

* ``ok``: exit 0, no traceback;
* ``input-error``: exit 2, nothing on stdout, exactly one stderr line ``choiceset: error: ...``;
* a failure: ``traceback``, ``hang`` (the timeout), ``multi-line`` (exit 2 with more than one
  line, or anything on stdout), ``wrong-exit`` (exit 1, any other status, a malformed error
  line, or exit 0 where an error was expected).

Usage::

    python benchmarks/hostile_cli.py [--seed 0] [--jobs 2] [--timeout 30] [--only FAMILY]

It prints a table per family and writes ``benchmarks/results/hostile_cli.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import stat
import subprocess
import sys
import tempfile
import time
import zipfile
from collections import Counter, defaultdict
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results" / "hostile_cli.json"
FAILURES = ("traceback", "hang", "multi-line", "wrong-exit")


@dataclass
class Case:
    family: str
    name: str
    argv: list[str]
    expect: str = "error"  # "error", "ok" or "any" (either answer is right)
    stdin: str | None = None  # a file to read stdin from (default /dev/null)
    outcome: str = ""
    detail: str = ""
    seconds: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)


# --------------------------------------------------------------------------- TOML writing


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def _key(k: str) -> str:
    return k if k and all(c.isascii() and (c.isalnum() or c in "_-") for c in k) else json.dumps(k)


def to_toml(doc: dict[str, Any]) -> str:
    """A small TOML writer: top-level scalars, then tables and arrays of tables."""
    lines: list[str] = []
    for k, v in doc.items():
        if not isinstance(v, dict) and not (
            isinstance(v, list) and v and all(isinstance(x, dict) for x in v)
        ):
            lines.append(f"{_key(k)} = {_toml_value(v)}")
    for k, v in doc.items():
        if isinstance(v, dict):
            lines.append(f"\n[{_key(k)}]")
            lines += [f"{_key(a)} = {_toml_value(b)}" for a, b in v.items()]
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for item in v:
                lines.append(f"\n[[{_key(k)}]]")
                lines += [f"{_key(a)} = {_toml_value(b)}" for a, b in item.items()]
    return "\n".join(lines) + "\n"


def base_spec(out: Path) -> dict[str, Any]:
    return {
        "learners": ["ours", "noise"],
        "rationalities": [0.0, 1.0],
        "n_demos": 2,
        "experiment": {
            "name": "hostile",
            "seed": 0,
            "repetitions": 1,
            "output": str(out),
            "kind": "repetition",
            "plugins": [],
        },
        "learner_config": {},
        "tasks": [
            {
                "id": "lavaworld-v0",
                "params": {"horizon": 20},
                "optional": False,
                "repetitions": 1,
                "truths": "all",
            }
        ],
    }


HOSTILE_VALUES: list[tuple[str, Any]] = [
    ("nan", float("nan")),
    ("inf", float("inf")),
    ("-inf", float("-inf")),
    ("1e308", 1e308),
    ("-0.0", -0.0),
    ("huge int", 2**63 - 1),
    ("-huge int", -(2**63)),
    ("negative", -1),
    ("zero", 0),
    ("string", "abc"),
    ("unicode", "\u202e\U0001f600\u0301"),
    ("empty array", []),
    ("table", {"a": 1}),
    ("bool", True),
    ("nested array", [[[[1]]]]),
    ("5e-324", 5e-324),
]


# --------------------------------------------------------------------------- case families


def spec_cases(tmp: Path, rng: random.Random) -> list[Case]:
    d = tmp / "specs"
    d.mkdir()
    cases: list[Case] = []
    n = 0

    def write(content: str | bytes, suffix: str = ".toml") -> str:
        nonlocal n
        n += 1
        p = d / f"s{n:04d}{suffix}"
        if isinstance(content, bytes):
            p.write_bytes(content)
        else:
            p.write_text(content, encoding="utf-8")
        return str(p)

    good = base_spec(tmp / "out")
    cases.append(
        Case("spec values", "the base spec (valid)", ["spec", "show", write(to_toml(good))], "ok")
    )

    # every key at every level, with a seeded sample of the hostile values
    paths: list[tuple[str, ...]] = []
    for k, v in good.items():
        if isinstance(v, dict):
            paths += [(k, a) for a in v]
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            paths += [(k, "0", a) for a in v[0]]
            paths.append((k, "0", "params", "horizon"))
        else:
            paths.append((k,))
    for path in paths:
        for label, value in rng.sample(HOSTILE_VALUES, 5):
            doc = json.loads(json.dumps(good))
            node: Any = doc
            for part in path[:-1]:
                node = node[int(part)] if part.isdigit() else node[part]
            node[path[-1]] = value
            name = ".".join(path) + " = " + label
            # a few hostile values are valid for some keys (e.g. seed = 0); either answer is right
            cases.append(Case("spec values", name, ["spec", "show", write(to_toml(doc))], "any"))

    # unknown keys at every level
    for where in ("top", "experiment", "learner_config", "tasks", "params"):
        doc = json.loads(json.dumps(good))
        target = {
            "top": doc,
            "experiment": doc["experiment"],
            "learner_config": doc["learner_config"],
            "tasks": doc["tasks"][0],
            "params": doc["tasks"][0]["params"],
        }[where]
        target["zzz_unknown\u00e9"] = 1
        cases.append(
            Case(
                "spec unknown keys",
                f"unknown key in {where}",
                ["spec", "show", write(to_toml(doc))],
            )
        )

    # structural damage
    text = to_toml(good)
    structural: list[tuple[str, str | bytes]] = [
        ("tasks as a table", text.replace("[[tasks]]", "[tasks]")),
        ("experiment as array of tables", text.replace("[experiment]", "[[experiment]]")),
        ("tasks empty array", to_toml({**good, "tasks": []}) + "tasks = []\n"),
        ("no tasks", to_toml({k: v for k, v in good.items() if k != "tasks"})),
        ("no experiment", to_toml({k: v for k, v in good.items() if k != "experiment"})),
        ("empty file", ""),
        ("only comments", "# nothing\n" * 50),
        ("deeply nested inline tables", "x = " + "{a = " * 400 + "1" + "}" * 400 + "\n" + text),
        ("deeply nested arrays", "x = " + "[" * 2000 + "]" * 2000 + "\n" + text),
        ("10k tasks", text + ('\n[[tasks]]\nid = "lavaworld-v0"\n') * 10_000),
        ("duplicate key", text.replace("n_demos = 2", "n_demos = 2\nn_demos = 3")),
        ("NUL byte in value", text.replace('"hostile"', '"hos\\u0000tile"')),
        ("raw NUL byte", text.encode() + b"\x00"),
        ("binary garbage", bytes(rng.randrange(256) for _ in range(2048))),
        ("utf-8 BOM", "\ufeff" + text),
        ("utf-32", text.encode("utf-32")),
        ("lone surrogate bytes", text.encode() + b"\xed\xa0\x80"),
        ("CR only newlines", text.replace("\n", "\r")),
        ("1 MB string", text + 'zz = "' + "x" * 1_000_000 + '"\n'),
        ("huge exponent", text.replace("n_demos = 2", "n_demos = 1e99999")),
        ("int beyond 64 bits", text.replace("n_demos = 2", "n_demos = 99999999999999999999999")),
        ("hex int", text.replace("n_demos = 2", "n_demos = 0x7fffffffffffffff")),
        ("date value", text.replace("n_demos = 2", "n_demos = 1979-05-27T07:32:00Z")),
        ("task id with path", text.replace('"lavaworld-v0"', '"../../etc/passwd"')),
        ("task id empty", text.replace('"lavaworld-v0"', '""')),
        ("task id 10k chars", text.replace('"lavaworld-v0"', '"' + "a" * 10_000 + '"')),
        ("learner unknown", text.replace('["ours", "noise"]', '["ours", "nope"]')),
        ("learners duplicated", text.replace('["ours", "noise"]', '["ours", "ours"]')),
        ("learners 10k", text.replace('["ours", "noise"]', json.dumps(["ours"] * 10_000))),
        ("rationalities 1e6 long", text.replace("[0.0, 1.0]", json.dumps([1.0] * 1_000_000))),
        ("rationalities mixed types", text.replace("[0.0, 1.0]", '[0.0, "1"]')),
        ("plugins a FIFO", text.replace("plugins = []", f'plugins = ["{tmp / "fifo.py"}"]')),
        ("plugins /dev/zero", text.replace("plugins = []", 'plugins = ["/dev/zero"]')),
        ("plugins a directory", text.replace("plugins = []", f'plugins = ["{tmp}"]')),
        ("plugins binary file", text.replace("plugins = []", f'plugins = ["{tmp / "bin.py"}"]')),
        ("plugins no such module", text.replace("plugins = []", 'plugins = ["no_such_mod_zz"]')),
        ("kind unknown", text.replace('"repetition"', '"nope"')),
        ("output nul", text.replace(str(tmp / "out"), "a\\u0000b")),
        ("output empty", text.replace(str(tmp / "out"), "")),
        ("params unknown", text.replace("horizon = 20", "zzz = 20")),
        ("params horizon 1e8", text.replace("horizon = 20", "horizon = 100000000")),
        ("studies table wrong", text + "\n[studies]\nid = 3\n"),
        ("generators wrong", text + "\n[[generators]]\nname = 5\nzzz = []\n"),
    ]
    valid = {"no experiment", "NUL byte in value", "utf-8 BOM"}  # defaults / plain strings
    for label, content in structural:
        expect = "any" if label in valid else "error"
        cases.append(Case("spec structure", label, ["spec", "show", write(content)], expect))
    # the same damage through `run`, which must fail before running anything
    for label, content in rng.sample(structural, 12):
        cases.append(
            Case(
                "spec via run",
                label,
                ["run", write(content), "--no-progress", "--no-report", "-j", "1"],
            )
        )
    cases.append(
        Case("spec via run", "stdin /dev/zero", ["run", "-", "--no-progress"], stdin="/dev/zero")
    )
    cases.append(
        Case(
            "spec via run", "stdin binary", ["run", "-", "--no-progress"], stdin=str(tmp / "bin.py")
        )
    )
    return cases


def _npz(path: Path, arrays: dict[str, Any]) -> str:
    import numpy as np

    np.savez(path, **arrays)
    return str(path)


def demo_cases(tmp: Path, rng: random.Random) -> list[Case]:
    import numpy as np

    d = tmp / "demos"
    d.mkdir()
    good = _good_demo(d)
    cases: list[Case] = [
        Case(
            "demo files",
            "a valid demonstration file",
            ["learn", good, "-l", "noise", "-o", str(tmp / "lo0")],
            "ok",
        )
    ]
    with np.load(good, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    out = str(tmp / "learn-out")

    def learn(p: str, *extra: str) -> list[str]:
        return ["learn", p, "-l", "noise", "-o", out, *extra]

    n = 0

    def mk(label: str, mutate: Callable[[dict[str, Any]], None]) -> None:
        nonlocal n
        n += 1
        a = {k: v.copy() for k, v in arrays.items()}
        mutate(a)
        p = _npz(d / f"m{n:03d}.npz", a)
        cases.append(Case("demo arrays", label, learn(p)))

    for key in arrays:
        mk(f"{key} missing", lambda a, k=key: a.pop(k))
        mk(f"{key} as strings", lambda a, k=key: a.__setitem__(k, np.array(["x"] * 3)))
        mk(f"{key} as complex", lambda a, k=key: a.__setitem__(k, np.ones(3, dtype=complex)))
        mk(f"{key} scalar", lambda a, k=key: a.__setitem__(k, np.array(1.0)))
        if arrays[key].dtype.kind == "f":
            mk(f"{key} NaN", lambda a, k=key: a[k].__setitem__(..., np.nan))
            mk(f"{key} 1e308", lambda a, k=key: a[k].__setitem__(..., 1e308))
            mk(f"{key} float16", lambda a, k=key: a.__setitem__(k, a[k].astype(np.float16)))
            cases[-1].expect = "any"  # a narrower float is still a float
        if arrays[key].ndim >= 1:
            mk(f"{key} empty", lambda a, k=key: a.__setitem__(k, a[k][:0]))
            mk(f"{key} extra axis", lambda a, k=key: a.__setitem__(k, a[k][..., None]))
        mk(
            f"{key} object array",
            lambda a, k=key: a.__setitem__(k, np.array([1, "a"], dtype=object)),
        )
    mk("extra array", lambda a: a.__setitem__("zzz", np.zeros(3)))

    raw = Path(good).read_bytes()
    files: list[tuple[str, bytes | None]] = [
        ("empty file", b""),
        ("truncated zip (half)", raw[: len(raw) // 2]),
        ("truncated zip (10 bytes)", raw[:10]),
        ("zip header only", b"PK\x03\x04" + b"\x00" * 26),
        ("random bytes", bytes(rng.randrange(256) for _ in range(4096))),
        ("a .npy file", None),
        ("a text file", b"hello\n"),
    ]
    for label, content in files:
        p = d / f"f-{len(cases)}.npz"
        if content is None:
            np.save(p.with_suffix(".npy"), np.zeros(3))
            p.with_suffix(".npy").rename(p)
        else:
            p.write_bytes(content)
        cases.append(Case("demo files", label, learn(str(p))))
    # a bit flip in the middle of the zip
    flipped = bytearray(raw)
    for i in rng.sample(range(len(flipped)), 5):
        flipped[i] ^= 0xFF
    (d / "flip.npz").write_bytes(bytes(flipped))
    cases.append(Case("demo files", "five flipped bytes", learn(str(d / "flip.npz")), "any"))
    # a zip whose member claims a huge array (header says 8 TB)
    big = d / "claims-8tb.npz"
    with zipfile.ZipFile(big, "w") as zf:
        hdr = "{'descr': '<f8', 'fortran_order': False, 'shape': (1000000, 1000000), }"
        hdr += " " * (118 - len(hdr)) + "\n"
        zf.writestr(
            "contexts.npy", b"\x93NUMPY\x01\x00" + len(hdr).to_bytes(2, "little") + hdr.encode()
        )
        for k, v in arrays.items():
            if k != "contexts":
                with zf.open(k + ".npy", "w") as f:
                    np.lib.format.write_array(f, v)
    cases.append(Case("demo files", "npz header claims 8 TB", learn(str(big))))
    # a decompression bomb: 400 MB of zeros, deflated
    bomb = d / "bomb.npz"
    with zipfile.ZipFile(bomb, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for k, v in arrays.items():
            with zf.open(k + ".npy", "w") as f:
                if k == "contexts":
                    np.lib.format.write_array(f, np.zeros((50_000_000, 1)))
                else:
                    np.lib.format.write_array(f, v)
    cases.append(Case("demo files", "decompression bomb (400 MB)", learn(str(bomb))))
    # paths that are not files
    cases += [
        Case("demo paths", "a directory of nothing", learn(str(_mkdir(tmp / "emptydir")))),
        Case("demo paths", "symlink to /dev/zero", learn(_symlink(d / "zero.npz", "/dev/zero"))),
        Case("demo paths", "a FIFO", learn(str(tmp / "fifo.npz"))),
        Case("demo paths", "/dev/null", learn("/dev/null")),
        Case(
            "demo paths", "dangling symlink", learn(_symlink(d / "dangling.npz", str(d / "nope")))
        ),
        Case("demo paths", "missing file", learn(str(d / "nope.npz"))),
        Case("demo paths", "unreadable file", learn(_unreadable(d / "noperm.npz", raw))),
        Case("demo paths", "symlink loop", learn(_loop(d))),
        Case("demo paths", "nul in path", learn("a\x00b.npz")),
        Case("demo paths", "name with newline", learn(_odd(d, "new\nline.npz", b"x"))),
        Case(
            "demo paths",
            "name starting with dash",
            ["learn", "--", _odd(d, "-x.npz", b"x"), "-o", out],
        ),
        Case("demo paths", "wrong suffix", learn(_odd(d, "demo.txt", raw))),
        Case("demo paths", "no arguments", ["learn"]),
    ]
    return cases


def _mkdir(p: Path) -> Path:
    p.mkdir(exist_ok=True)
    return p


def _symlink(p: Path, target: str) -> str:
    p.symlink_to(target)
    return str(p)


def _unreadable(p: Path, data: bytes) -> str:
    p.write_bytes(data)
    p.chmod(0)
    return str(p)


def _loop(d: Path) -> str:
    (d / "loop1.npz").symlink_to(d / "loop2.npz")
    (d / "loop2.npz").symlink_to(d / "loop1.npz")
    return str(d / "loop1.npz")


def _odd(d: Path, name: str, data: bytes) -> str:
    p = d / name
    p.write_bytes(data)
    return str(p)


def _good_demo(d: Path) -> str:
    import numpy as np

    import choiceset as cs
    from choiceset.tasks import Demonstration, make

    task = make("lavaworld-v0")
    rng = np.random.default_rng(0)
    demos = []
    for ctx in task.sample_contexts(2, rng):
        u = task.human.demonstrate(ctx, 1.0, rng)
        demos.append(Demonstration(ctx, u, task.model.rollout(u[None], ctx)[0]))
    return str(cs.save_demonstrations(d / "good.npz", demos, task_id=task.id))


def option_cases(tmp: Path, rng: random.Random) -> list[Case]:
    spec = tmp / "opt.toml"
    spec.write_text(to_toml(base_spec(tmp / "optout")))
    bad_ints = [
        "-1",
        "0",
        "1e20",
        str(10**30),
        "nan",
        "inf",
        "abc",
        "",
        "0x10",
        "1.5",
        "--",
        "\x00",
    ]
    bad_floats = ["nan", "inf", "-inf", "1e999", "-1", "abc", "", "1e-400", "0x1p3"]
    cases: list[Case] = []

    def add(name: str, argv: list[str], expect: str = "error") -> None:
        cases.append(Case("options", name, argv, expect))

    for v in rng.sample(bad_ints, 6):
        add(f"run --jobs {v!r}", ["run", str(spec), "--jobs", v, "--no-progress"])
    for v in rng.sample(bad_ints, 6):
        add(f"theory --worlds {v!r}", ["theory", "--worlds", v])
        add(
            f"theory --seed {v!r}",
            ["theory", "--worlds", "1", "--seed", v],
            "any" if v == "0" else "error",
        )
    for opt in ("--n", "--first", "--seed", "--jobs", "--demos"):
        for v in rng.sample(bad_ints, 3):
            ok = v == "0" and opt in ("--first", "--seed")
            add(
                f"worlds {opt} {v!r}",
                ["worlds", "--out", str(tmp / "w"), opt, v, "--n", "1"]
                if opt != "--n"
                else ["worlds", "--out", str(tmp / "w"), opt, v],
                "any" if ok else "error",
            )
    for v in rng.sample([f for f in bad_floats if f != "1e-400"], 5):
        add(f"worlds --beta {v!r}", ["worlds", "--out", str(tmp / "w"), "--n", "1", "--beta", v])
    for v in ("nope", "", "ours,", ","):
        add(
            f"worlds --learner {v!r}",
            ["worlds", "--out", str(tmp / "w"), "--n", "1", "--learner", v],
        )
    for v in ("nope", ""):
        add(
            f"worlds --person {v!r}", ["worlds", "--out", str(tmp / "w"), "--n", "1", "--person", v]
        )
    demo = str(tmp / "demos" / "good.npz")
    for v in rng.sample(bad_floats, 6):
        expect = "any" if v == "1e-400" else "error"  # it reads as 0.0, a valid beta
        add(
            f"learn -b {v!r}",
            ["learn", demo, "-l", "noise", "-b", v, "-o", str(tmp / "l1")],
            expect,
        )
    for v in rng.sample(bad_ints, 5):
        add(
            f"learn --seed {v!r}",
            ["learn", demo, "-l", "noise", "--seed", v, "-o", str(tmp / "l2")],
            "any" if v in ("0", str(10**30)) else "error",
        )
        add(
            f"learn --num-samples {v!r}",
            ["learn", demo, "--continuous", "--num-samples", v, "-o", str(tmp / "l3")],
        )
    for v in ("nope", "", ",", "noise,noise", "ideal", "a" * 5000):
        add(f"learn -l {v[:20]!r}", ["learn", demo, "-l", v, "-o", str(tmp / "l4")])
    for v in ("nope", "", "slice"):
        add(f"learn --sampler {v!r}", ["learn", demo, "--sampler", v, "-o", str(tmp / "l5")])
    for v in (
        "no_mod_zz:f",
        ":",
        "os:getcwd",
        "os:system",
        str(tmp / "nope.toml"),
        str(tmp / "specs"),
    ):
        add(f"learn --task {v[-20:]!r}", ["learn", demo, "--task", v, "-o", str(tmp / "l6")])
    add("learn -o a file", ["learn", demo, "-l", "noise", "-o", str(spec)])
    add("learn -o nul", ["learn", demo, "-l", "noise", "-o", "a\x00b"])
    add("reproduce --jobs -1", ["reproduce", "--jobs", "-1"])
    add("reproduce unknown task", ["reproduce", "zz-v0", "--out", str(tmp / "rep")])
    add("reproduce --engine x", ["reproduce", "--engine", "x", "--out", str(tmp / "rep")])
    add("run --engine ''", ["run", str(spec), "--engine", ""])
    add("run --address without ray", ["run", str(spec), "--address", "x:1"])
    add("run -o nul", ["run", str(spec), "-o", "a\x00b"])
    add("run unknown option", ["run", str(spec), "--zzz"])
    add("run --print-config (valid)", ["run", str(spec), "--print-config"], "ok")
    add("spec show no arg", ["spec", "show"])
    add("spec show two args", ["spec", "show", "a", "b"])
    add("spec unknown sub", ["spec", "zzz"])
    add("tasks --plugin missing", ["tasks", "--plugin", "no_such_mod_zz"])
    add("tasks --plugin dir", ["tasks", "--plugin", str(tmp)])
    add("tasks --plugin binary", ["tasks", "--plugin", str(tmp / "bin.py")])
    add("tasks --plugin FIFO", ["tasks", "--plugin", str(tmp / "fifo.py")])
    add("tasks --plugin /dev/zero", ["tasks", "--plugin", "/dev/zero"])
    add("tasks --plugin exits", ["tasks", "--plugin", str(tmp / "exit.py")])
    add("tasks --plugin prints", ["tasks", "--plugin", str(tmp / "prints.py")], "any")
    add("learners --plugin recursion", ["learners", "--plugin", str(tmp / "recurse.py")])
    add("learners --plugin nul", ["learners", "--plugin", "a\x00b"])
    add("check-task missing", ["check-task", str(tmp / "nope.toml")])
    add("check-task binary", ["check-task", str(tmp / "bin.py")])
    add("check-task module:attr bad", ["check-task", "os:path"])
    add("check-task empty", ["check-task", ""])
    add("check-task a spec", ["check-task", str(spec)])
    add("check-task toml garbage", ["check-task", str(tmp / "specs" / "s0001.toml")], "any")
    add("teleop unknown task", ["teleop", "zz-v0", "-o", str(tmp / "t.npz"), "--headless"])
    add("teleop -n -1", ["teleop", "lavaworld-v0", "-o", str(tmp / "t.npz"), "-n", "-1"])
    add("teleop --input zz", ["teleop", "lavaworld-v0", "-o", str(tmp / "t.npz"), "--input", "zz"])
    add(
        "teleop --participant nan",
        ["teleop", "lavaworld-v0", "-o", str(tmp / "t.npz"), "--participant", "nan"],
    )
    add(
        "teleop --seed 1e99", ["teleop", "lavaworld-v0", "-o", str(tmp / "t.npz"), "--seed", "1e99"]
    )
    add("teleop no -o", ["teleop", "lavaworld-v0"])
    add("report missing", ["report", str(tmp / "nope")])
    add("report a file", ["report", str(spec)])
    add("report /dev/null", ["report", "/dev/null"])
    add("report empty dir", ["report", str(tmp / "emptydir")])
    add("unknown command", ["zzz"])
    add("--version extra", ["--version", "zzz"], "any")
    add("double dash only", ["--"], "any")
    add("unicode command", ["\u202erun"])
    add("huge argv", ["run", "x" * 100_000])
    return cases


def import_cases(tmp: Path, rng: random.Random) -> list[Case]:
    d = tmp / "tables"
    d.mkdir()
    out = str(tmp / "imp")
    good = "time,a,b\n" + "".join(f"{i * 0.1:.1f},{i},{i * 2}\n" for i in range(20))
    csvs: list[tuple[str, str | bytes]] = [
        ("valid csv", good),
        ("empty", ""),
        ("header only", "time,a,b\n"),
        ("no time column", "x,a\n1,2\n"),
        ("time not increasing", "time,a\n0,1\n0,2\n"),
        ("time decreasing", "time,a\n2,1\n1,2\n0,3\n"),
        ("NaN values", "time,a\n0,nan\n1,nan\n2,1\n"),
        ("inf values", "time,a\n0,inf\n1,-inf\n2,1\n"),
        ("NaN time", "time,a\nnan,1\n1,2\n"),
        ("1e308 values", "time,a\n0,1e308\n1,-1e308\n2,1e308\n"),
        ("strings in data", "time,a\n0,x\n1,y\n"),
        ("ragged rows", "time,a,b\n0,1\n1,2,3,4\n"),
        ("duplicate columns", "time,a,a\n0,1,2\n1,2,3\n"),
        ("binary", bytes(rng.randrange(256) for _ in range(4096))),
        ("NUL bytes", "time,a\n0,1\x00\n1,2\n"),
        ("utf-16", good.encode("utf-16")),
        ("one row", "time,a\n0,1\n"),
        ("huge time", "time,a\n0,1\n1e300,2\n"),
        (
            "1e6 columns",
            "time,"
            + ",".join(f"c{i}" for i in range(200_000))
            + "\n0,"
            + ",".join("1" * 1 for _ in range(200_000))
            + "\n",
        ),
        ("quoted newline header", '"ti\nme",a\n0,1\n1,2\n'),
        ("semicolon separated", "time;a\n0;1\n1;2\n"),
    ]
    cases: list[Case] = []
    for i, (label, content) in enumerate(csvs):
        p = d / f"t{i:02d}.csv"
        if isinstance(content, bytes):
            p.write_bytes(content)
        else:
            p.write_text(content)
        expect = (
            "ok"
            if label == "valid csv"
            else "any"
            if label in ("one row", "semicolon separated", "huge time", "1e308 values")
            else "error"
        )
        cases.append(
            Case("import csv", label, ["import", "csv", str(p), "-o", out + str(i)], expect)
        )
    v = str(d / "t00.csv")
    opts = [
        ("--time missing column", ["--time", "zz"]),
        ("--time-unit bad", ["--time-unit", "fortnight"]),
        ("--states unknown", ["--states", "zz"]),
        ("--states empty", ["--states", ""]),
        ("--states duplicate", ["--states", "a,a"]),
        ("--velocities unknown", ["--velocities", "zz"]),
        ("--demo unknown", ["--demo", "zz"]),
        ("--rationality nan", ["--rationality", "nan"]),
        ("--rationality -1", ["--rationality", "-1"]),
        ("--rationality inf", ["--rationality", "inf"]),
        ("--rate 0 (robomimic)", ["--rate", "0"]),
        ("--split-on unknown", ["--split-on", "zz"]),
        ("--units empty", ["--units", ""]),
        ("--frame nul", ["--frame", "a\x00b"]),
        ("--channels unknown", ["--channels", "zz"]),
    ]
    for label, extra in opts:
        expect = "any" if label.startswith("--rate") or label.startswith("--units") else "error"
        cases.append(
            Case(
                "import options",
                label,
                ["import", "csv", v, "-o", str(tmp / f"io{len(cases)}"), *extra],
                expect,
            )
        )
    parquets: list[tuple[str, bytes]] = [
        ("parquet garbage", b"PAR1" + bytes(rng.randrange(256) for _ in range(512)) + b"PAR1"),
        ("parquet empty", b""),
        ("parquet magic only", b"PAR1PAR1"),
        ("parquet is a csv", good.encode()),
    ]
    for label, content in parquets:
        p = d / f"p{len(cases)}.parquet"
        p.write_bytes(content)
        cases.append(
            Case(
                "import parquet",
                label,
                ["import", "parquet", str(p), "-o", str(tmp / f"ip{len(cases)}")],
            )
        )
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq

        tables = {
            "parquet string time": pa.table({"time": ["a", "b"], "a": [1.0, 2.0]}),
            "parquet list column": pa.table({"time": [0.0, 1.0], "a": [[1.0], [2.0]]}),
            "parquet nulls": pa.table({"time": [0.0, None], "a": [1.0, None]}),
            "parquet no rows": pa.table(
                {"time": pa.array([], pa.float64()), "a": pa.array([], pa.float64())}
            ),
            "parquet struct column": pa.table({"time": [0.0, 1.0], "a": [{"x": 1}, {"x": 2}]}),
        }
        for label, table in tables.items():
            p = d / f"q{len(cases)}.parquet"
            pq.write_table(table, p)
            cases.append(
                Case(
                    "import parquet",
                    label,
                    ["import", "parquet", str(p), "-o", str(tmp / f"iq{len(cases)}")],
                )
            )
    except ImportError:
        pass
    for fmt, label in (
        ("rosbag", "rosbag a csv"),
        ("robomimic", "robomimic a csv"),
        ("lerobot", "lerobot a csv"),
        ("zzz", "unknown format"),
        ("table", "table a directory"),
    ):
        arg = str(tmp / "emptydir") if fmt == "table" else v
        cases.append(
            Case("import formats", label, ["import", fmt, arg, "-o", str(tmp / f"if{len(cases)}")])
        )
    cases.append(
        Case(
            "import formats",
            "csv a FIFO",
            ["import", "csv", str(tmp / "fifo.csv"), "-o", str(tmp / "ififo")],
        )
    )
    cases.append(
        Case(
            "import formats",
            "csv /dev/zero",
            ["import", "csv", "/dev/zero", "-o", str(tmp / "izero")],
        )
    )
    cases.append(
        Case(
            "import formats",
            "csv symlink to /dev/zero",
            ["import", "csv", _symlink(d / "z.csv", "/dev/zero"), "-o", str(tmp / "iz2")],
        )
    )
    cases.append(Case("import formats", "no -o", ["import", "csv", v]))
    cases.append(Case("import formats", "-o is a file", ["import", "csv", v, "-o", v]))
    return cases


def trajectory_cases(tmp: Path, rng: random.Random) -> list[Case]:
    """Trajectory files (what ``import`` writes) fed to ``learn --task``, damaged."""
    import numpy as np

    task = str(REPO / "docs" / "examples" / "recordings" / "panda_cup.toml")
    d = tmp / "traj"
    d.mkdir()
    cases: list[Case] = []
    # make one valid trajectory file by importing a CSV in process
    try:
        sys.path.insert(0, str(REPO / "docs" / "examples" / "recordings"))
        from record_panda import write_csv  # type: ignore[import-not-found]

        src = _mkdir(d / "csv")
        write_csv(src, n=2, rate=100.0, seed=0)
        lib = d / "lib"
        r = subprocess.run(
            [
                sys.executable,
                "-m",
                "choiceset",
                "import",
                "csv",
                *map(str, sorted(src.glob("*.csv"))),
                "--channels",
                "gripper",
                "-o",
                str(lib),
            ],
            env=_env(),
            capture_output=True,
            timeout=120,
            stdin=subprocess.DEVNULL,
        )
        files = sorted(lib.glob("*.npz"))
        if r.returncode != 0 or not files:
            return cases
    except Exception:
        return cases
    good = files[0]
    cases.append(
        Case(
            "trajectory files",
            "valid",
            ["learn", "--task", task, str(good), "-l", "noise", "-o", str(tmp / "tl0")],
            "ok",
        )
    )
    with np.load(good, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    for key in arrays:
        for label, f in (
            ("missing", lambda a, k: a.pop(k)),
            (
                "NaN",
                lambda a, k: (
                    a.__setitem__(k, np.full(a[k].shape, np.nan))
                    if a[k].dtype.kind == "f"
                    else a.__setitem__(k, np.array([np.nan]))
                ),
            ),
            ("wrong dtype", lambda a, k: a.__setitem__(k, np.array(["zz"]))),
            ("empty", lambda a, k: a.__setitem__(k, np.zeros((0,)))),
        ):
            a = {k: v.copy() for k, v in arrays.items()}
            f(a, key)
            p = _npz(d / f"t{len(cases):03d}.npz", a)
            cases.append(
                Case(
                    "trajectory arrays",
                    f"{key} {label}",
                    ["learn", "--task", task, p, "-l", "noise", "-o", str(tmp / f"tl{len(cases)}")],
                )
            )
    raw = good.read_bytes()
    (d / "trunc.npz").write_bytes(raw[: len(raw) // 3])
    cases.append(
        Case(
            "trajectory files",
            "truncated",
            ["learn", "--task", task, str(d / "trunc.npz"), "-o", str(tmp / "tlt")],
        )
    )
    return cases


def study_cases(tmp: Path, rng: random.Random) -> list[Case]:
    d = tmp / "studies"
    d.mkdir()
    r = subprocess.run(
        [sys.executable, "-m", "choiceset", "study", "new", str(d / "good.toml")],
        env=_env(),
        capture_output=True,
        timeout=60,
        stdin=subprocess.DEVNULL,
    )
    cases: list[Case] = []
    if r.returncode != 0:
        return cases
    good = (d / "good.toml").read_text()
    cases.append(
        Case(
            "study check",
            "fresh study (validate only)",
            ["study", "check", str(d / "good.toml"), "--participants", "0"],
            "ok",
        )
    )
    edits: list[tuple[str, str, str]] = [
        ("seed = 0 ", "seed = -1 ", "seed -1"),
        ("rationality = 1.0", "rationality = nan", "rationality nan"),
        ("rationality = 1.0", "rationality = 1e13", "rationality 1e13"),
        ("rationality = 1.0", "rationality = -1.0", "rationality -1"),
        ("rationality = 1.0", 'rationality = "1"', "rationality string"),
        ("demonstrations = 3", "demonstrations = 0", "demonstrations 0"),
        ("demonstrations = 3", "demonstrations = 100000", "demonstrations 1e5"),
        ("demonstrations = 3", "demonstrations = 3.5", "demonstrations float"),
        ("redos = 1", "redos = -1", "redos -1"),
        ("redos = 1", "redos = 1e308", "redos 1e308"),
        ("replays = 2", "replays = 0", "replays 0"),
        ("step_ms = 250", "step_ms = 0", "step_ms 0"),
        ("step_ms = 250", "step_ms = inf", "step_ms inf"),
        ("params = {}", "params = {horizon = 100000000}", "horizon 1e8"),
        ("params = {}", "params = {horizon = -1}", "horizon -1"),
        ("params = {}", "params = {zzz = 1}", "unknown param"),
        ("params = {}", "params = []", "params array"),
        ('names = ["birl", "noise", "ours"]', 'names = ["ours"]', "one learner"),
        ('names = ["birl", "noise", "ours"]', 'names = ["ours", "ours"]', "duplicate learners"),
        ('names = ["birl", "noise", "ours"]', 'names = ["zz", "noise"]', "unknown learner"),
        ('labels = ["BIRL", "Noise", "Ours"]', 'labels = ["A"]', "labels too few"),
        ('labels = ["BIRL", "Noise", "Ours"]', 'labels = ["<script>", "B", "C"]', "labels html"),
        ('posterior = "mean"', 'posterior = "zz"', "posterior unknown"),
        ("threshold = 0.02", "threshold = nan", "threshold nan"),
        ("threshold = 0.02", "threshold = -1", "threshold -1"),
        (
            'on_indistinguishable = "show"',
            'on_indistinguishable = "zz"',
            "on_indistinguishable unknown",
        ),
        ("redraws = 5", "redraws = -5", "redraws -5"),
        ("comments = true", 'comments = "yes"', "comments string"),
        ('id = "lavaworld-v0"', 'id = "zz-v0"', "unknown task"),
        ('id = "lavaworld-v0"', 'id = "cartpole-v0"', "task without 2-D inputs"),
        ("[study]", "[[study]]", "study array of tables"),
        ("[[tasks]]", "[tasks]", "tasks a table"),
        ("[learners]", "[learners]\nzzz = 1", "unknown key in learners"),
        ("[replay]", "[replay]\nzzz = 1", "unknown key in replay"),
        ("[study]", "[study]\nzzz = 1", "unknown key in study"),
        (
            "# contexts = [[...], [...], [...]]",
            "contexts = [[1e308, 0.5], [0.5, 0.5], [0.5, 0.5]]",
            "contexts 1e308",
        ),
        (
            "# contexts = [[...], [...], [...]]",
            "contexts = [[nan, 0.5], [0.5, 0.5], [0.5, 0.5]]",
            "contexts nan",
        ),
        ("# contexts = [[...], [...], [...]]", "contexts = [[0.5]]", "contexts wrong shape"),
        ("# contexts = [[...], [...], [...]]", "contexts = []", "contexts empty"),
        ('# plugins = ["my_task.py"]', f'plugins = ["{tmp / "fifo.py"}"]', "plugin a FIFO"),
        ('# plugins = ["my_task.py"]', 'plugins = ["/dev/zero"]', "plugin /dev/zero"),
        ('# renderers = ["my_renderer.js"]', 'renderers = ["/etc/passwd"]', "renderer outside"),
        ('# renderers = ["my_renderer.js"]', 'renderers = ["../x.js"]', "renderer traversal"),
        ("# minutes = 15", "minutes = -3", "minutes -3"),
        ("# minutes = 15", "minutes = nan", "minutes nan"),
        ('# view = "3d"', 'view = "4d"', "view 4d"),
        ('title = "Teaching', 'title = "\\u0000Teaching', "title with NUL"),
        ("[questionnaire]", "[questionnaire]\nscales = [{name = 1}]", "scales bad"),
        ("[questionnaire]", "[questionnaire]\nlabels = []", "labels empty"),
    ]
    for old, new, label in edits:
        if old not in good:
            continue
        p = d / f"s{len(cases):03d}.toml"
        p.write_text(good.replace(old, new, 1))
        cases.append(
            Case("study check", label, ["study", "check", str(p), "--participants", "0"], "any")
        )
    for label, content in (
        ("empty", b""),
        ("binary", bytes(rng.randrange(256) for _ in range(1024))),
        ("an experiment spec", to_toml(base_spec(tmp / "x")).encode()),
    ):
        p = d / f"b{len(cases)}.toml"
        p.write_bytes(content)
        cases.append(Case("study check", label, ["study", "check", str(p), "--participants", "0"]))
    g = str(d / "good.toml")
    for v in ("-1", "1e9", "nan", "abc"):
        cases.append(
            Case("study check", f"--participants {v}", ["study", "check", g, "--participants", v])
        )
    cases.append(
        Case(
            "study check",
            "--json to a directory",
            ["study", "check", g, "--participants", "0", "--json", str(tmp)],
        )
    )
    cases.append(
        Case(
            "study check",
            "--json nul",
            ["study", "check", g, "--participants", "0", "--json", "a\x00b"],
        )
    )
    cases.append(Case("study check", "missing", ["study", "check", str(d / "nope.toml")]))
    cases.append(Case("study check", "FIFO", ["study", "check", str(tmp / "fifo.toml")]))
    cases.append(Case("study new", "exists", ["study", "new", g]))
    cases.append(
        Case("study new", "unknown task", ["study", "new", str(d / "n.toml"), "--task", "zz"])
    )
    cases.append(
        Case(
            "study new",
            "into a missing folder",
            ["study", "new", str(d / "a" / "b" / "n.toml")],
            "any",
        )
    )
    cases.append(
        Case(
            "study export",
            "no db",
            ["study", "export", g, "--out", str(tmp / "ex"), "--db", str(d / "nope.sqlite")],
        )
    )
    cases.append(
        Case(
            "study export",
            "db garbage",
            [
                "study",
                "export",
                g,
                "--out",
                str(tmp / "ex"),
                "--db",
                _odd(d, "g.sqlite", b"SQLite format 3\x00" + b"\xff" * 200),
            ],
        )
    )
    cases.append(
        Case(
            "study export",
            "db empty",
            ["study", "export", g, "--out", str(tmp / "ex"), "--db", _odd(d, "e.sqlite", b"")],
            "any",
        )
    )
    cases.append(
        Case(
            "study export",
            "db a directory",
            ["study", "export", g, "--out", str(tmp / "ex"), "--db", str(tmp)],
        )
    )
    cases.append(
        Case(
            "study export",
            "db a FIFO",
            ["study", "export", g, "--out", str(tmp / "ex"), "--db", str(tmp / "fifo.sqlite")],
        )
    )
    cases.append(Case("study serve", "port 0", ["study", "serve", g, "--port", "0"], "any"))
    cases.append(Case("study serve", "port 70000", ["study", "serve", g, "--port", "70000"]))
    cases.append(Case("study serve", "port nan", ["study", "serve", g, "--port", "nan"]))
    cases.append(Case("study serve", "bad study", ["study", "serve", str(d / "nope.toml")]))
    cases.append(
        Case(
            "study serve",
            "--enrol-per-minute -1",
            ["study", "serve", g, "--enrol-per-minute", "-1"],
        )
    )
    # ratings tables for `study analyse`
    header = "participant,condition,scale,rating\n"
    rows = "".join(
        f"{p},{c},Learned,{(p + i) % 7 + 1}\n"
        for p in range(6)
        for i, c in enumerate(("A", "B", "C"))
    )
    ratings: list[tuple[str, str | bytes, str]] = [
        ("empty", b"", "error"),
        ("header only", header, "error"),
        ("binary", bytes(rng.randrange(256) for _ in range(2048)), "error"),
        ("NaN ratings", header + rows.replace(",1\n", ",nan\n"), "error"),
        ("inf ratings", header + rows.replace(",1\n", ",inf\n"), "error"),
        ("string ratings", header + rows.replace(",1\n", ",x\n"), "error"),
        ("1e308 ratings", header + rows.replace(",1\n", ",1e308\n"), "any"),
        ("one participant", header + rows.splitlines(True)[0], "error"),
        (
            "one condition",
            header + "".join(r for r in rows.splitlines(True) if ",A," in r),
            "error",
        ),
        ("ragged", header + "1,A\n2,B,Learned,3,4\n", "error"),
        ("missing columns", "a,b\n1,2\n", "error"),
        ("utf-16", (header + rows).encode("utf-16"), "any"),
        ("NUL bytes", header + rows.replace("Learned", "Lea\x00rned", 1), "any"),
        ("duplicate rows", header + rows + rows, "any"),
        (
            "all ratings equal",
            header + "".join(f"{p},{c},Learned,4\n" for p in range(6) for c in "ABC"),
            "any",
        ),
        ("formula cells", header + rows.replace("Learned", "=HYPERLINK(1)"), "any"),
    ]
    for label, content, expect in ratings:
        p = d / f"r{len(cases)}.csv"
        if isinstance(content, bytes):
            p.write_bytes(content)
        else:
            p.write_text(content)
        cases.append(Case("study analyse", label, ["study", "analyse", str(p)], expect))
    valid = d / "valid-ratings.csv"
    valid.write_text(header + rows)
    cases.append(
        Case(
            "study analyse",
            "--conditions unknown",
            ["study", "analyse", str(valid), "--conditions", "X,Y"],
        )
    )
    cases.append(
        Case(
            "study analyse",
            "--conditions empty",
            ["study", "analyse", str(valid), "--conditions", ""],
        )
    )
    cases.append(
        Case(
            "study analyse",
            "--figure .zzz",
            ["study", "analyse", str(valid), "--figure", str(tmp / "f.zzz")],
        )
    )
    cases.append(
        Case(
            "study analyse",
            "--json a directory",
            ["study", "analyse", str(valid), "--json", str(tmp)],
        )
    )
    cases.append(Case("study analyse", "a directory", ["study", "analyse", str(tmp)]))
    cases.append(Case("study analyse", "/dev/zero", ["study", "analyse", "/dev/zero"]))
    cases.append(Case("study analyse", "a FIFO", ["study", "analyse", str(tmp / "fifo.csv")]))
    cases.append(
        Case(
            "study analyse",
            "a parquet of garbage",
            ["study", "analyse", _odd(d, "r.parquet", b"PAR1xxxxPAR1")],
        )
    )
    return cases


FAMILIES: dict[str, Callable[[Path, random.Random], list[Case]]] = {
    "spec": spec_cases,
    "demo": demo_cases,
    "options": option_cases,
    "import": import_cases,
    "trajectory": trajectory_cases,
    "study": study_cases,
}


def _fixtures(tmp: Path) -> None:
    """Shared odd files: FIFOs, binary, plugins that misbehave."""
    for name in ("fifo.py", "fifo.npz", "fifo.csv", "fifo.toml", "fifo.sqlite"):
        os.mkfifo(tmp / name)
    (tmp / "bin.py").write_bytes(bytes(range(256)) * 8)
    (tmp / "exit.py").write_text("raise SystemExit(0)\n")
    (tmp / "prints.py").write_text("import sys\nprint('hello')\nprint('junk', file=sys.stderr)\n")
    (tmp / "recurse.py").write_text("def f():\n    return f()\nf()\n")
    _mkdir(tmp / "emptydir")


def build(tmp: Path, seed: int, only: str | None = None) -> list[Case]:
    rng = random.Random(seed)
    _fixtures(tmp)
    cases: list[Case] = []
    # demo files first: option cases use the valid one
    order = ["spec", "demo", "options", "import", "trajectory", "study"]
    for fam in order:
        if only and fam != only and not (only == "options" and fam == "demo"):
            continue
        cases += FAMILIES[fam](tmp, rng)
    return cases


# --------------------------------------------------------------------------- running


def _env() -> dict[str, str]:
    env = dict(os.environ)
    src = str(REPO / "src")
    env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env.pop("CHOICESET_DEBUG", None)
    env["MPLBACKEND"] = "Agg"
    env["PYTHONHASHSEED"] = "0"
    return env


def classify(case: Case, rc: int | None, out: str, err: str) -> tuple[str, str]:
    text = out + err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    if rc is None:
        return "hang", ""
    if "Traceback (most recent call last)" in text:
        return "traceback", text[-300:]
    if rc == 0:
        if case.expect == "error":
            return "wrong-exit", "exit 0 where an error was expected: " + text[-200:]
        return "ok", ""
    if rc == 2:
        if len(lines) != 1 or out.strip():
            return "multi-line", text[-300:]
        if not lines[0].startswith("choiceset: error: "):
            return "wrong-exit", lines[0][:300]
        if case.expect == "ok":
            return "wrong-exit", "an error where success was expected: " + lines[0][:200]
        return "input-error", lines[0][:300]
    return "wrong-exit", f"exit {rc}: " + text[-300:]


def run_case(case: Case, cwd: Path, timeout: float) -> Case:
    t0 = time.perf_counter()
    stdin: Any = subprocess.DEVNULL
    own_fd: int | None = None
    if case.stdin:
        own_fd = os.open(case.stdin, os.O_RDONLY)
        stdin = own_fd
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "choiceset", *case.argv],
            cwd=cwd,
            env=_env(),
            stdin=stdin,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            start_new_session=True,
        )
        try:
            out, err = proc.communicate(timeout=timeout)
            rc: int | None = proc.returncode
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, 9)
            out, err = proc.communicate()
            rc = None
    except (ValueError, OSError) as exc:  # e.g. NUL in argv: the OS refuses it
        case.outcome, case.detail = "skipped", f"not runnable: {exc}"
        return case
    finally:
        if own_fd is not None:
            os.close(own_fd)
    case.seconds = round(time.perf_counter() - t0, 2)
    case.outcome, case.detail = classify(
        case, rc, out.decode("utf-8", "replace"), err.decode("utf-8", "replace")
    )
    return case


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--timeout", type=float, default=30.0)
    ap.add_argument("--only", choices=sorted(FAMILIES))
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="hostile-cli-") as td:
        tmp = Path(td)
        cases = build(tmp, args.seed, args.only)
        work = _mkdir(tmp / "cwd")
        print(f"{len(cases)} cases in {len({c.family for c in cases})} families", flush=True)
        with ThreadPoolExecutor(args.jobs) as pool:
            done = list(pool.map(lambda c: run_case(c, work, args.timeout), cases))
        for p in tmp.rglob("*"):  # let the folder be removed (unreadable files)
            if not p.is_symlink() and p.exists() and stat.S_IMODE(p.stat().st_mode) == 0:
                p.chmod(0o600)
    by_family: dict[str, Counter[str]] = defaultdict(Counter)
    for c in done:
        by_family[c.family][c.outcome] += 1
    cols = ["ok", "input-error", *FAILURES, "skipped"]
    print(f"\n{'family':<22}" + "".join(f"{c:>13}" for c in cols))
    total: Counter[str] = Counter()
    for fam, cnt in by_family.items():
        total.update(cnt)
        print(f"{fam:<22}" + "".join(f"{cnt[c]:>13}" for c in cols))
    print(f"{'total':<22}" + "".join(f"{total[c]:>13}" for c in cols))
    failures = [c for c in done if c.outcome in FAILURES]
    for c in failures:
        print(
            f"\n[{c.outcome}] {c.family} / {c.name}\n  argv: {c.argv!r}"[:400]
            + f"\n  {c.detail[-300:]}"
        )
    seconds = round(time.perf_counter() - t0, 1)
    print(f"\n{len(done)} cases, {len(failures)} failures, {seconds} s")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        json.dumps(
            {
                "seed": args.seed,
                "jobs": args.jobs,
                "timeout_s": args.timeout,
                "seconds": seconds,
                "cases": len(done),
                "families": len(by_family),
                "totals": {c: total[c] for c in cols},
                "by_family": {f: dict(c) for f, c in by_family.items()},
                "failures": [
                    {
                        "family": c.family,
                        "name": c.name,
                        "argv": c.argv,
                        "outcome": c.outcome,
                        "detail": c.detail,
                    }
                    for c in failures
                ],
            },
            indent=1,
        )
        + "\n"
    )
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
