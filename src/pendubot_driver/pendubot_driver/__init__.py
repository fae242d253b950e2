"""Pendubot driver: serial protocol codec (``protocol``) and the lifecycle driver node."""
from . import protocol  # noqa: F401

__all__ = ["protocol"]
