import pytest

from polaris_cli.errors import ParameterError
from polaris_cli.executor import make_executor


def _square(x: int) -> int:
    return x * x


@pytest.mark.parametrize("workers", [1, 2])
def test_executors_return_every_result_with_its_index(workers: int) -> None:
    items = list(range(23))
    got = dict(make_executor(workers).imap(_square, items))
    assert got == {i: i * i for i in items}


def test_bad_worker_count() -> None:
    with pytest.raises(ParameterError, match="--workers 0"):
        make_executor(0)


def test_worker_count_is_capped_at_the_cores() -> None:
    import os

    cores = os.cpu_count() or 1
    with pytest.warns(UserWarning, match=f"has {cores} cores; using {cores}"):
        ex = make_executor(cores + 7)
    assert ex.workers == cores


def test_workers_die_with_their_parent(tmp_path) -> None:  # noqa: ANN001
    """A parent killed outright (SIGKILL, as a timeout does) leaves no pool behind."""
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    if not Path("/proc").exists():
        pytest.skip("needs Linux /proc")
    script = (
        "import time\n"
        "from polaris_cli.executor import ProcessExecutor\n"
        "for _ in ProcessExecutor(2).imap(time.sleep, [60.0] * 4):\n"
        "    pass\n")
    parent = subprocess.Popen([sys.executable, "-c", script])
    kids_file = Path(f"/proc/{parent.pid}/task/{parent.pid}/children")
    kids: list[int] = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < 30 and len(kids) < 2:
        time.sleep(0.1)
        kids = [int(k) for k in kids_file.read_text().split()] if kids_file.exists() else []
    assert len(kids) >= 2, "the pool did not start"
    os.kill(parent.pid, signal.SIGKILL)
    parent.wait(timeout=10)
    t0 = time.monotonic()
    alive = kids
    while alive and time.monotonic() - t0 < 10:
        time.sleep(0.1)
        alive = [k for k in kids if Path(f"/proc/{k}").exists()
                 and "Z" not in Path(f"/proc/{k}/stat").read_text().split()[2]]
    assert not alive, f"orphaned workers {alive}"
