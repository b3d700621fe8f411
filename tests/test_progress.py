"""Progress without a terminal: plain lines at the start, every interval and at the end."""

from __future__ import annotations

import io

from choiceset.experiments import _engine
from choiceset.experiments._engine import PlainProgress


class FakeClock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


def test_plain_lines_at_start_on_interval_and_at_end():
    clock, out = FakeClock(), io.StringIO()
    p = PlainProgress(10, stream=out, interval=30.0, clock=clock)
    p.write()
    assert out.getvalue().splitlines() == [
        "cells 0/10, 0:00:00 elapsed, time left unknown until the first is done"
    ]
    clock.t += 12
    p.advance()  # 12 s after the last line: nothing yet
    p.advance()
    assert len(out.getvalue().splitlines()) == 1
    clock.t += 18
    p.advance()  # 30 s: a line, with the time left estimated from the rate
    assert out.getvalue().splitlines()[-1] == "cells 3/10, 0:00:30 elapsed, about 0:01:10 left"
    clock.t += 45
    p.tick()  # no cell finished, but the interval passed: the heartbeat writes a line
    assert out.getvalue().splitlines()[-1] == "cells 3/10, 0:01:15 elapsed, about 0:02:55 left"
    clock.t += 10
    p.tick()
    assert len(out.getvalue().splitlines()) == 3
    p.done = 10
    p.write()
    assert out.getvalue().splitlines()[-1] == "cells 10/10, 0:01:25 elapsed, done"


def test_a_run_without_a_terminal_prints_plain_lines(monkeypatch, capsys):
    monkeypatch.setenv("CHOICESET_PROGRESS_INTERVAL", "1e-9")
    assert not _engine._on_terminal()  # pytest captures stdout and stderr
    with _engine._progress(3, True) as advance:
        for _ in range(3):
            advance()
    lines = capsys.readouterr().err.splitlines()
    assert lines[0].startswith("cells 0/3, ")
    assert "cells 3/3" in lines[-2] and lines[-1].startswith("cells 3/3, ")
    assert lines[-1].endswith(", done")
    with _engine._progress(3, False) as advance:  # hidden: nothing
        advance()
    assert capsys.readouterr().err == ""


def test_the_interval_setting_falls_back_to_30_s(monkeypatch):
    for text in ("", "x", "-1", "0"):
        monkeypatch.setenv("CHOICESET_PROGRESS_INTERVAL", text)
        assert _engine._progress_interval() == 30.0
    monkeypatch.setenv("CHOICESET_PROGRESS_INTERVAL", "5")
    assert _engine._progress_interval() == 5.0


def test_reproduce_without_a_terminal_says_what_it_does(tmp_path, capsys):
    from pathlib import Path

    from choiceset.experiments import reproduce

    plugin = str(Path(__file__).with_name("_experiments_plugin.py"))
    spec = tmp_path / "s.toml"
    spec.write_text(
        f"""learners = ["ours", "noise"]
rationalities = [0.0, 1.0]
n_demos = 2
[experiment]
repetitions = 2
kind = "synthetic"
plugins = ["{plugin}"]
[[tasks]]
id = "synthetic-v0"
[theory]
num_worlds = 2
"""
    )
    reproduce([], out=tmp_path / "rep", jobs=1, progress=True, spec=spec)
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("cells 0/2, ") and any(x.startswith("cells 2/2, ") for x in err)
    assert "choiceset reproduce: theory: running" in err
    assert any(x.startswith("choiceset reproduce: theory: ") and " in " in x for x in err)
    assert err[-1].startswith("choiceset reproduce: report: ") and "index.html" in err[-1]


def test_the_world_benchmark_counts_worlds(capsys):
    from choiceset.worlds import benchmark

    kw = dict(learners=("ideal",), rationalities=(4.0,), n_demos=2, seed=0, people=("boltzmann",))
    benchmark(2, jobs=1, progress=True, **kw)
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("worlds 0/2, ") and err[-1].startswith("worlds 2/2, ")
    assert err[-1].endswith(", done")
