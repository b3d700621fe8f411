"""Start ``choiceset study serve`` in a subprocess on a free port (shared by the study tests)."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import httpx

SRC = Path(__file__).resolve().parents[1] / "src"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class LiveServer:
    proc: subprocess.Popen[str]
    url: str
    login_url: str
    token: str

    def stop(self, sig: int = signal.SIGTERM) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)


def start_server(study: Path, db: Path, timeout: float = 30.0) -> LiveServer:
    port = free_port()
    env = {**os.environ, "PYTHONPATH": str(SRC) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "choiceset",
            "study",
            "serve",
            str(study),
            "--port",
            str(port),
            "--db",
            str(db),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )
    lines: list[str] = []
    assert proc.stdout is not None
    while not any(line.startswith("API token:") for line in lines):
        line = proc.stdout.readline()
        if not line:
            raise RuntimeError(f"server exited: {''.join(lines)}")
        lines.append(line)
    text = "".join(lines)
    login = re.search(r"experimenter: (\S+)", text)
    token = re.search(r"Bearer (\S+)", text)
    assert login and token, text
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + timeout
    while True:
        try:
            if httpx.get(url + "/api/health", timeout=1.0).status_code == 200:
                break
        except httpx.HTTPError:
            pass
        if proc.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError(f"server did not start: {text}")
        time.sleep(0.05)
    return LiveServer(proc, url, login.group(1), token.group(1))
