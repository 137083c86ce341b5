"""In-process, virtual-clock simulator for campaigns: nothing sleeps, time moves on waits.

`VirtualSitl(mission).connect()` hands out endpoints shaped like docs/interfaces.md §1's
ByteTransport. The companion wraps one in its VirtualLink; when it has nothing to read it
calls `wait()`, which advances the simulation by one tick. The same seed and the same client
behaviour give the same bytes, bit for bit.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import tomlconf
from sitl.config import ConfigError, FaultsSection, SimConfig, load_config
from sitl.link import Link
from sitl.missions import Mission, load_mission
from sitl.simulator import Simulator, Truth


class VirtualEndpoint:
    """One client link; behaves like a TCP client socket wrapped as a ByteTransport."""

    def __init__(self, sitl: VirtualSitl, link: Link) -> None:
        self._sitl = sitl
        self.link = link
        self._closed = False

    def _check(self) -> None:
        if self._closed:
            raise ConnectionError("virtual link is closed")
        if self.link.closed:
            # the simulator dropped the link (fault injection: disconnect), like a TCP reset
            raise ConnectionResetError("simulator closed the link")

    def write(self, data: bytes) -> None:
        """Client -> simulator MAVLink bytes, handled at once at the current sim time."""
        self._check()
        self._sitl.sim.receive(self.link, data)

    def read(self) -> bytes:
        """Simulator -> client bytes ready now; b'' if none."""
        self._check()
        return self.link.take()

    def wait(self, timeout_s: float) -> None:
        """Nothing to read: advance the simulation one tick (no-op for timeout_s <= 0 or when
        bytes are already waiting)."""
        self._check()
        if timeout_s > 0 and not self.link.pending():
            self._sitl.step()

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._sitl.sim.close_link(self.link)


class VirtualSitl:
    """The simulator on a virtual clock, driven by its clients' waits (or by `step()`)."""

    def __init__(
        self,
        mission: Mission | str | Path = "indoor",
        seed: int = 0,
        config: SimConfig | str | Path | dict[str, Any] | None = None,
        params: dict[str, float] | None = None,
        faults: FaultsSection | dict[str, float] | None = None,
    ) -> None:
        """`config`: a SimConfig, a TOML path or a nested override dict over the defaults;
        `params`: autopilot parameter overrides (like `--param`); `faults`: link faults,
        a FaultsSection or a dict of its fields (like `--fault-*`)."""
        if not isinstance(mission, Mission):
            mission = load_mission(mission)
        if isinstance(config, SimConfig):
            cfg = config
        elif isinstance(config, dict):
            cfg = load_config(overrides=config)
        else:
            cfg = load_config(config)
        if faults is not None:
            cfg = cfg.replace(faults=_faults(cfg.faults, faults))
        self.sim = Simulator(mission, seed=seed, config=cfg, params=params)
        self.mission = mission
        self.seed = seed

    def connect(self) -> VirtualEndpoint:
        """A new link (own streams and state, like one more TCP client)."""
        return VirtualEndpoint(self, self.sim.open_link())

    def step(self) -> None:
        """Advance one physics tick (`sim.tick_s`)."""
        self.sim.step()

    def run_for(self, seconds: float) -> None:
        """Advance `seconds` of simulated time with no client waiting."""
        self.sim.run_for(seconds)

    @property
    def time_s(self) -> float:
        """Simulated seconds since boot (= time_boot_ms / 1000)."""
        return self.sim.time_s

    @property
    def tick_s(self) -> float:
        """The physics tick: what one wait() advances."""
        return self.sim.dt

    def truth(self) -> Truth:
        """Ground truth for campaigns (see sitl.simulator.Truth)."""
        return self.sim.truth()

    def set_faults(self, **changes: float) -> None:
        """Change link faults now, e.g. `set_faults(outage_start_s=t, outage_s=5)`."""
        self.sim.set_faults(_faults(self.sim.faults, changes))


def _faults(base: FaultsSection, changes: FaultsSection | dict[str, float]) -> FaultsSection:
    if isinstance(changes, FaultsSection):
        return changes
    layers = [("", tomlconf.to_table(base)), ("", changes)]
    return tomlconf.build(FaultsSection, layers, ConfigError, root="faults")
