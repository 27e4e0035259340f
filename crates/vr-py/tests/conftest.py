"""Shared fixtures: the repository root, and the `vrd` binary the package is checked against."""

import json
import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]


def _vrd_path():
    env = os.environ.get("VRD")
    if env:
        return Path(env)
    for profile in ("release", "debug"):
        p = ROOT / "target" / profile / "vrd"
        if p.exists():
            return p
    return None


@pytest.fixture(scope="session")
def root():
    return ROOT


@pytest.fixture(scope="session")
def vrd():
    """Run `vrd ARGS` from the repository root: (exit code, parsed stdout JSON or None, stderr)."""
    exe = _vrd_path()
    if exe is None:
        pytest.fail("no vrd binary: build it (cargo build --release --bin vrd) or set VRD=/path/to/vrd")

    def run(*args):
        p = subprocess.run([str(exe), *map(str, args)], cwd=ROOT, capture_output=True, text=True)
        out = json.loads(p.stdout) if p.returncode == 0 and p.stdout.strip().startswith("{") else None
        return p.returncode, out, p.stderr

    return run


@pytest.fixture(autouse=True)
def _at_root(monkeypatch):
    """Every test runs from the repository root, so that relative paths name the same files for
    the package and for `vrd`."""
    monkeypatch.chdir(ROOT)


def without_seconds(d):
    """A result without its wall times (`seconds`), the one key two identical runs differ in."""
    if isinstance(d, dict):
        return {k: without_seconds(v) for k, v in d.items() if k != "seconds"}
    if isinstance(d, list):
        return [without_seconds(v) for v in d]
    return d


def vrd_message(stderr):
    """The error `vrd` printed (its last `error: ` line, without the prefix)."""
    lines = [line for line in stderr.splitlines() if line.startswith("error: ")]
    assert lines, stderr
    return lines[-1][len("error: "):]
