"""Bad mission, configuration and Q-table files: every error names the file, the field and
what was expected.

Each case writes one broken file and loads it the way the product does (the loaders, and the
`humaq companion` / `humaq sitl` entry points for the configuration cases), then checks the
message for the file's path, the field (or member) and the expectation. No case needs a
vehicle: a bad file is refused before anything is commanded.
"""

from __future__ import annotations

import contextlib
import io
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from companion.humaq import qtables
from companion.humaq.config import load_humaq_config
from companion.humaq.learner import HuMAQ

INDOOR = Path(__file__).resolve().parents[2] / "sitl" / "missions" / "indoor.toml"


@dataclass
class BadFile:
    kind: str  # mission, companion config, simulator config, Q-table
    case: str
    message: str  # what the user is told
    wanted: tuple[str, ...]  # must all appear (besides the path)
    path: Path

    @property
    def ok(self) -> bool:
        text = self.message
        wanted = [w.format(path=self.path) for w in self.wanted]
        return (
            str(self.path) in text and all(w in text for w in wanted) and ("Traceback" not in text)
        )


def _error(load: Callable[[], object]) -> str:
    """The message of the error `load` raises (or a note that it loaded)."""
    try:
        load()
    except Exception as exc:  # every loader's own error type; the message is what counts
        return f"{type(exc).__name__}: {exc}"
    return "loaded without an error"


def _cli(main: Callable[[list[str]], int], argv: list[str]) -> str:
    """stderr of an entry point that must refuse the file with exit code 2."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(argv)
    return err.getvalue() if code == 2 else f"exit code {code}: {err.getvalue()}"


def _policy() -> HuMAQ:
    return HuMAQ(load_humaq_config({}), np.random.default_rng(0))


def bad_files(workdir: Path) -> list[BadFile]:
    """Write and load every broken file; one BadFile per case."""
    from companion.cli import run as companion_cli
    from companion.config import load_config
    from companion.record import load_policy
    from sitl import cli as sitl_cli
    from sitl.config import load_config as load_sim_config
    from sitl.missions import load_mission

    workdir.mkdir(parents=True, exist_ok=True)
    out: list[BadFile] = []
    base = INDOOR.read_text()

    def mission(case: str, text: str, *wanted: str) -> None:
        p = workdir / f"mission-{len(out)}.toml"
        p.write_text(text)
        out.append(BadFile("mission", case, _error(lambda: load_mission(p)), wanted, p))

    mission("a missing table", base.split("[goal]")[0], "goal: missing (expected a table)")
    mission(
        "a number as text", base.replace("x = 0.0", 'x = "zero"', 1), "start.x", "expected a number"
    )
    mission("a threshold out of range", base.replace("light_threshold = 600.0",
            "light_threshold = -5.0"), "goal.light_threshold", "a number >= 0.0")  # fmt: skip
    mission("a misspelt key", base.replace("x_min = -1.0", "x_mn = -1.0"), "arena.x_mn",
            "unknown key (known: x_min, x_max")  # fmt: skip
    mission("an unknown environment", base.replace('environment = "indoor"',
            'environment = "moon"'), "environment", "expected one of")  # fmt: skip
    mission("an unknown obstacle kind", base.replace('kind = "box"', 'kind = "cone"'),
            "obstacles[0].kind", "expected")  # fmt: skip
    mission("not TOML", "name = \n", "not valid TOML", "line 1")
    p = workdir / "mission-cli.toml"
    p.write_text(base.replace("radius = 0.25", "radius = -1"))
    out.append(BadFile("mission", "through `humaq sitl --mission`", _cli(sitl_cli.main,
               ["--mission", str(p), "--listen", "tcp:127.0.0.1:0"]),
               ("obstacles[1].radius", "expected a number >= 0.01, got -1"), p))  # fmt: skip

    def config(case: str, text: str, *wanted: str, via_cli: bool = False) -> None:
        p = workdir / f"companion-{len(out)}.toml"
        p.write_text(text)
        if via_cli:
            msg = _cli(companion_cli.main, ["--config", str(p), "--connect", "tcp:127.0.0.1:9"])
        else:
            msg = _error(lambda: load_config(p))
        out.append(BadFile("companion config", case, msg, wanted, p))

    config("a wrong type", "[head]\nservo = 'nine'\n", "head.servo", "expected an integer")
    config(
        "an unknown field", "[link]\nurll = 'tcp:x:1'\n", "link.urll", "unknown key (known: url, "
    )
    config("a choice not offered", "[steering]\nmethod = 'yaw'\n", "steering.method",
           "expected one of")  # fmt: skip
    config("a rate the autopilot would time out", "[steering]\nkeepalive_hz = 0.5\n",
           "steering.keepalive_hz", "expected a number >= 2.0")  # fmt: skip
    config("seven PWM values for eight sectors", "[head]\npwm_us = [1000, 1125, 1250, 1375, "
           "1500, 1625, 1750]\n", "head.pwm_us", "expected a list of length >= 8")  # fmt: skip
    config("the GCS's sysid", "[identity]\nsysid = 255\n", "identity", "not 255")
    config("not TOML", "[run\n", "not valid TOML")
    config("a bad [humaq] value, through `humaq companion`", "[humaq.weights]\ngoal = 'x'\n",
           "humaq.weights.goal", "expected a number", via_cli=True)  # fmt: skip
    config("a wrong type, through `humaq companion`", "[run]\nseed = -1\n", "run.seed",
           "expected an integer >= 0", via_cli=True)  # fmt: skip

    def sim_config(case: str, text: str, *wanted: str) -> None:
        p = workdir / f"sitl-{len(out)}.toml"
        p.write_text(text)
        out.append(BadFile("simulator config", case, _error(lambda: load_sim_config(p)), wanted, p))

    sim_config("a probability above 1", "[faults]\ndrop_in = 2.0\n", "faults.drop_in",
               "expected a number <= 1.0, got 2.0")  # fmt: skip
    sim_config("an unknown frame", "[rover]\nframe = 'tank'\n", "rover.frame", "expected")
    sim_config("a number as text", "[rover]\nmax_speed_mps = 'fast'\n", "rover.max_speed_mps",
               "expected")  # fmt: skip

    good = workdir / "good.npz"
    qtables.save_state(good, _policy().state_dict(), {"seed": 0})
    good_bytes = good.read_bytes()

    def table(case: str, make: Callable[[Path], None], *wanted: str) -> None:
        p = workdir / f"qtables-{len(out)}.npz"
        make(p)
        out.append(BadFile("Q-table", case, _error(lambda: load_policy(_policy(), p)), wanted, p))

    def with_backup(p: Path) -> None:  # two saves: the first is kept as FILE.bak
        qtables.save_state(p, _policy().state_dict(), {"seed": 0})
        qtables.save_state(p, _policy().state_dict(), {"seed": 0})

    def truncated(p: Path) -> None:
        with_backup(p)
        p.write_bytes(p.read_bytes()[: len(good_bytes) // 2])

    def flipped(p: Path) -> None:
        with_backup(p)
        data = bytearray(p.read_bytes())
        data[len(data) // 2] ^= 0x01
        p.write_bytes(bytes(data))

    def edited(p: Path) -> None:  # an array changed and the archive rewritten: checksum
        with zipfile.ZipFile(io.BytesIO(good_bytes)) as z:
            members = {n: z.read(n) for n in z.namelist()}
        arr = np.load(io.BytesIO(members["agents/goal/q.npy"]))
        arr[0, 0] += 1.0
        buf = io.BytesIO()
        np.save(buf, arr)
        members["agents/goal/q.npy"] = buf.getvalue()
        with zipfile.ZipFile(p, "w") as z:
            for n, b in members.items():
                z.writestr(n, b)

    def no_header(p: Path) -> None:
        with p.open("wb") as f:
            np.savez(f, q=np.zeros((4, 2)))

    def other_policy(p: Path) -> None:
        state = _policy().state_dict()
        state["agents"]["goal"]["q"] = np.zeros((10, 8))
        qtables.save_state(p, state, {"seed": 0})

    table("cut short by a crash (a backup exists)", truncated, "damaged", "{path}.bak",
          "expected a NumPy .npz archive")  # fmt: skip
    table("one flipped byte", flipped, "damaged", "{path}.bak")
    table("an array edited by hand", edited, "checksum mismatch", "header says")
    table("another program's .npz", no_header, "expected a '__header__' member")
    table("the tables of another configuration", other_policy, "agents.goal",
          "expected")  # fmt: skip
    return out
