"""What a figure was measured with: the machine, and the code's commit where it is a checkout."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import globaldiff
from globaldiff.utils.machine import code_version, describe_machine, machine_info

PACKAGE = Path(globaldiff.__file__).resolve().parent


def _git(*args: str, cwd: Path) -> str:
    return subprocess.run(
        ["git", *args], cwd=cwd, capture_output=True, text=True, check=True
    ).stdout.strip()


def test_machine_info_names_the_cpu_and_threads():
    info = machine_info()
    assert info["cpu"] and info["torch_threads"] >= 1 and info["cpu_count"] >= 1
    assert info["cpu"] in describe_machine() and "threads" in describe_machine()


@pytest.mark.skipif(shutil.which("git") is None, reason="git is not installed")
def test_the_commit_of_the_checkout_the_package_is_imported_from():
    version = code_version()
    try:
        tracked = _git("ls-files", "--error-unmatch", "__init__.py", cwd=PACKAGE)
    except subprocess.CalledProcessError:
        tracked = None
    if not tracked:  # an installed wheel: no commit to name
        assert version["git_commit"] is None and version["git_dirty"] is None
        return
    assert version["git_commit"] == _git("rev-parse", "HEAD", cwd=PACKAGE)
    assert isinstance(version["git_dirty"], bool)


@pytest.mark.skipif(shutil.which("git") is None, reason="git is not installed")
def test_a_copy_inside_another_repository_names_no_commit(tmp_path):
    """A package copied into some repository's folder (a venv inside a checkout) is not that
    repository's code: its files are not tracked there, so no commit is claimed."""
    _git("init", "-q", cwd=tmp_path)
    copy = tmp_path / "site-packages" / "globaldiff"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    script = (
        "from globaldiff.utils.machine import code_version; v = code_version(); "
        "print(v['git_commit'], v['git_dirty'])"
    )
    done = subprocess.run(
        [sys.executable, "-c", script], cwd=tmp_path, capture_output=True, text=True,
        env={"PYTHONPATH": str(copy.parent), "PATH": "/usr/bin:/bin"}, check=True,
    )  # fmt: skip
    assert done.stdout.split() == ["None", "None"]
