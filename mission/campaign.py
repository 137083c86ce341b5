"""Campaigns: sets A–E × N seeded trials × methods × missions, local processes or Ray.

The unit of parallel work is one trial (all its sets run in order, because the tables carry
over from set to set). A trial's result depends only on (mission, method, campaign seed, trial
index), never on the worker that ran it or the backend, so results are gathered and written in
trial order and a 2-worker or Ray campaign writes the same numbers as a 1-worker one.

Seeds: trial t, set s draw their simulator seed and their policy seed from
`numpy.random.SeedSequence(campaign_seed, spawn_key=(t, s, stream))`. The method is not in the
key, so every method meets the same worlds and starts from the same random table: set A of
`humaq` and of `fresh` are the same run.
"""

from __future__ import annotations

import copy
import functools
import hashlib
import json
import sys
from collections.abc import Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field, replace
from importlib import resources
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

import tomlconf
from mission.runner import RunResult, read_results, write_results

SIM_STREAM, POLICY_STREAM = 0, 1  # SeedSequence streams of one (trial, set)
RESULTS_FILE = "results.jsonl"


class CampaignError(ValueError):
    """Bad campaign input (unknown method or mission, bad counts, bad settings file)."""


# --- settings -----------------------------------------------------------------------------

DEFAULTS = ("mission", "defaults.toml")
OPEN_TABLES = ("core", "humaq")  # the learning core's overrides: its own loader checks them


@functools.cache
def _schema() -> Any:
    return tomlconf.schema_of(tomlconf.packaged(*DEFAULTS), OPEN_TABLES)


def default_settings() -> dict[str, Any]:
    """The parsed mission/defaults.toml."""
    return tomlconf.packaged(*DEFAULTS)


def load_settings(path: Path | None = None) -> dict[str, Any]:
    """Defaults with an optional user file laid on top (the same keys, each of its default's
    type; unknown keys are errors), as plain tables."""
    settings = tomlconf.to_table(tomlconf.load(_schema(), DEFAULTS, path, error=CampaignError))
    confidence = settings["campaign"]["confidence"]
    if not 0.0 < confidence < 1.0:
        raise CampaignError(f"{path}: campaign.confidence: expected 0 < c < 1, got {confidence!r}")
    return settings


# --- seeds and specs ----------------------------------------------------------------------


def derived_seed(campaign_seed: int, trial: int, set_index: int, stream: int) -> int:
    """A 32-bit seed for one (trial, set, stream), independent of the method."""
    seq = np.random.SeedSequence(campaign_seed, spawn_key=(trial, set_index, stream))
    return int(seq.generate_state(1)[0])


@dataclass(frozen=True)
class TrialSpec:
    """Everything a worker needs to run one trial (picklable: goes to processes / Ray)."""

    mission: str
    method: str
    trial: int
    sets: int
    campaign_seed: int
    out_dir: str  # this mission × method's directory; runs go to trial-NNN/set-X/
    method_settings: dict[str, Any] = field(default_factory=dict)
    runner_settings: dict[str, Any] = field(default_factory=dict)
    q_change_tolerance: float = 0.0
    defaults_digest: str = ""  # the packages' default settings this trial ran with (resume)


def run_trial(spec: TrialSpec) -> list[RunResult]:
    """All sets of one trial, in order, carrying the policy state over when the method does.

    Q changes are counted against the tables the policy was created with: set A's initial
    tables for a carried-over method (the paper's cumulative Tables VIII-XII), the set's own
    for a method that starts fresh every set."""
    # imported here: only workers load the simulator and companion stack, not the CLI
    from mission.methods import build_policy, q_pairs
    from mission.metrics import q_change, set_name
    from mission.runner import run_once

    carry = bool(spec.method_settings.get("carry_over", True))
    results: list[RunResult] = []
    policy = None
    for s in range(spec.sets):
        policy_seed = derived_seed(spec.campaign_seed, spec.trial, 0 if carry else s, POLICY_STREAM)
        if policy is None or not carry:
            policy = build_policy(spec.method, spec.method_settings, policy_seed)
        run_dir = Path(spec.out_dir) / f"trial-{spec.trial:03d}" / f"set-{set_name(s)}"
        result = run_once(
            mission=spec.mission,
            method=spec.method,
            policy=policy,
            run_index=s,
            sim_seed=derived_seed(spec.campaign_seed, spec.trial, s, SIM_STREAM),
            policy_seed=policy_seed,
            run_dir=run_dir,
            trial=spec.trial,
            settings=spec.runner_settings,
        )
        pairs = q_pairs(policy)
        tol = spec.q_change_tolerance
        q = {a: q_change(before, now, tol) for a, (before, now) in pairs.items()}
        # Q(battery low, continue), Q(battery low, shut down) of the priority arbiter's Hunger
        hunger = pairs.get("hunger", (None, np.empty(0)))[1]
        low_q = [float(v) for v in hunger[1]] if hunger.shape == (2, 2) else []
        results.append(replace(result, q_changes=q, hunger_low_q=low_q))
    return results


TRIAL_FILE = "trial.json"


def _trial_path(spec: TrialSpec) -> Path:
    return Path(spec.out_dir) / f"trial-{spec.trial:03d}" / TRIAL_FILE


def run_and_keep_trial(spec: TrialSpec) -> tuple[TrialSpec, list[RunResult]]:
    """run_trial, then record the trial's results beside its runs (atomic), so a campaign
    that dies (a crash, a kill, a bad setting met by a later trial) keeps what it finished."""
    results = run_trial(spec)
    path = _trial_path(spec)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps({"spec": asdict(spec), "results": [r.to_json() for r in results]}))
    tmp.replace(path)
    return spec, results


def finished_trial(spec: TrialSpec) -> list[RunResult] | None:
    """The recorded results of `spec` if that very trial (same spec) already finished."""
    path = _trial_path(spec)
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if data.get("spec") != json.loads(json.dumps(asdict(spec))):
        return None
    return [RunResult.from_json(r) for r in data["results"]]


# --- backends -------------------------------------------------------------------------------


Finished = Iterator[tuple[TrialSpec, list[RunResult]]]


def _run_local(specs: Sequence[TrialSpec], workers: int) -> Finished:
    if workers <= 1:
        for spec in specs:
            yield run_and_keep_trial(spec)
        return
    # spawn: workers start clean (no inherited threads, locks or open links)
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
        futures = [pool.submit(run_and_keep_trial, spec) for spec in specs]
        try:
            for fut in as_completed(futures):
                yield fut.result()
        finally:
            for fut in futures:
                fut.cancel()


def _run_ray(specs: Sequence[TrialSpec], address: str | None) -> Finished:
    try:
        import ray
    except ImportError as exc:  # the optional `cluster` extra
        raise CampaignError(
            "--backend ray needs the `cluster` extra: pip install 'humaq-rover[cluster]'"
        ) from exc
    started_here = not ray.is_initialized()
    if started_here:
        ray.init(address=address, include_dashboard=False, log_to_driver=False)
    try:
        task = ray.remote(run_and_keep_trial)
        pending = [task.remote(spec) for spec in specs]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        if started_here:
            ray.shutdown()


# --- campaigns ------------------------------------------------------------------------------


@dataclass(frozen=True)
class CampaignPlan:
    """What to run: missions × methods × trials × sets, and where."""

    missions: tuple[str, ...]
    methods: tuple[str, ...]
    sets: int
    trials: int
    seed: int
    out_dir: Path
    workers: int = 1
    backend: str = "local"
    address: str | None = None
    resume: bool = False  # reuse trials DIR already holds for the very same spec
    settings: dict[str, Any] = field(default_factory=default_settings)

    def validate(self) -> None:
        """Clear errors for bad counts, unknown methods/backends."""
        from mission.methods import METHODS

        for name, value, low in (("sets", self.sets, 1), ("trials", self.trials, 1),
                                 ("workers", self.workers, 1)):  # fmt: skip
            if not isinstance(value, int) or value < low:
                raise CampaignError(f"--{name}: expected an integer >= {low}, got {value!r}")
        unknown = [m for m in self.methods if m not in METHODS]
        if unknown:
            raise CampaignError(
                f"--method: unknown method(s) {unknown}; expected one of {sorted(METHODS)} or 'all'"
            )
        if self.backend not in ("local", "ray"):
            raise CampaignError(f"--backend: expected 'local' or 'ray', got {self.backend!r}")
        if not self.missions:
            raise CampaignError("--mission: expected at least one mission")

    def method_settings(self, method: str) -> dict[str, Any]:
        """[methods.NAME] with the campaign-wide [core] overrides under its own `humaq`."""
        settings = copy.deepcopy(self.settings["methods"].get(method, {}))
        settings["humaq"] = tomlconf.merge(
            self.settings.get("core", {}), settings.get("humaq") or {}
        )
        return settings

    def specs(self) -> list[TrialSpec]:
        return [
            TrialSpec(
                mission=mission,
                method=method,
                trial=t,
                sets=self.sets,
                campaign_seed=self.seed,
                out_dir=str(self.out_dir / _dir_name(mission) / method),
                method_settings=self.method_settings(method),
                runner_settings=copy.deepcopy(self.settings["runner"]),
                q_change_tolerance=float(self.settings["campaign"]["q_change_tolerance"]),
                defaults_digest=defaults_digest(),
            )
            for mission in self.missions
            for method in self.methods
            for t in range(self.trials)
        ]


def defaults_digest() -> str:
    """SHA-256 of the simulator's, companion's and learning core's default settings files and
    the core's presets: a resumed campaign reuses a finished trial only if they have not
    changed since."""
    h = hashlib.sha256()
    for package, name in (("sitl", "defaults.toml"), ("companion", "defaults.toml"),
                          ("companion.humaq", "defaults.toml")):  # fmt: skip
        h.update(resources.files(package).joinpath(name).read_bytes())
    presets = resources.files("companion.humaq").joinpath("presets")
    for preset in sorted(presets.iterdir(), key=lambda p: p.name):
        if preset.name.endswith(".toml"):
            h.update(preset.name.encode() + preset.read_bytes())
    return h.hexdigest()


def _dir_name(mission: str) -> str:
    """A mission file path becomes its stem as a directory name."""
    return Path(mission).stem if mission.endswith(".toml") else mission


def run_campaign(plan: CampaignPlan, progress: bool = True) -> list[RunResult]:
    """Run every trial of the plan, write DIR/<mission>/<method>/results.jsonl, return all."""
    plan.validate()
    for mission in plan.missions:
        _check_mission(mission)
    specs = plan.specs()
    plan.out_dir.mkdir(parents=True, exist_ok=True)
    kept = [(spec, finished_trial(spec) if plan.resume else None) for spec in specs]
    done = [(spec, r) for spec, r in kept if r is not None]
    todo = [spec for spec, r in kept if r is None]
    stream = (
        _run_ray(todo, plan.address) if plan.backend == "ray" else _run_local(todo, plan.workers)
    )
    by_cell: dict[str, list[RunResult]] = {}
    with tqdm(total=len(specs), initial=len(done), desc="trials", unit="trial", file=sys.stderr,
              disable=not progress, dynamic_ncols=True) as bar:  # fmt: skip
        for spec, trial_results in done:
            by_cell.setdefault(spec.out_dir, []).extend(trial_results)
        for spec, trial_results in stream:
            by_cell.setdefault(spec.out_dir, []).extend(trial_results)
            last = trial_results[-1]
            bar.set_postfix_str(f"{last.mission}/{last.method} last set {last.updates} upd")
            bar.update(1)
    for cell_dir, cell in by_cell.items():
        write_results(Path(cell_dir) / RESULTS_FILE, cell)
    collected = [r for cell in by_cell.values() for r in cell]
    return sorted(collected, key=lambda r: (r.mission, r.method, r.trial, r.set_index))


def _check_mission(mission: str) -> None:
    from sitl.missions import MissionError, load_mission

    try:
        load_mission(mission)
    except MissionError as exc:
        raise CampaignError(f"--mission: {exc}") from exc


def load_campaign_results(out_dir: Path) -> list[RunResult]:
    """Every mission × method under DIR: its results.jsonl, or, for a campaign that was
    stopped before writing one, the trials it finished (trial-NNN/trial.json)."""
    results: list[RunResult] = []
    for cell in sorted(p for p in Path(out_dir).glob("*/*") if p.is_dir()):
        if (cell / RESULTS_FILE).is_file():
            results += read_results(cell / RESULTS_FILE)
            continue
        for trial in sorted(cell.glob(f"trial-*/{TRIAL_FILE}")):
            data = json.loads(trial.read_text())
            results += [RunResult.from_json(r) for r in data["results"]]
    if not results:
        raise CampaignError(
            f"{out_dir}: no {RESULTS_FILE} or finished trials under <mission>/<method>/ (run first)"
        )
    return results
