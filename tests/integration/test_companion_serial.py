"""The companion on a serial link: a real pseudo-terminal pair, the baud in the URL.

The simulator serves TCP; the test carries bytes between the pty's master side and one TCP
connection to it (a USB-serial adapter wired to a flight controller, in software). The
companion opens the slave side as `/dev/pts/N,921600` through pyserial, as on a rover's
`/dev/ttyAMA0,921600`.
"""

from __future__ import annotations

import json
import os
import selectors
import socket
import subprocess
import sys
import termios
import threading
import tty
from pathlib import Path

RUN_TIMEOUT_S = 300
BAUD = 921600
CHUNK = 65536


class PtyBridge:
    """Forwards bytes between a pty master and a TCP connection until `close()`."""

    def __init__(self, host: str, port: int) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)  # no echo or line editing before the companion opens it
        self.device = os.ttyname(self.slave)
        self.sock = socket.create_connection((host, port), timeout=10)
        self.sock.setblocking(False)
        self.forwarded = {"to_vehicle": 0, "to_companion": 0}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self.master, selectors.EVENT_READ, "pty")
        sel.register(self.sock, selectors.EVENT_READ, "tcp")
        try:
            while not self._stop.is_set():
                for key, _ in sel.select(timeout=0.1):
                    if key.data == "pty":
                        try:
                            data = os.read(self.master, CHUNK)
                        except OSError:  # no slave open at this instant
                            continue
                        self.sock.sendall(data)
                        self.forwarded["to_vehicle"] += len(data)
                    else:
                        data = self.sock.recv(CHUNK)
                        if not data:
                            return
                        os.write(self.master, data)
                        self.forwarded["to_companion"] += len(data)
        except OSError:
            return
        finally:
            sel.close()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)
        self.sock.close()
        os.close(self.master)
        os.close(self.slave)


def test_companion_runs_over_a_pty_at_the_baud_of_its_url(sitl_server, tmp_path: Path):
    server = sitl_server(mission="indoor", speedup=10.0, seed=1)
    bridge = PtyBridge(server.host, server.port)
    try:
        proc = subprocess.run(
            [
                sys.executable, "-m", "companion", "--connect", f"{bridge.device},{BAUD}",
                "--qtables", str(tmp_path / "q.npz"), "--run-dir", str(tmp_path / "run"),
                "--max-updates", "1", "--goal-threshold", "2000", "--json",
            ],
            capture_output=True, text=True, timeout=RUN_TIMEOUT_S,
        )  # fmt: skip
        speed = termios.tcgetattr(bridge.slave)[5]  # the line's ospeed, as pyserial set it
    finally:
        bridge.close()
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["end_reason"] == "update_limit" and summary["updates"] == 1
    run = json.loads((tmp_path / "run" / "run.json").read_text())
    assert run["connect_url"] == f"{bridge.device},{BAUD}"
    assert speed == termios.B921600
    assert bridge.forwarded["to_vehicle"] > 0 and bridge.forwarded["to_companion"] > 0
    assert (tmp_path / "q.npz").is_file()
