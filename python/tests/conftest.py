import os
import pathlib
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def cli():
    """Run the `pursuit` command line (built by `cargo build --release`, or $PURSUIT_BIN)."""
    exe = os.environ.get("PURSUIT_BIN", str(ROOT / "target" / "release" / "pursuit"))
    if not pathlib.Path(exe).exists():
        subprocess.run(["cargo", "build", "--release", "--quiet"], cwd=ROOT, check=True)

    def call(*args, check=True):
        p = subprocess.run([exe, *map(str, args)], capture_output=True, text=True)
        if check and p.returncode != 0:
            raise AssertionError(f"pursuit {' '.join(map(str, args))}: {p.stderr}")
        return p

    return call


@pytest.fixture(scope="session")
def root():
    return ROOT
