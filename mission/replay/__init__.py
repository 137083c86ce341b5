"""Mission log replay, in the order it works: read the log, rebuild the inputs, re-run the
policy, compare.

- read: `tlog` (a damage-tolerant tlog reader), `telemetry` (what a tlog says on its own);
- rebuild: `inputs` (a run directory's record, or a bare tlog with optional inputs);
- re-run: `link` (a companion link whose far end is the log), `policy` (the policy as the
  companion built it), `run` (the companion's own controller over both);
- compare: `verify` (replayed commands and tables against the recorded ones), `whatif`
  (other tables or settings on the recorded sweeps);
- `plots` draws a replay, `settings` holds its numbers (`defaults.toml`).
"""

from mission.replay.run import ReplayError, ReplayResult, replay_path

__all__ = ["ReplayError", "ReplayResult", "replay_path"]
