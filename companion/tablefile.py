"""A Q-table file checked before numpy reads it, with a message for the reader's purpose.

A truncated or foreign file is not a zip archive; handed to numpy it reports pickled data and
advises `allow_pickle`, which is never the fix. This names the file, says what was expected
and what was found, and advises by purpose: the companion's own table carried between runs
(restore the backup or start fresh), or a table only read (give another file; never delete).
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Any

from companion.humaq.qtables import QTableDamagedError, QTableError, backup_path, load_state

# how the core loader's messages end: its advice for the companion's own table
_CORE_ADVICE = (". No backup exists", ". The previous version is kept")
READ_ONLY_ADVICE = (
    "Give a file the companion wrote: its --qtables file, or a run directory's "
    "qtables_initial.npz / qtables_final.npz"
)


def check_table_archive(path: Path, *, carried: bool) -> None:
    """Raise QTableDamagedError unless `path` is at least a zip archive (what .npz is).

    `carried`: the file is the run's own table (`--qtables` of `humaq companion`); False for
    files only read (`qtable show`, replay's tables)."""
    if not path.is_file() or zipfile.is_zipfile(path):
        return  # missing files and intact archives are the loader's to judge
    raise QTableDamagedError(
        f"{path}: damaged or not a Q-table file: expected a NumPy .npz archive (a zip file) "
        f"as the companion writes, found {path.stat().st_size} bytes that are not one "
        f"(truncated, or another file). {_carried_advice(path) if carried else READ_ONLY_ADVICE}"
    )


def load_read_only(path: Path) -> dict[str, Any]:
    """The policy state in a table file that is only read. A QTableError's message ends with
    the advice for this purpose, not the core's for the carried table (restore or delete)."""
    check_table_archive(path, carried=False)
    try:
        return load_state(path)[0]
    except QTableError as exc:
        message = str(exc)
        for start in _CORE_ADVICE:
            message = message.split(start, 1)[0]
        raise type(exc)(f"{message}. {READ_ONLY_ADVICE}") from None


def _carried_advice(path: Path) -> str:
    backup = backup_path(path)
    if backup.is_file():
        return (
            f"The previous version is kept in {backup}: check it with `humaq qtable show "
            f"{backup}` and copy it over {path} to continue from it"
        )
    return (
        f"No previous version ({backup}) exists: move {path} aside to start from a fresh "
        "seeded table (what it held is lost)"
    )
