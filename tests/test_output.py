"""Files the tool writes: atomic, and readable like any other file."""

import os
from pathlib import Path

import pytest

from polaris_cli.output import write_atomic


def test_write_atomic_replaces_whole_file_with_normal_permissions(tmp_path: Path) -> None:
    target = tmp_path / "sub" / "f.json"
    write_atomic(target, "one")
    write_atomic(target, b"two")
    assert target.read_text() == "two"
    umask = os.umask(0)
    os.umask(umask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~umask
    assert [p.name for p in target.parent.iterdir()] == ["f.json"]  # no temp files left


@pytest.mark.parametrize("args", [
    ["eval", "--out", "{file}"],
    ["eval", "--out", "{file}/sub", "--pushes", "1"],
    ["eval", "--out", "/sys/polaris-test"],
    ["train", "--out", "{file}"],
    ["tune-cmp", "--out", "{dir}"],
    ["calibrate-imu", "--out", "{file}/x.json"],
    ["calibrate-imu", "--plot", "{file}"],
    ["push", "--video", "{file}/v.gif"],
])
def test_unwritable_out_exits_2_before_any_work(tmp_path: Path, args: list[str]) -> None:
    from polaris_cli.testing import run_cli

    afile = tmp_path / "afile"
    afile.write_text("keep me")
    argv = [a.format(file=afile, dir=tmp_path) for a in args]
    before = sorted(p.name for p in tmp_path.iterdir())
    out = run_cli(*argv, "--backend", "fake") if argv[0] in ("eval", "push") else run_cli(*argv)
    assert out.returncode == 2, out.stderr
    lines = [ln for ln in out.stderr.splitlines() if ln.startswith("polaris: error")]
    assert len(lines) == 1 and argv[1] in lines[0], out.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    assert afile.read_text() == "keep me"
