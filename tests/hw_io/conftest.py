"""Fixtures of the hardware-I/O tests (helpers live in ``hw_rig.py``)."""

from __future__ import annotations

import os
from typing import Any

import pytest
from hw_rig import HAVE_QUANSER, Rig, make_rig
from shad_hw.fake_hil import FakeCard, VirtualClock, fake_quanser


@pytest.fixture
def rig() -> Rig:
    return make_rig()


@pytest.fixture
def hil_target(request: Any) -> Any:
    """(module, card_type, card_id, wait) for the contract tests: the fake card, or the real one."""
    if request.param == "fake":
        card = FakeCard("q8_usb", clock=VirtualClock())
        mod = fake_quanser(card)

        def wait(seconds: float) -> None:
            card.clock.advance(round(seconds * 1e9))

        yield mod, "q8_usb", "0", wait
    else:
        if not HAVE_QUANSER:
            pytest.skip("quanser.hardware is not installed (Quanser HIL SDK): no real card to test")
        import time

        import quanser.hardware as q  # type: ignore[import-not-found]

        yield q, os.environ.get("SHAD_HW_CARD", "q8_usb"), os.environ.get("SHAD_HW_CARD_ID", "0"), time.sleep
