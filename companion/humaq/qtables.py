"""Q-table files: atomic, versioned, checksummed storage of a policy's state.

The one module of the HuMAQ core that does I/O. A file is a NumPy `.npz` archive: every array
of the (nested) state dict is one member, stored raw so floats come back bit for bit; the
member `__header__` holds JSON with the format name and version, the caller's metadata, the
non-array leaves, each array's dtype and shape, and a SHA-256 over all of it.

Saving survives SIGKILL at any instant: the new version is written to a temporary file in the
same directory, fsync'ed, renamed over the old one with `os.replace` (atomic on POSIX) and the
directory fsync'ed, so a reader sees the old file or the new one, never a mix. Before that the
old version, if it verifies, is copied (the same way) to `FILE.bak`. One writer per file.

Loading never falls back silently: a missing file raises `QTableMissingError` (the caller
starts a seeded random table), a damaged or mismatching one `QTableDamagedError` /
`QTableSchemaError`, whose message names the file, what was expected, what was seen and the
backup to fall back on.
"""

from __future__ import annotations

import contextlib
import glob
import hashlib
import json
import os
import shutil
import tempfile
import time
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

FORMAT = "humaq-qtables"
VERSION = 1
HEADER_MEMBER = "__header__"
BACKUP_SUFFIX = ".bak"
_SEP = "/"  # nested keys -> member names "agents/goal/q"
FILE_MODE = 0o644


class QTableError(Exception):
    """A Q-table file cannot be used; the message says which, why and what to do."""


class QTableMissingError(QTableError, FileNotFoundError):
    """The file does not exist (the caller may start a fresh seeded table)."""


class QTableDamagedError(QTableError):
    """The file exists but is unreadable, truncated or fails its checksum."""


class QTableSchemaError(QTableError):
    """The file is intact but of another format or version."""


def backup_path(path: str | os.PathLike[str]) -> Path:
    """Where the previous version of `path` is kept."""
    p = Path(path)
    return p.with_name(p.name + BACKUP_SUFFIX)


def save_state(
    path: str | os.PathLike[str], state: dict[str, Any], meta: dict[str, Any] | None = None
) -> None:
    """Atomically replace `path` with `state` (nested dict of arrays and JSON scalars) and
    `meta` (JSON-serialisable, e.g. seed and run); the previous version goes to FILE.bak."""
    path = Path(path)
    if not path.parent.is_dir():
        raise QTableError(f"{path}: cannot save Q-tables, directory {path.parent} does not exist")
    arrays, tree = _flatten(state)
    header = {
        "format": FORMAT,
        "version": VERSION,
        "saved_at_unix": time.time(),
        "meta": _json_clean(meta or {}, "meta"),
        "tree": tree,
        "arrays": {name: _array_spec(a) for name, a in sorted(arrays.items())},
    }
    header["sha256"] = _digest(header, arrays)
    _remove_stale_temps(path)
    if path.exists() and _verifies(path):
        _atomic_write(backup_path(path), lambda f: _copy_into(path, f))
    members = {name: np.ascontiguousarray(a) for name, a in arrays.items()}
    members[HEADER_MEMBER] = np.array(json.dumps(header, sort_keys=True))
    # (numpy's stub types **kwds as savez's bool allow_pickle)
    _atomic_write(path, lambda f: np.savez(f, **members))  # type: ignore[arg-type]


def load_state(path: str | os.PathLike[str]) -> tuple[dict[str, Any], dict[str, Any]]:
    """(state, meta) from a file written by `save_state`, verified; see the module errors."""
    path = Path(path)
    if not path.exists():
        raise QTableMissingError(f"{path}: no Q-table file")
    try:
        with np.load(path, allow_pickle=False) as archive:
            names = set(archive.files)
            if HEADER_MEMBER not in names:
                raise _damaged(path, f"expected a {HEADER_MEMBER!r} member, found {sorted(names)}")
            header_text = str(archive[HEADER_MEMBER][()])
            arrays = {name: archive[name] for name in names - {HEADER_MEMBER}}
    except QTableError:
        raise
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, KeyError) as exc:
        raise _damaged(path, f"expected a NumPy .npz archive, could not read it ({exc})") from None
    try:
        header = json.loads(header_text)
    except json.JSONDecodeError as exc:
        raise _damaged(path, f"header is not valid JSON ({exc})") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        seen = header.get("format") if isinstance(header, dict) else type(header).__name__
        raise QTableSchemaError(
            f"{path}: expected format {FORMAT!r}, got {seen!r}{_backup_hint(path)}"
        )
    if header.get("version") != VERSION:
        raise QTableSchemaError(
            f"{path}: expected {FORMAT} version {VERSION}, got version "
            f"{header.get('version')!r}{_backup_hint(path)}"
        )
    specs = header.get("arrays", {})
    if set(specs) != set(arrays):
        raise _damaged(path, f"expected arrays {sorted(specs)}, found {sorted(arrays)}")
    for name, spec in specs.items():
        if _array_spec(arrays[name]) != spec:
            raise _damaged(
                path, f"array {name!r}: expected {spec}, found {_array_spec(arrays[name])}"
            )
    expected = header.get("sha256")
    seen = _digest({k: v for k, v in header.items() if k != "sha256"}, arrays)
    if expected != seen:
        raise _damaged(path, f"checksum mismatch: header says {expected}, content gives {seen}")
    return _unflatten(header["tree"], arrays), header["meta"]


def read_header(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The verified header of a Q-table file (format, version, saved time, meta, arrays)."""
    load_state(path)
    with np.load(Path(path), allow_pickle=False) as archive:
        return json.loads(str(archive[HEADER_MEMBER][()]))


# --- internals ---------------------------------------------------------------------------


def _atomic_write(path: Path, write: Any) -> None:
    fd, tmp_name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    tmp = Path(tmp_name)
    try:
        os.fchmod(fd, FILE_MODE)  # mkstemp makes 0600; tables are not secrets
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise
    _fsync_dir(path.parent)


def _copy_into(source: Path, target: Any) -> None:
    with source.open("rb") as f:
        shutil.copyfileobj(f, target)


def _fsync_dir(directory: Path) -> None:
    fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _remove_stale_temps(path: Path) -> None:
    """Temp files left by a writer killed mid-save (one writer per file is assumed)."""
    for name in (path.name, backup_path(path).name):
        for stale in path.parent.glob(f".{glob.escape(name)}.*.tmp"):
            with contextlib.suppress(FileNotFoundError):
                stale.unlink()


def _verifies(path: Path) -> bool:
    try:
        load_state(path)
    except QTableError:
        return False
    return True


def _damaged(path: Path, what: str) -> QTableDamagedError:
    return QTableDamagedError(f"{path}: damaged Q-table file: {what}{_backup_hint(path)}")


def _backup_hint(path: Path) -> str:
    backup = backup_path(path)
    if backup.exists() and backup != path:
        return (
            f". The previous version is kept in {backup}: inspect it with "
            f"`humaq qtable show {backup}` and copy it over {path} to continue from it"
        )
    return ". No backup exists; delete the file to start from a fresh seeded table"


def _array_spec(array: np.ndarray) -> dict[str, Any]:
    return {"dtype": array.dtype.str, "shape": list(array.shape)}


def _digest(header: dict[str, Any], arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256(json.dumps(header, sort_keys=True).encode())
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(name.encode() + b"\0" + a.dtype.str.encode() + repr(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _flatten(state: dict[str, Any]) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Arrays -> members by path; everything else stays in a JSON tree with array markers."""
    arrays: dict[str, np.ndarray] = {}

    def walk(node: Any, prefix: str) -> Any:
        if isinstance(node, dict):
            out = {}
            for key, value in node.items():
                if not isinstance(key, str) or not key or _SEP in key or key.startswith("__"):
                    raise ValueError(
                        f"state key {prefix + str(key)!r}: expected a non-empty string without "
                        f"{_SEP!r}, not starting with '__'"
                    )
                out[key] = walk(value, f"{prefix}{key}{_SEP}")
            return out
        if isinstance(node, np.ndarray):
            if node.dtype.hasobject:
                raise ValueError(f"state array {prefix[:-1]!r}: object arrays cannot be stored")
            arrays[prefix[:-1]] = node
            return {"__array__": prefix[:-1]}
        return _json_clean(node, prefix[:-1] or "state")

    if not isinstance(state, dict):
        raise ValueError(f"state: expected a dict, got {type(state).__name__}")
    return arrays, walk(state, "")


def _unflatten(tree: Any, arrays: dict[str, np.ndarray]) -> Any:
    if isinstance(tree, dict):
        if set(tree) == {"__array__"}:
            return np.array(arrays[tree["__array__"]])
        return {key: _unflatten(value, arrays) for key, value in tree.items()}
    return tree


def _json_clean(value: Any, where: str) -> Any:
    """JSON-safe copy (NumPy scalars -> Python); anything else is a clear error."""
    if isinstance(value, np.generic):
        value = value.item()
    if value is None or isinstance(value, bool | int | float | str):
        return value
    if isinstance(value, list | tuple):
        return [_json_clean(v, f"{where}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, dict):
        return {str(k): _json_clean(v, f"{where}.{k}") for k, v in value.items()}
    raise ValueError(f"{where}: cannot store a {type(value).__name__} (expected JSON data)")
