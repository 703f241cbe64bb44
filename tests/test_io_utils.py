"""Files written atomically, and folders held by one job at a time."""

import subprocess
import sys

import pytest

from ddfho.errors import DdfhoError
from ddfho.io_utils import atomic_path, hold_folder_lock


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "report.json"
    target.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("interrupted")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["report.json"]


def test_a_held_folder_is_refused_to_another_process_and_freed_when_the_holder_ends(tmp_path):
    lock = hold_folder_lock(tmp_path / "run", "training run")
    probe = ("import sys; from ddfho.io_utils import hold_folder_lock; from ddfho.errors import DdfhoError\n"
             "try:\n    hold_folder_lock(sys.argv[1], 'evaluation')\nexcept DdfhoError as e:\n    print(e); sys.exit(1)")
    other = subprocess.run([sys.executable, "-c", probe, str(tmp_path / "run")], capture_output=True, text=True)
    assert other.returncode == 1
    assert other.stdout.count("\n") == 1 and "in use by training run (pid" in other.stdout
    lock.close()  # a crashed holder frees it too: the lock dies with the open file
    assert subprocess.run([sys.executable, "-c", probe, str(tmp_path / "run")]).returncode == 0
    with pytest.raises(DdfhoError, match="in use"):
        with hold_folder_lock(tmp_path / "run", "training run"):
            hold_folder_lock(tmp_path / "run", "evaluation")
