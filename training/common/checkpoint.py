"""Checkpoint files that survive crashes and bad disks.

Writes are atomic: a temporary file in the same directory, fsync'ed, then renamed, so that a crash leaves either
the previous file or the new one, never a torn one. A training checkpoint also keeps its predecessor beside it
(`checkpoint.prev.pt`), so that a file damaged after it was written (a full disk, a copy cut short) costs one
checkpoint interval, not the run. Reads turn torch's low-level errors into a message that names the file and
what to do.
"""
from __future__ import annotations

import glob
import io
import json
import os
import pathlib
import time
import zipfile
from typing import Any, Callable

import torch


class CorruptFileError(ValueError):
    """A file that exists but cannot be read back (truncated, overwritten, not a torch file)."""


def previous_path(path: str | pathlib.Path) -> pathlib.Path:
    """checkpoint.pt -> checkpoint.prev.pt"""
    path = pathlib.Path(path)
    return path.with_name(f"{path.stem}.prev{path.suffix}")


def _written_beside(path: pathlib.Path, write: Callable[[Any], None]) -> pathlib.Path:
    """<path>.<pid>.tmp written by `write(binary file)` and fsync'ed, for a rename onto `path` (a name of this
    process's own: two processes writing one file never share a temporary file; a failed write removes it)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _remove_stale_temporaries(path)
    return tmp


STALE_AFTER_S = 3600.0


def _remove_stale_temporaries(path: pathlib.Path) -> None:
    """Remove what writers of `path` killed mid-write (SIGKILL, power cut) left behind: `<path>.<pid>.tmp` files of
    processes no longer running and older than STALE_AFTER_S (the age guards a writer on another host sharing the
    folder, whose pid means nothing here); a live writer's own file is never touched."""
    for tmp in path.parent.glob(f"{glob.escape(path.name)}.*.tmp"):
        pid = tmp.name[len(path.name) + 1:-len(".tmp")]
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            if time.time() - tmp.stat().st_mtime < STALE_AFTER_S or _running(int(pid)):
                continue
            tmp.unlink()
        except OSError:  # gone meanwhile, or not ours to remove
            pass


def _running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):  # another user's process, or no pid this system could have
        pass
    return True


def atomic_write(path: str | pathlib.Path, write: Callable[[Any], None]) -> None:
    """Write `path` atomically with `write(binary file)` (a kill leaves the old file or the new one, never half of
    one)."""
    path = pathlib.Path(path)
    os.replace(_written_beside(path, write), path)


def atomic_write_json(data: Any, path: str | pathlib.Path, indent: int = 2) -> None:
    """Write `data` as JSON to `path` atomically."""
    atomic_write(path, lambda f: f.write(json.dumps(data, indent=indent).encode()))


def atomic_save(obj: Any, path: str | pathlib.Path, keep_previous: bool = False) -> None:
    """Write `obj` to `path` atomically; with `keep_previous`, the file it replaces becomes previous_path(path)."""
    path = pathlib.Path(path)
    tmp = _written_beside(path, lambda f: torch.save(obj, f))
    if keep_previous and path.exists():
        if intact(path):
            # a crash between the two renames leaves only the previous file, which load_checkpoint falls back to
            os.replace(path, previous_path(path))
        else:  # a damaged file never becomes the backup: the good predecessor stays; the damaged one is set aside
            os.replace(path, path.with_name(path.name + ".corrupt"))
    os.replace(tmp, path)


def intact(file: str | pathlib.Path | bytes) -> bool:
    """Whether a file written by torch.save (a zip archive; a path or its bytes) is whole: its directory readable
    and every member's CRC right. Cheaper than loading it, and enough to tell a truncated or overwritten file."""
    try:
        with zipfile.ZipFile(io.BytesIO(file) if isinstance(file, bytes) else file) as z:
            return z.testzip() is None
    except (zipfile.BadZipFile, OSError, EOFError, ValueError):
        return False


def load_kind(path: str | pathlib.Path, kind: str, what: str, weights_only: bool = True,
              remedy: str = "make it again") -> dict:
    """Load a file written by atomic_save and check that it holds a dict of the expected ``kind``; `what` names
    the kind in messages ("Koopman model"), `remedy` says what to do if the file is unreadable."""
    path = pathlib.Path(path)
    if path.is_dir():  # a run's folder given for one of its files
        inside = [path / n for n in ("selected.pt", "model.pt", "checkpoint.pt") if (path / n).is_file()]
        hint = f"; did you mean {inside[0]}?" if inside else ""
        raise FileNotFoundError(f"{path} is a folder, not a {what} file{hint}")
    if not path.is_file():
        raise FileNotFoundError(f"{what} not found: {path}")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=weights_only)
    except Exception as e:  # torch reports a torn zip archive, a stray pickle, an empty file in many ways
        reason = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise CorruptFileError(f"{path} ({what}, {path.stat().st_size} bytes) cannot be read: it is truncated "
                               f"or corrupt ({_shorten(reason)}); {remedy}") from None
    found = blob.get("kind") if isinstance(blob, dict) else None
    if found != kind:
        raise ValueError(f"{path} is not a {what} file (kind {found!r}, expected {kind!r})")
    return blob


def has_checkpoint(path: str | pathlib.Path) -> bool:
    """Whether a run can resume from `path` or its predecessor."""
    return pathlib.Path(path).is_file() or previous_path(path).is_file()


def load_checkpoint(path: str | pathlib.Path, kind: str, what: str, log: Callable[[str], None] = print) -> dict:
    """A training checkpoint: `path`, or its predecessor (saying so) where `path` is missing or unreadable."""
    path, prev = pathlib.Path(path), previous_path(path)
    try:
        return load_kind(path, kind, what, weights_only=False)
    except (FileNotFoundError, CorruptFileError) as e:
        if not prev.is_file():
            if isinstance(e, CorruptFileError):
                raise CorruptFileError(f"{e}; there is no previous checkpoint ({prev.name}) to fall back to: "
                                       f"start the run again under a new name") from None
            raise
        problem = "is missing" if isinstance(e, FileNotFoundError) else "cannot be read (truncated or corrupt)"
        try:
            blob = load_kind(prev, kind, what, weights_only=False)
        except CorruptFileError as e2:
            raise CorruptFileError(f"{path} {problem}, and its predecessor cannot be read either: {e2}; start the "
                                   "run again under a new name") from None
        log(f"warning: {path} {problem}; resuming from the previous checkpoint {prev.name} instead "
            f"(one checkpoint interval of work is repeated)")
        return blob


def _shorten(text: str, limit: int = 120) -> str:
    """`text` cut at a word boundary, with an ellipsis, if longer than `limit`."""
    if len(text) <= limit:
        return text
    return text[:limit].rsplit(" ", 1)[0].rstrip(",;:") + " ..."
