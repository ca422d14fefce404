"""Checkpoint files: atomic writes that keep the previous checkpoint, clear errors for unreadable files, and the
fall-back of a resume to the previous checkpoint."""
import pytest
import torch

from training.common.checkpoint import (
    CorruptFileError,
    atomic_save,
    has_checkpoint,
    load_checkpoint,
    load_kind,
    previous_path,
)
from training.models.koopman import KoopmanModel


def damage(path, how):
    data = path.read_bytes()
    path.write_bytes({"truncated": data[: len(data) // 2], "empty": b"", "garbage": b"not a torch file" * 8}[how])


def test_keep_previous_moves_the_replaced_file_aside(tmp_path):
    path = tmp_path / "checkpoint.pt"
    atomic_save({"kind": "k", "step": 1}, path, keep_previous=True)
    assert not previous_path(path).exists()  # nothing to keep yet
    atomic_save({"kind": "k", "step": 2}, path, keep_previous=True)
    assert previous_path(path).name == "checkpoint.prev.pt"
    assert load_kind(path, "k", "test")["step"] == 2 and load_kind(previous_path(path), "k", "test")["step"] == 1
    assert not list(tmp_path.glob("*.tmp"))


@pytest.mark.parametrize("how", ["truncated", "empty", "garbage"])
def test_an_unreadable_file_gets_an_error_that_names_it(tmp_path, how):
    path = tmp_path / "selected.pt"
    KoopmanModel().save(path)
    damage(path, how)
    with pytest.raises(CorruptFileError, match=r"selected\.pt \(Koopman model, \d+ bytes\) cannot be read: it is "
                                               r"truncated or corrupt .*make it again"):
        KoopmanModel.load(path)


def test_resume_falls_back_to_the_previous_checkpoint_and_says_so(tmp_path):
    path = tmp_path / "checkpoint.pt"
    for step in (1, 2):
        atomic_save({"kind": "k", "step": step}, path, keep_previous=True)
    damage(path, "truncated")
    said = []
    assert load_checkpoint(path, "k", "test checkpoint", said.append)["step"] == 1
    assert "checkpoint.pt cannot be read" in said[0] and "checkpoint.prev.pt" in said[0]
    # a crash between the two renames of atomic_save leaves only the previous file
    path.unlink()
    assert has_checkpoint(path)
    assert load_checkpoint(path, "k", "test checkpoint", said.append)["step"] == 1 and "is missing" in said[1]


def test_no_usable_checkpoint_is_an_error_that_says_what_to_do(tmp_path):
    path = tmp_path / "checkpoint.pt"
    atomic_save({"kind": "k"}, path, keep_previous=True)
    damage(path, "truncated")
    with pytest.raises(CorruptFileError, match="no previous checkpoint .* start the run again"):
        load_checkpoint(path, "k", "test checkpoint")
    atomic_save({"kind": "k"}, previous_path(path))
    damage(previous_path(path), "garbage")
    with pytest.raises(CorruptFileError, match="its predecessor cannot be read either"):
        load_checkpoint(path, "k", "test checkpoint")
    with pytest.raises(FileNotFoundError):
        load_checkpoint(tmp_path / "none.pt", "k", "test checkpoint")
    torch.save({"kind": "other"}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not a test checkpoint file"):
        load_checkpoint(tmp_path / "other.pt", "k", "test checkpoint")


@pytest.mark.parametrize("how", ["truncated", "empty", "garbage"])
def test_a_damaged_checkpoint_never_becomes_the_backup(tmp_path, how):
    """Resume from the backup after damage, save: the backup is still the good file it was (issue 42, 2)."""
    path = tmp_path / "checkpoint.pt"
    for step in (1, 2):
        atomic_save({"kind": "k", "step": step, "weights": torch.arange(1000.0)}, path, keep_previous=True)
    damage(path, how)
    assert load_checkpoint(path, "k", "test checkpoint", lambda _: None)["step"] == 1
    atomic_save({"kind": "k", "step": 2}, path, keep_previous=True)  # the resumed run's next save
    assert load_kind(previous_path(path), "k", "test")["step"] == 1
    assert load_kind(path, "k", "test")["step"] == 2
    assert (tmp_path / "checkpoint.pt.corrupt").is_file()  # set aside, not deleted


def test_a_write_removes_what_killed_writers_left_behind(tmp_path):
    import os
    import subprocess
    import sys

    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead = int(gone.stdout)  # a process that has exited
    path = tmp_path / "checkpoint.pt"
    old = tmp_path / f"checkpoint.pt.{dead}.tmp"          # a SIGKILLed writer's, an hour old: removed
    recent = tmp_path / f"checkpoint.pt.{dead + 1}.tmp"   # too recent to judge (another host's writer?): kept
    alive = tmp_path / f"checkpoint.pt.{os.getppid()}.tmp"  # a running process's: kept
    other = tmp_path / "selected.pt.123.tmp"              # another file's: not this write's business
    for f in (old, recent, alive, other):
        f.write_bytes(b"partial")
    for f in (old, alive, other):
        os.utime(f, (0, 0))
    atomic_save({"kind": "k", "step": 1}, path)
    assert not old.exists() and recent.exists() and alive.exists() and other.exists()
    assert load_kind(path, "k", "test")["step"] == 1
