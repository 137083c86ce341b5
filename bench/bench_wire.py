"""The companion's wire alone: one real run's link calls replayed with no simulator behind.

One in-process run (`mission.runner.run_once`, indoor seed 1 by default) records what its
VirtualLink was asked to do (every `recv(timeout)` and `send(msg)`, in order) and what its
transport returned to every `read()`. The replay then makes the same calls on a fresh
VirtualLink over a transport that hands back the recorded reads (waits and writes do
nothing), with a real TlogWriter as recorder: the receive path (read, split, decode, tlog,
queue) and the send path (encode, tlog), and nothing else. The replayed link must read
exactly the recorded bytes and send exactly the recorded frames (checked).

Prints wall milliseconds per replay (min and median of --repeat). For instructions run it
under callgrind with --repeat 1 and --repeat 3 on a --save'd recording (--load): half the
difference is one replay (bench/ir_wire.sh).

    .venv/bin/python bench/bench_wire.py [--mission indoor] [--seed 1] [--repeat 5]
"""

from __future__ import annotations

import argparse
import copy
import pickle
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import companion.link as clink
from companion.tlog import TlogWriter

RECV, SEND = "recv", "send"


class _Recorder:
    """Patches VirtualLink's recv/send and its transport's read to note every call."""

    def __init__(self) -> None:
        self.ops: list[tuple[str, Any]] = []
        self.reads: list[bytes] = []
        self.sent: list[bytes] = []

    def run(self, mission: str, seed: int) -> None:
        from bench_throughput import one_run

        recv, send, init = (
            clink.VirtualLink.recv,
            clink.VirtualLink.send,
            clink.VirtualLink.__init__,
        )
        me = self

        class _Tap:
            def __init__(self, inner: Any) -> None:
                self.inner = inner

            def read(self) -> bytes:
                data = self.inner.read()
                me.reads.append(data)
                return data

            def __getattr__(self, name: str) -> Any:
                return getattr(self.inner, name)

        def tapped_init(link: Any, transport: Any, **kw: Any) -> None:
            init(link, _Tap(transport), **kw)

        def tapped_recv(link: Any, timeout_s: float) -> Any:
            self.ops.append((RECV, timeout_s))
            return recv(link, timeout_s)

        def tapped_send(link: Any, msg: Any) -> None:
            self.ops.append((SEND, copy.deepcopy(msg)))
            send(link, msg)
            self.sent.append(bytes(msg.get_msgbuf()))

        clink.VirtualLink.__init__ = tapped_init  # type: ignore[method-assign]
        clink.VirtualLink.recv = tapped_recv  # type: ignore[method-assign]
        clink.VirtualLink.send = tapped_send  # type: ignore[method-assign]
        try:
            one_run(mission, seed)
        finally:
            clink.VirtualLink.__init__ = init  # type: ignore[method-assign]
            clink.VirtualLink.recv = recv  # type: ignore[method-assign]
            clink.VirtualLink.send = send  # type: ignore[method-assign]


class _Script:
    """A ByteTransport handing back recorded reads in order; writes are kept to compare."""

    def __init__(self, reads: list[bytes]) -> None:
        self._reads = iter(reads)
        self.written: list[bytes] = []

    def read(self) -> bytes:
        return next(self._reads)

    def wait(self, timeout_s: float) -> None:
        pass

    def write(self, data: bytes) -> None:
        self.written.append(data)

    def close(self) -> None:
        pass


def replay(rec: _Recorder, ops: list[tuple[str, Any]], tlog: Path) -> tuple[float, _Script]:
    """One replay of the recorded calls; (wall s, the transport)."""
    transport = _Script(rec.reads)
    writer = TlogWriter(tlog)
    link = clink.VirtualLink(transport, recorder=writer)
    recv, send = link.recv, link.send
    t = time.perf_counter()
    for kind, arg in ops:
        if kind == RECV:
            recv(arg)
        else:
            send(arg)
    wall = time.perf_counter() - t
    writer.close()
    return wall, transport


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--mission", default="indoor")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--save", type=Path, help="keep the recording in this file")
    p.add_argument("--load", type=Path, help="replay a saved recording (no simulator run)")
    args = p.parse_args()
    rec = _Recorder()
    if args.load:
        rec.ops, rec.reads, rec.sent = pickle.loads(args.load.read_bytes())
    else:
        rec.run(args.mission, args.seed)
    if args.save:
        args.save.write_bytes(pickle.dumps((rec.ops, rec.reads, rec.sent)))
    with tempfile.TemporaryDirectory() as tmp:
        tlog = Path(tmp) / "wire.tlog"
        replay(rec, rec.ops, tlog)  # warm the decoder's and encoder's plans
        walls = []
        for _ in range(args.repeat):
            # the same message objects each time: a send sets only what it derives from their
            # fields (the check below would see anything else)
            wall, transport = replay(rec, rec.ops, tlog)
            if transport.written != rec.sent:
                raise SystemExit("the replayed link sent other frames than the recorded run")
            walls.append(wall)
    sends = sum(1 for kind, _ in rec.ops if kind == SEND)
    nbytes, nreads = sum(map(len, rec.reads)), sum(1 for r in rec.reads if r)
    print(f"{args.mission} seed {args.seed}: {len(rec.ops) - sends} recv, {sends} send, "
          f"{nbytes} bytes in {nreads} reads")  # fmt: skip
    print(f"replay: {min(walls) * 1e3:.1f} ms min, {statistics.median(walls) * 1e3:.1f} median")


if __name__ == "__main__":
    main()
