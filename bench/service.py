"""Run the real service (`voxcast serve`) as a subprocess on a free loopback port (tests, load benchmark)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Service:
    def __init__(self, data_dir: Path, env: dict[str, str] | None = None, port: int | None = None,
                 tree: Path | None = None):
        """`tree`: the checkout whose server/ runs (`python -m server.main` from there: its directory comes
        first on the module path); None: the current directory's, as before."""
        self.data_dir = Path(data_dir)
        self.tree = Path(tree) if tree is not None else None
        self.port = port or free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.env = {**os.environ, **(env or {})}
        self.proc: subprocess.Popen | None = None
        self.log_path = self.data_dir.parent / f"service-{self.port}.log"

    def start(self, timeout: float = 60.0) -> Service:
        self.data_dir.mkdir(parents=True, exist_ok=True)
        self._log = open(self.log_path, "ab")
        cmd = [sys.executable, "-m", "server.main", "serve", "--port", str(self.port), "--data",
               str(self.data_dir)]
        self.proc = subprocess.Popen(cmd, env=self.env, stdout=self._log, stderr=subprocess.STDOUT,
                                     cwd=self.tree)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"service exited with {self.proc.returncode}: "
                                   f"{self.log_path.read_text()[-2000:]}")
            try:
                if httpx.get(self.url + "/healthz", timeout=1.0).status_code in (200, 503):
                    return self
            except httpx.HTTPError:
                pass
            time.sleep(0.1)
        self.stop()
        raise TimeoutError(f"service did not answer in {timeout} s: {self.log_path.read_text()[-2000:]}")

    def wait_programs(self, timeout: float = 600.0) -> float:
        """Wait until the service has built every shader variant: after boot it builds the ones beyond the
        boot set between renders (one per idle turn), so a benchmark's frames would wait for builds and its
        CPU times hold them. Returns the seconds waited."""
        t = time.monotonic()
        while time.monotonic() - t < timeout:
            if "raycast programs built" in self.log_path.read_text(errors="replace"):
                return time.monotonic() - t
            if self.proc is not None and self.proc.poll() is not None:
                raise RuntimeError(f"service exited with {self.proc.returncode}")
            time.sleep(0.5)
        raise TimeoutError(f"the service did not build its programs in {timeout} s")

    def stop(self, sig: int = signal.SIGTERM) -> int | None:
        if self.proc and self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if getattr(self, "_log", None):
            self._log.close()
        return self.proc.returncode if self.proc else None

    def __enter__(self) -> Service:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
