import pytest

from polaris_cli.errors import ParameterError
from polaris_cli.executor import make_executor


def _square(x: int) -> int:
    return x * x


@pytest.mark.parametrize("workers", [1, 2])
def test_executors_return_every_result_with_its_index(workers: int) -> None:
    items = list(range(23))
    with make_executor(workers) as ex:
        got = dict(ex.imap(_square, items))
        again = dict(ex.imap(_square, items[:5]))  # the same workers serve a second call
    assert got == {i: i * i for i in items}
    assert again == {i: i * i for i in items[:5]}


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


def test_unknown_executor_names_the_choices() -> None:
    from polaris_cli.errors import UnknownNameError

    with pytest.raises(UnknownNameError, match=r"unknown executor 'dask'.*local.*ray"):
        make_executor(2, "dask")


def test_address_needs_ray() -> None:
    with pytest.raises(ParameterError, match="--address .* only with --executor ray"):
        make_executor(2, "local", "10.0.0.1:6379")


def test_executor_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    from polaris_cli.errors import UnknownNameError

    monkeypatch.setenv("POLARIS_EXECUTOR", "nonesuch")
    with pytest.raises(UnknownNameError, match="unknown executor 'nonesuch'"):
        make_executor(1)


def test_ray_absent_is_one_line_with_the_fix(monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(ParameterError, match=r"ray is not installed; pip install 'polaris\[ray\]'"):
        make_executor(2, "ray")


def test_ray_address_that_nobody_answers_is_refused_at_once() -> None:
    import socket

    pytest.importorskip("ray", reason="ray is not installed: pip install 'polaris[ray]'")
    with socket.socket() as s:  # a port that was free a moment ago
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(ParameterError, match=f"127.0.0.1:{port}: nothing answers there"):
        make_executor(2, "ray", f"127.0.0.1:{port}")


def _records(folder) -> list[dict]:  # noqa: ANN001
    import json

    rows = [json.loads(line) for line in (folder / "eval.jsonl").read_text().splitlines()]
    for r in rows:
        r.pop("replay")  # `polaris push --replay FOLDER/eval.jsonl:i` names the folder
    return rows


def test_ray_gives_the_local_pools_outcomes(tmp_path, monkeypatch: pytest.MonkeyPatch) -> None:  # noqa: ANN001
    """A local Ray instance: every trial's record is the process pool's, byte for byte
    (seeds travel with the trials), batched tasks included."""
    pytest.importorskip("ray", reason="ray is not installed: pip install 'polaris[ray]'")
    from polaris_cli.commands.eval import run_eval
    from polaris_cli.executor import RayExecutor

    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    kw = dict(strategies=["open_loop", "dcm_step"], surfaces=["concrete"], pushes=1, seed=3,
              workers=2, backend="fake", quiet=True)
    run_eval(out=tmp_path / "local", **kw)
    # (a builtin: Ray's workers cannot import this test module)
    with RayExecutor(2, task_s=0.0) as ex:  # task_s 0: one trial per task
        assert ex.workers == 2
        assert dict(ex.imap(str, list(range(9)))) == {i: str(i) for i in range(9)}
        ex.task_s = 60.0  # after the first tasks report: 64 trials per task
        assert ex._batch(0.01) == 64
        assert dict(ex.imap(str, list(range(150)))) == {i: str(i) for i in range(150)}
        # the command joins the running instance (and leaves it to its owner)
        run_eval(out=tmp_path / "ray", executor_kind="ray", **kw)
        import ray

        assert ray.is_initialized()
    assert not ray.is_initialized()
    assert _records(tmp_path / "ray") == _records(tmp_path / "local")
