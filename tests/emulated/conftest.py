"""Emulator tests: the emulator and the SDK share one interpreter (see soak.fair_threads)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from polaris_cli.emulated.soak import fair_threads


@pytest.fixture(autouse=True)
def _fair_threads(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    # the emulator shares this CPU with whatever else runs: reply timeouts get room
    monkeypatch.setenv("POLARIS_DXL_MARGIN_MS", "25")
    with fair_threads():
        yield
