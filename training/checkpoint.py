"""Atomic checkpoint files: written to a temporary file in the same directory, fsync'ed, then renamed, so that a
crash leaves either the previous file or the new one, never a torn one."""
from __future__ import annotations

import os
import pathlib
from typing import Any

import torch


def atomic_save(obj: Any, path: str | pathlib.Path) -> None:
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        torch.save(obj, f)
        f.flush()
        os.fsync(f.fileno())
    tmp.replace(path)


def load_kind(path: str | pathlib.Path, kind: str, what: str, weights_only: bool = True) -> dict:
    """Load a file written by atomic_save and check that it holds a dict of the expected ``kind``; `what` names
    the kind in messages ("Koopman model")."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} not found: {path}")
    blob = torch.load(path, map_location="cpu", weights_only=weights_only)
    found = blob.get("kind") if isinstance(blob, dict) else None
    if found != kind:
        raise ValueError(f"{path} is not a {what} file (kind {found!r}, expected {kind!r})")
    return blob
