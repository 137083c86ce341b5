"""A Q-table file checked before numpy reads it, with a message for the reader's purpose.

A truncated or foreign file is not a zip archive; handed to numpy it reports pickled data and
advises `allow_pickle`, which is never the fix. This names the file, says what was expected
and what was found, and advises by purpose: the companion's own table carried between runs
(restore the backup or start fresh), or a table only read (give another file; never delete).
"""

from __future__ import annotations

import zipfile
from pathlib import Path

from companion.humaq.qtables import QTableDamagedError, backup_path


def check_table_archive(path: Path, *, carried: bool) -> None:
    """Raise QTableDamagedError unless `path` is at least a zip archive (what .npz is).

    `carried`: the file is the run's own table (`--qtables` of `humaq companion`); False for
    files only read (`qtable show`, replay's tables)."""
    if not path.is_file() or zipfile.is_zipfile(path):
        return  # missing files and intact archives are the loader's to judge
    size = path.stat().st_size
    what = (
        f"{path}: damaged or not a Q-table file: expected a NumPy .npz archive (a zip file) "
        f"as the companion writes, found {size} bytes that are not one (truncated, or another "
        "file)"
    )
    raise QTableDamagedError(f"{what}. {advice(path, carried=carried)}")


# how the core loader's messages end: its advice for the companion's own table
_CORE_ADVICE = (". No backup exists", ". The previous version is kept")


def read_only_message(message: str, path: Path) -> str:
    """A loader error for a file that is only read: the core's advice for the carried table
    (restore or delete it) replaced by the advice for this purpose."""
    for start in _CORE_ADVICE:
        at = message.find(start)
        if at >= 0:
            message = message[:at]
            break
    return f"{message}. {advice(path, carried=False)}"


def advice(path: Path, *, carried: bool) -> str:
    """What to do about an unusable table file."""
    if not carried:
        return (
            "Give a file the companion wrote: its --qtables file, or a run directory's "
            "qtables_initial.npz / qtables_final.npz"
        )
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
