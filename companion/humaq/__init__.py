"""The HuMAQ learning core: pure and synchronous (no I/O except Q-table storage).

Modules, each with one job:
- `config`    typed configuration; defaults in `defaults.toml`; `load_humaq_config(overrides)`
- `states`    the agents' state encodings and the repetition percept (`perceive`)
- `agents`    Q tables with visit counts, Watkins/Sarsa updates, action selection, rewards
- `arbiters`  `Arbiter` interface: `priority` (the paper's Modifier), `sum_q`, `w_learning`
- `learner`   `HuMAQ`, the `types.Policy` the controller runs; `describe(decision)`
- `qtables`   atomic, versioned, checksummed files: `save_state` / `load_state`
- `tablediff` entries increased / decreased against an earlier state (paper Tables VIII-XII)

Typical use (controller):

    policy = HuMAQ(load_humaq_config(user_table), numpy.random.default_rng(seed))
    try:
        policy.load_state_dict(load_state(path)[0])
    except QTableMissingError:
        pass                                  # first run: the seeded random table
    policy.begin_run(run_index)
    decision = policy.decide(obs)             # act, sweep again, then
    record = policy.learn(next_obs, reached_goal)
    policy.end_run(); save_state(path, policy.state_dict(), {"seed": seed})
"""

from companion.humaq.arbiters import ARBITERS, Arbiter, make_arbiter
from companion.humaq.config import HumaqConfig, HumaqConfigError, load_humaq_config
from companion.humaq.learner import HuMAQ, PolicyStateError, describe, describe_update
from companion.humaq.qtables import (
    QTableDamagedError,
    QTableError,
    QTableMissingError,
    QTableSchemaError,
    load_state,
    save_state,
)
from companion.humaq.tablediff import TableChange, table_changes

__all__ = [
    "ARBITERS",
    "Arbiter",
    "HuMAQ",
    "HumaqConfig",
    "HumaqConfigError",
    "PolicyStateError",
    "QTableDamagedError",
    "QTableError",
    "QTableMissingError",
    "QTableSchemaError",
    "TableChange",
    "describe",
    "describe_update",
    "load_humaq_config",
    "load_state",
    "make_arbiter",
    "save_state",
    "table_changes",
]
