import gc
import itertools
import json
import os
import pathlib
import socket
import subprocess
import time

import iceoryx2 as iox2
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[3]
_counter = itertools.count()


def servoloop_bin() -> str:
    return os.environ.get("SERVOLOOP_BIN", str(ROOT / "target" / "release" / "servoloop"))


def _iceoryx2_dirs():
    """Where iceoryx2's own default configuration puts its files: its root path (node and
    service files, the daemon's instance lock) and its node directory. Shared memory
    itself lives where POSIX shm_open puts it on Linux (/dev/shm), not an iceoryx2 setting."""
    g = iox2.config.default().global_cfg
    root = pathlib.Path(g.root_path.to_string())
    nodes = pathlib.Path(g.node_dir.to_string())
    return [pathlib.Path("/dev/shm"), root], nodes


def remove_prefix_files(prefix: str) -> None:
    bases, nodes = _iceoryx2_dirs()
    for base in bases:
        if base.exists():
            for p in base.rglob(f"{prefix}*"):
                if p.is_file():
                    p.unlink(missing_ok=True)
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
    # Clients that sit in reference cycles still hold iceoryx2 nodes on the prefix: free
    # them first, or iceoryx2 finds its files gone when they are collected at exit.
    gc.collect()
    remove_prefix_files(p)


def start(prefix: str, command: str, *extra: str, config=None) -> subprocess.Popen:
    """`servoloop [--config FILE] COMMAND --iceoryx-prefix PREFIX ...` as a child, checked
    to be up."""
    pre = ["--config", str(config)] if config else []
    args = [servoloop_bin(), *pre, command, "--iceoryx-prefix", prefix, *extra]
    if command == "run":
        args += ["--summary-interval", "0"]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            env={**os.environ, "RUST_LOG": "warn"})
    time.sleep(0.2)
    assert proc.poll() is None, proc.stderr.read().decode()
    return proc


def stop(*procs: subprocess.Popen) -> None:
    for proc in procs:
        proc.terminate()
        proc.wait(timeout=10)


@pytest.fixture
def daemon(prefix):
    proc = start(prefix, "run")
    yield proc
    stop(proc)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_adapter(kind: str, prefix: str, port: int, *extra: str, config=None) -> subprocess.Popen:
    """`servoloop egm|rsi` listening on loopback `port` at SCHED_FIFO 70 (a controller's
    co-process), its counts read by `adapter_report`."""
    pre = ["--config", str(config)] if config else []
    proc = subprocess.Popen([servoloop_bin(), *pre, kind, "--iceoryx-prefix", prefix, "--listen",
                             f"127.0.0.1:{port}", "--fifo-priority", "70", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "RUST_LOG": "warn"})
    time.sleep(0.3)
    assert proc.poll() is None, proc.stderr.read()
    return proc


def adapter_report(proc: subprocess.Popen) -> dict:
    """Stops an adapter; its JSON line of counts."""
    proc.terminate()
    out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    return json.loads(out.strip().splitlines()[-1])
