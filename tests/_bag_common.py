"""Shared by the bag tests: where the rosbag2-written fixture bags are."""
import os
from pathlib import Path

import pytest


def fixtures_dir() -> Path:
    """shared/fixtures/rosbag2 beside the checkout, else $PENDUBOT_FIXTURES; skips if absent."""
    cand = Path(__file__).resolve().parents[2] / 'shared' / 'fixtures' / 'rosbag2'
    if cand.is_dir():
        return cand
    env = os.environ.get('PENDUBOT_FIXTURES')
    if env:
        p = Path(env)
        return p / 'rosbag2' if (p / 'rosbag2').is_dir() else p
    pytest.skip('rosbag2 fixtures not found (set PENDUBOT_FIXTURES)')
