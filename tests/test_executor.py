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
