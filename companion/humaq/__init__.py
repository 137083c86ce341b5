"""The HuMAQ learning core: pure and synchronous (no I/O except Q-table storage).

Build a policy with `HuMAQ(load_humaq_config(overrides), numpy.random.default_rng(seed))`;
store its state with `qtables.save_state` / `qtables.load_state`.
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
