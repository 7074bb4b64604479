import itertools
import os
import pathlib
import subprocess
import time

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[3]
_counter = itertools.count()


def servoloop_bin() -> str:
    return os.environ.get("SERVOLOOP_BIN", str(ROOT / "target" / "release" / "servoloop"))


def remove_prefix_files(prefix: str) -> None:
    for base in (pathlib.Path("/dev/shm"), pathlib.Path("/tmp/iceoryx2")):
        if base.exists():
            for p in base.rglob(f"{prefix}*"):
                if p.is_file():
                    p.unlink(missing_ok=True)
    nodes = pathlib.Path("/tmp/iceoryx2/nodes")
    if nodes.exists():
        for d in nodes.iterdir():
            try:
                d.rmdir()  # only empty node directories
            except OSError:
                pass


@pytest.fixture
def prefix():
    p = f"slpy{os.getpid()}x{next(_counter)}_"
    yield p
    remove_prefix_files(p)


@pytest.fixture
def daemon(prefix):
    proc = subprocess.Popen(
        [servoloop_bin(), "run", "--iceoryx-prefix", prefix, "--summary-interval", "0"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env={**os.environ, "RUST_LOG": "warn"},
    )
    time.sleep(0.2)
    assert proc.poll() is None, proc.stderr.read().decode()
    yield proc
    proc.terminate()
    proc.wait(timeout=10)
