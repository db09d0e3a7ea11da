"""Fixtures of the rsm_sweeps tests: the release binary, and an environment in which Ray
keeps every file inside the test's temporary folder."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
DATA = Path(__file__).resolve().parent / "data"


@pytest.fixture(scope="session")
def binary() -> str:
    """target/release/rsm-hil (the test command builds it before these tests run); it must
    have the `sweep` command."""
    path = REPO / "target/release/rsm-hil"
    assert path.is_file(), f"{path} missing: run `cargo build --release --bin rsm-hil`"
    probe = subprocess.run([str(path), "sweep", "--help"], capture_output=True, text=True)
    assert probe.returncode == 0, f"{path} has no `sweep` command: {probe.stderr.strip()}"
    return str(path)


@pytest.fixture
def ray_env(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    """Environment and folders for a `python -m rsm_sweeps` child process with a local Ray
    cluster: HOME is a fresh folder (so a file Ray would leave in the user's home shows up
    there), usage statistics off, the Ray session folder short (Unix socket paths are
    limited to 107 bytes) and inside pytest's temporary folder."""
    root = tmp_path_factory.mktemp("ray")
    home = root / "home"
    home.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith("RAY_")}
    env.update(
        HOME=str(home),
        RAY_USAGE_STATS_ENABLED="0",
        TMPDIR=str(root),  # also where Ray Tune's scratch and Python's tempfile go
        PYTHONPATH=str(REPO / "sweeps"),
    )
    return {"env": env, "home": home, "temp": root / "s", "root": root}


def rsm_sweeps(args: list[str], env: dict[str, str], timeout: float = 300) -> subprocess.CompletedProcess:
    """Runs `python -m rsm_sweeps ARGS` with this interpreter."""
    return subprocess.run(
        [sys.executable, "-m", "rsm_sweeps", *args],
        capture_output=True, text=True, env=env, cwd=REPO, timeout=timeout,
    )


def home_files(home: Path) -> list[str]:
    """Everything below `home`, relative, sorted."""
    return sorted(str(p.relative_to(home)) for p in home.rglob("*"))
