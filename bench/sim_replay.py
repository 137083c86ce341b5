"""Replay one in-process campaign run's client traffic against the simulator alone.

`record` runs `bench_throughput.one_run` once and logs, in order, everything the companion
did to the simulator: the bytes it wrote, every tick it waited for, every read. `replay`
rebuilds the simulator from the logged constructor arguments and repeats that log exactly,
hashing every byte the simulator hands out and the final ground truth. The simulator is
deterministic given its inputs and their ticks, so the replay is the same run without the
companion: cheap to time or count instructions on, and its hash must not change across a
simulator-only change.

    PYTHONPATH=. .venv/bin/python bench/sim_replay.py record /tmp/run.pkl [--mission indoor]
    PYTHONPATH=. .venv/bin/python bench/sim_replay.py replay /tmp/run.pkl [--repeat N]
"""

from __future__ import annotations

import argparse
import hashlib
import pickle
import sys
import time
from pathlib import Path
from typing import Any

import sitl.simulator as ssim
import sitl.virtual as svirt
from sitl.simulator import Simulator

STEP, RECEIVE, TAKE, CLOSE = "s", "r", "t", "c"


def record(path: Path, mission: str, seed: int) -> None:
    """One real run with the simulator's entry points logged (restored afterwards)."""
    sys.path.insert(0, str(Path(__file__).parent))
    from bench_throughput import one_run

    log: list[tuple[Any, ...]] = []
    sent = hashlib.sha256()
    ctor: list[tuple[tuple[Any, ...], dict[str, Any]]] = []
    init, step, receive = Simulator.__init__, Simulator.step, Simulator.receive
    close, read = Simulator.close_link, svirt.VirtualEndpoint.read

    def rec_init(self: Simulator, *a: Any, **kw: Any) -> None:
        ctor.append((a, kw))
        init(self, *a, **kw)

    def rec_step(self: Simulator) -> None:
        log.append((STEP,))
        step(self)

    def rec_receive(self: Simulator, link: Any, data: bytes) -> None:
        log.append((RECEIVE, link.index, bytes(data)))
        receive(self, link, data)

    def rec_close(self: Simulator, link: Any) -> None:
        log.append((CLOSE, link.index))
        close(self, link)

    def rec_read(self: svirt.VirtualEndpoint) -> bytes:
        log.append((TAKE, self.link.index))
        out = read(self)
        sent.update(out)
        return out

    Simulator.__init__, Simulator.step, Simulator.receive = rec_init, rec_step, rec_receive
    Simulator.close_link, svirt.VirtualEndpoint.read = rec_close, rec_read
    try:
        one_run(mission, seed)
    finally:
        Simulator.__init__, Simulator.step, Simulator.receive = init, step, receive
        Simulator.close_link, svirt.VirtualEndpoint.read = close, read
    assert len(ctor) == 1, "one simulator per run"
    path.write_bytes(pickle.dumps({"ctor": ctor[0], "log": log}))
    print(f"{path}: {sum(e[0] == STEP for e in log)} ticks, {len(log)} events")
    print(f"bytes read by the companion: {sent.hexdigest()}")


def replay(path: Path) -> tuple[str, str]:
    """Repeat the log on a fresh simulator: the SHA-256 of everything it sent (to compare
    with the recorded run's) and that of the same bytes plus its final truth."""
    data = pickle.loads(path.read_bytes())
    a, kw = data["ctor"]
    sim = ssim.Simulator(*a, **kw)
    link = sim.open_link()  # run_once opens exactly one
    h = hashlib.sha256()
    for ev in data["log"]:
        kind = ev[0]
        if kind == STEP:
            sim.step()
        elif kind == TAKE:
            h.update(link.take())
        elif kind == RECEIVE:
            sim.receive(link, ev[2])
        else:
            sim.close_link(link)
    sent = h.hexdigest()
    h.update(repr(sim.truth()).encode())
    h.update(repr((sim.ticks, sim.battery.consumed_mah, sim.body.heading)).encode())
    return sent, h.hexdigest()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("action", choices=["record", "replay"])
    ap.add_argument("path", type=Path)
    ap.add_argument("--mission", default="indoor")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    if args.action == "record":
        record(args.path, args.mission, args.seed)
        return
    for _ in range(args.repeat):
        t = time.perf_counter()
        sent, digest = replay(args.path)
        print(f"sent {sent} all {digest} {time.perf_counter() - t:.3f}s")


if __name__ == "__main__":
    main()
