"""Shared helpers for tests/test_serial_*.py (import path set-up for pendubot_driver)."""
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
try:
    import pendubot_driver.protocol  # noqa: F401
except ImportError:
    sys.path.insert(0, os.path.join(ROOT, "src", "pendubot_driver"))
    import pendubot_driver.protocol  # noqa: F401

from pendubot_driver import protocol as P  # noqa: E402,F401 - re-exported

FIRMWARE = os.path.join(ROOT, "firmware")
VECTORS = os.path.join(FIRMWARE, "test", "vectors.txt")
