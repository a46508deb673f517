"""Every recorded trajectory is the same bit for bit (tests/rollouts.py): with ``max_delay = 0``,
no inertia and no team (or the same team), the code of issue 14 runs the v1 firmware and
today's shield. The digests were recorded with the code before issue 14's delay (1e1e475)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from rollouts import CONFIGS, digest

RECORDED = json.loads((Path(__file__).parent / "data" / "rollouts.json").read_text())


def test_every_configuration_is_recorded() -> None:
    assert sorted(RECORDED) == sorted(CONFIGS)


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_trajectory_equals_the_recorded_one(name: str) -> None:
    assert digest(name) == RECORDED[name]
