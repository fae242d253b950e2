"""Fixed-step RK4 with input saturation (zero-order hold over the step).

The hot path uses dynamics.f_scalar on plain floats (>= 100k steps/s in CPython); the
numpy ``dynamics.f`` is the reference the tests compare it against.

``rk4_scalar`` is the one definition of the step. ``use_backend("numba")`` (the sweeps'
workers, pendubot_tools.bench.executor) runs that same function, and the ``f_scalar`` it
calls, compiled by numba where numba is installed: IEEE arithmetic in the same order with
no fused multiply-add (numba's default, no fast-math) and the same libm ``sin``/``cos`` as
CPython's ``math``, so the same bits (tests/test_bench_identity.py runs the sweep's path
compiled against the reference path in Python). ``"python"`` is this module's default; the
sim and controller nodes (their read-only ``model_backend``, default ``python``) and the
sweeps' workers (``auto``) choose with ``resolve_backend``.

The compilation is kept on disk (numba's cache) in a folder named by a hash of this file,
dynamics.py and numba's version, under ``$PENDUBOT_CACHE_DIR`` (default
``~/.cache/pendubot``), so an edit of either source compiles anew; a process that finds it
loads it in about 0.6 s instead of compiling for 1.3 s. Where that folder cannot be
written the step is compiled in memory.
"""
from __future__ import annotations

import contextlib
import hashlib
import os
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from .dynamics import f_scalar, scalar_params
from .params import Plant
from .paramspec import ParamSpec

BACKENDS = ("python", "numba")
CHOICES = ("auto",) + BACKENDS   # auto: numba where it imports, else python


def saturate(p: Plant, u: float) -> float:
    """Clip u to [-u_max, u_max] (native unit)."""
    m = p.u_max
    return m if u > m else (-m if u < -m else float(u))


def rk4_scalar(k: tuple, m: float, q1: float, q2: float, w1: float, w2: float, u: float,
               h: float) -> tuple:
    """One RK4 step of x' = f(x, sat(u)) on plain floats: k = scalar_params(plant), m its
    u_max (u clipped to [-m, m] and held over the step); returns (q1, q2, dq1, dq2)."""
    if u > m:
        u = m
    elif u < -m:
        u = -m
    a1, a2 = f_scalar(k, q1, q2, w1, w2, u)
    hh = 0.5 * h
    b1, b2 = f_scalar(k, q1 + hh * w1, q2 + hh * w2, w1 + hh * a1, w2 + hh * a2, u)
    v1, v2 = w1 + hh * a1, w2 + hh * a2
    c1, c2 = f_scalar(k, q1 + hh * v1, q2 + hh * v2, w1 + hh * b1, w2 + hh * b2, u)
    u1, u2 = w1 + hh * b1, w2 + hh * b2
    s1, s2 = w1 + h * c1, w2 + h * c2
    d1, d2 = f_scalar(k, q1 + h * u1, q2 + h * u2, s1, s2, u)
    h6 = h / 6.0
    return (q1 + h6 * (w1 + 2.0 * (v1 + u1) + s1),
            q2 + h6 * (w2 + 2.0 * (v2 + u2) + s2),
            w1 + h6 * (a1 + 2.0 * (b1 + c1) + d1),
            w2 + h6 * (a2 + 2.0 * (b2 + c2) + d2))


_backend = "python"
_rk4 = rk4_scalar   # what Integrator.step runs: rk4_scalar or its compilation
_compiled = None


def cache_dir(sources: Optional[Path] = None) -> Path:
    """Where the compiled step is kept: a folder per version of the sources (integrate.py
    and dynamics.py in ``sources``, default this package's) and of numba."""
    import numba

    here = Path(sources) if sources is not None else Path(__file__).resolve().parent
    h = hashlib.sha256(numba.__version__.encode())
    for name in ("integrate.py", "dynamics.py"):
        h.update((here / name).read_bytes())
    base = os.environ.get("PENDUBOT_CACHE_DIR") or os.path.join(
        os.path.expanduser("~"), ".cache", "pendubot")
    return Path(base) / "numba" / h.hexdigest()[:16]


def _compile():
    """rk4_scalar (and f_scalar inside it) compiled by numba in nopython mode, from numba's
    cache in ``cache_dir()`` when it is there (numba's own cache keys on this file alone
    and would not see an edit of dynamics.py); numba's ImportError when it is not
    installed. Once per process."""
    global _compiled
    if _compiled is None:
        import numba
        from numba.extending import register_jitable

        register_jitable(f_scalar)  # f_scalar itself, callable from compiled code
        args = ((2.0, 1.0, 0.5, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0), 1.0, 0.0, 0.0, 0.0, 0.0,
                0.0, 1e-3)
        before = numba.config.CACHE_DIR
        try:
            d = cache_dir()
            d.mkdir(parents=True, exist_ok=True)
            numba.config.CACHE_DIR = str(d)  # read when the dispatcher is made
            fn = numba.njit(cache=True)(rk4_scalar)
            fn(*args)  # compile, or load, now
        except (OSError, RuntimeError):  # no writable cache: compiled in memory
            fn = numba.njit(rk4_scalar)
            fn(*args)
        finally:
            numba.config.CACHE_DIR = before
        _compiled = fn
    return _compiled


def backend() -> str:
    """The backend Integrator.step runs in this process."""
    return _backend


def resolve_backend(name: str = "auto") -> str:
    """The backend ``name`` (CHOICES) stands for on this machine: ``auto`` is numba where it
    imports, else python."""
    if name not in CHOICES:
        raise ValueError(f"backend {name!r}: one of {', '.join(CHOICES)}")
    if name != "auto":
        return name
    try:
        import numba  # noqa: F401
    except ImportError:
        return "python"
    return "numba"


def use_backend(name: str) -> str:
    """Run every Integrator's step in ``name`` (BACKENDS, or ``auto``) in this process;
    returns the backend in force before. ``numba`` raises ImportError where numba is
    missing."""
    global _backend, _rk4
    name = resolve_backend(name)
    before = _backend
    _rk4 = _compile() if name == "numba" else rk4_scalar
    _backend = name
    return before


def backend_parameter(**kw) -> ParamSpec:
    """The read-only ``model_backend`` of a node that integrates the model in its loop (the
    sim's plant, the controller's estimator and prediction): ``use_backend`` at start-up,
    the same bits either way. ``kw``: more ParamSpec fields (the controller's group)."""
    return ParamSpec("model_backend", "python", "string",
                     "the model's RK4 step: python, numba, or auto (numba where it is "
                     "installed, else python); the same results (compiled, a step costs a "
                     "quarter, and start-up about 1 s more)",
                     choices=CHOICES, read_only=True, **kw)


@contextlib.contextmanager
def using_backend(name: str):
    """``use_backend(name)`` within the block, the previous backend after it."""
    before = use_backend(name)
    try:
        yield
    finally:
        use_backend(before)


class Integrator:
    """RK4 stepper bound to one plant (precomputes the scalar constants).

    ``step(x, u, h)`` takes and returns a 4-tuple of floats [q1, q2, dq1, dq2]; u is
    saturated at the plant's u_max and held constant over the step.
    """

    __slots__ = ("plant", "_k", "_umax")

    def __init__(self, plant: Plant):
        self.plant = plant
        self._k = scalar_params(plant)
        self._umax = plant.u_max

    def step(self, x, u: float, h: float) -> tuple:
        q1, q2, w1, w2 = x
        return _rk4(self._k, self._umax, q1, q2, w1, w2, u, h)


def rk4_step(p: Plant, x, u: float, h: float) -> np.ndarray:
    """One RK4 step of x' = f(p, x, sat(u)). Convenience wrapper (builds an Integrator each
    call); loops should hold an Integrator and call .step."""
    return np.array(Integrator(p).step(tuple(float(v) for v in x), float(u), float(h)))


def simulate(p: Plant, x0, policy: Callable[[float, np.ndarray], float], T: float,
             h: float = 1e-3, control_period: Optional[float] = None):
    """Simulate for T seconds with step h.

    policy(t, x) -> u (native unit) is sampled every control_period (default: every step,
    must be a multiple of h) and held (ZOH); the applied input is saturated.
    Returns (t (N+1,), X (N+1, 4), U (N,)) where U[i] is the saturated input on step i.
    """
    n = int(round(T / h))
    every = 1 if control_period is None else int(round(control_period / h))
    if every < 1 or abs(every * h - (control_period or h)) > 1e-9 * max(h, 1.0):
        raise ValueError("control_period: must be a positive multiple of h")
    integ = Integrator(p)
    X = np.empty((n + 1, 4))
    U = np.empty(n)
    x = tuple(float(v) for v in x0)
    X[0] = x
    u = 0.0
    for i in range(n):
        if i % every == 0:
            u = saturate(p, float(policy(i * h, X[i])))
        x = integ.step(x, u, h)
        X[i + 1] = x
        U[i] = u
    return np.arange(n + 1) * h, X, U
