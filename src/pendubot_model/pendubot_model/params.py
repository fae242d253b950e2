"""Plant parameters: the five lumped parameters of Block (1996) eq. (3.5) plus rig data.

Project convention (docs/conventions.md): q1 from the DOWNWARD vertical, counter-clockwise
positive, q2 relative to link 1; state x = [q1, q2, dq1, dq2]. A plant YAML in
``config/plants/<name>.yaml`` may be written in its seed's own convention; every conversion
happens here, at load time, never inside the model math.

theta1..theta3 carry units of (input unit)*s^2, theta4/theta5 (input unit)*s^2/m, so that
D q'' + C q' + g + F = [u, 0] holds with u in the plant's native input unit (volts for the
thesis rig, whose identified thetas include the amplifier and motor gains).
"""
from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, NamedTuple, Optional, Sequence, Tuple

INCH = 0.0254  # m
_INPUT_UNITS = ("V", "N*m")
_CONVENTIONS = ("down_vertical", "horizontal")

# The plant-file schema, the keys each level takes (docs/library.md, "Plant files").
PLANT_KEYS = ("name", "source", "convention", "conversion", "notes", "assumed", "input_unit",
              "input_gain", "u_max", "lumped", "physical", "friction", "counts_per_rev",
              "sample_period", "link_lengths")
LUMPED_KEYS = ("theta1", "theta2", "theta3", "theta4", "theta5", "gravity", "length_unit",
               "includes_gravity")
PHYSICAL_KEYS = ("m1", "l1", "lc1", "I1", "I1_joint", "m2", "l2", "lc2", "I2", "I2_joint",
                 "gravity", "motor_inertia", "gear_ratio")
FRICTION_KEYS = ("fv", "fc", "eps")
# theta1*theta2 - theta3^2 must exceed this fraction of theta1*theta2 (D(q) invertible
# with room for rounding: a determinant of zero must not pass as 1e-19)
SINGULAR_MARGIN = 1e-9
# the largest shoulder torque a plant file may give (N*m): the supervisor's effort_limit
# range, which defaults to the plant's u_max
U_MAX_NM_CAP = 1000.0
# what an omitted counts_per_rev / sample_period stands for (recorded in Plant.assumed)
DEFAULT_COUNTS_PER_REV = (4096, 4096)
DEFAULT_SAMPLE_PERIOD = 0.005


class Physical(NamedTuple):
    """Link parameters, SI: masses, lengths, centre-of-mass distances from each link's joint,
    inertias about each link's centre of mass (the symbols of Block eq. 3.5)."""

    m1: float
    l1: float
    lc1: float
    I1: float
    m2: float
    l2: float
    lc2: float
    I2: float

    def theta_nm(self) -> Tuple[float, float, float, float, float]:
        """Block eq. (3.5): th1 = m1 lc1^2 + m2 l1^2 + I1, th2 = m2 lc2^2 + I2,
        th3 = m2 l1 lc2, th4 = m1 lc1 + m2 l1, th5 = m2 lc2 (N*m input units)."""
        m1, l1, lc1, I1, m2, _, lc2, I2 = self
        return (m1 * lc1 ** 2 + m2 * l1 ** 2 + I1, m2 * lc2 ** 2 + I2, m2 * l1 * lc2,
                m1 * lc1 + m2 * l1, m2 * lc2)


@dataclass(frozen=True)
class Plant:
    """One pendubot rig in the project convention, SI units except the input.

    theta: (th1..th5) of Block eq. (3.5); th4, th5 WITHOUT gravity (gravity is separate).
    fv, fc: viscous and Coulomb friction per joint (native input unit * s / rad and native
    input unit); Coulomb is smoothed as fc*tanh(dq/friction_eps) (see dynamics.friction).
    u_max: input saturation in the native unit; input_gain: N*m per native input unit.
    counts_per_rev: encoder counts per revolution AFTER x4 quadrature (shoulder, elbow).
    assumed: names of fields whose values are assumptions, not taken from the source.
    physical: the link parameters theta was computed from (from_physical), None for a plant
    given by its lumped parameters only; a replace() of theta, input_gain or link_lengths
    drops it, so that it never disagrees with theta.
    """

    name: str
    theta: Tuple[float, float, float, float, float]
    gravity: float = 9.81
    fv: Tuple[float, float] = (0.0, 0.0)
    fc: Tuple[float, float] = (0.0, 0.0)
    friction_eps: float = 0.01
    u_max: float = math.inf
    input_unit: str = "N*m"
    input_gain: float = 1.0
    counts_per_rev: Tuple[int, int] = DEFAULT_COUNTS_PER_REV
    sample_period: float = DEFAULT_SAMPLE_PERIOD
    link_lengths: Tuple[float, float] = (0.2, 0.2)
    source: str = ""
    convention: str = "project: q1 from downward vertical, CCW, q2 relative"
    assumed: Tuple[str, ...] = field(default_factory=tuple)
    physical: Optional[Physical] = None

    def __post_init__(self) -> None:
        def setf(name, value):
            object.__setattr__(self, name, value)

        setf("theta", tuple(float(t) for t in self.theta))
        setf("fv", tuple(float(v) for v in self.fv))
        setf("fc", tuple(float(v) for v in self.fc))
        cpr = tuple(self.counts_per_rev)
        if not all(isinstance(c, (int, float)) and math.isfinite(c) and c > 0 and c == int(c)
                   for c in cpr):
            raise ValueError(f"counts_per_rev: must be positive integers, got {list(cpr)}")
        setf("counts_per_rev", tuple(int(c) for c in cpr))
        setf("link_lengths", tuple(float(v) for v in self.link_lengths))
        setf("assumed", tuple(self.assumed))
        if len(self.theta) != 5:
            raise ValueError(f"theta: need 5 values, got {len(self.theta)}")
        if not all(math.isfinite(v) for v in self.theta):
            raise ValueError(f"theta: must be finite, got {self.theta}")
        th1, th2, th3 = self.theta[:3]
        if not (th1 > 0 and th2 > 0):
            raise ValueError("theta: theta1 and theta2 must be positive")
        if th1 * th2 - th3 * th3 <= SINGULAR_MARGIN * th1 * th2:
            # det D = th1 th2 - th3^2 cos^2 q2 > 0 for all q2 iff th1 th2 > th3^2; a relative
            # margin, since a determinant equal to zero can come out positive by rounding
            raise ValueError(
                f"theta: theta1*theta2 = {th1 * th2:.6g}, theta3^2 = {th3 * th3:.6g}: their "
                f"difference {th1 * th2 - th3 * th3:.3g} is not above {SINGULAR_MARGIN:g} x "
                "theta1*theta2, so the inertia matrix D(q) is singular or not positive "
                "definite; no real arm has these values")
        if not (self.theta[3] >= 0 and self.theta[4] >= 0):
            raise ValueError(f"theta: theta4 and theta5 (gravity terms, mass x length) must be "
                             f">= 0, got {self.theta[3]}, {self.theta[4]}")
        for name in ("fv", "fc", "counts_per_rev", "link_lengths"):
            if len(getattr(self, name)) != 2:
                raise ValueError(f"{name}: need 2 values")
        if not all(math.isfinite(v) and v >= 0 for v in self.fv + self.fc):
            raise ValueError("fv/fc: friction coefficients must be finite and >= 0")
        if not all(math.isfinite(v) and v > 0 for v in self.link_lengths):
            raise ValueError(f"link_lengths: must be finite and positive, got {self.link_lengths}")

        def positive_finite(name):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be positive and finite, got {v}")
        for name in ("gravity", "input_gain", "sample_period", "friction_eps"):
            positive_finite(name)
        if not self.u_max > 0:   # inf: no saturation (a simulated plant's own integrator)
            raise ValueError("u_max: must be positive")
        if self.input_unit not in _INPUT_UNITS:
            raise ValueError(f"input_unit: must be one of {_INPUT_UNITS}")
        if self.physical is not None:
            ph = Physical(*(float(v) for v in self.physical))
            setf("physical", ph)
            th = tuple(t / self.input_gain for t in ph.theta_nm())
            if not (all(math.isclose(a, b, rel_tol=1e-9) for a, b in zip(th, self.theta))
                    and self.link_lengths == (ph.l1, ph.l2)):
                raise ValueError("physical: does not give this plant's theta and link_lengths")

    # -- constructors -------------------------------------------------------------------
    @classmethod
    def from_physical(cls, m1: float, l1: float, lc1: float, I1: float,
                      m2: float, l2: float, lc2: float, I2: float, *,
                      name: str = "physical", input_gain: float = 1.0,
                      motor_inertia: float = 0.0, gear_ratio: float = 1.0,
                      **kwargs: Any) -> "Plant":
        """Plant from link parameters (SI; I1, I2 about each link's CENTRE OF MASS): theta
        is Physical.theta_nm (Block eq. 3.5), divided by input_gain (N*m per unit) for a plant
        whose native input is not N*m, which is how the thesis's V*s^2 values arise. The
        rotor inertia reflected through the gear, motor_inertia * gear_ratio^2, turns with q1
        about the shoulder axis only, so it adds to I1 (and so to th1 alone); the Plant's
        ``physical`` carries it there. ValueError names a value no real arm has.
        """
        check_physical(m1=m1, l1=l1, lc1=lc1, I1=I1, m2=m2, l2=l2, lc2=lc2, I2=I2,
                       motor_inertia=motor_inertia, gear_ratio=gear_ratio)
        ph = Physical(m1, l1, lc1, I1 + motor_inertia * gear_ratio ** 2, m2, l2, lc2, I2)
        th = tuple(t / input_gain for t in ph.theta_nm())
        kwargs.setdefault("link_lengths", (l1, l2))
        return cls(name=name, theta=th, input_gain=input_gain, physical=ph, **kwargs)

    def replace(self, **changes: Any) -> "Plant":
        """A copy with some fields changed (dataclasses.replace); changing theta,
        input_gain or link_lengths makes it a lumped-only plant (physical None)."""
        if {"theta", "input_gain", "link_lengths"} & changes.keys():
            changes.setdefault("physical", None)
        return dataclasses.replace(self, **changes)

    # -- derived quantities -------------------------------------------------------------
    @property
    def u_max_nm(self) -> float:
        """Input saturation in N*m."""
        return self.u_max * self.input_gain

    @property
    def has_friction(self) -> bool:
        return any(self.fv) or any(self.fc)


def check_physical(**values: float) -> None:
    """Refuse link parameters no real arm has (ValueError naming the key): negative masses,
    lengths or inertias, a massless link 2, a gear ratio that is not positive."""
    for k, v in values.items():
        if not math.isfinite(v):
            raise ValueError(f"physical.{k}: must be finite, got {v!r}")
    for k in ("m1", "I1", "I2", "motor_inertia"):
        if values[k] < 0:
            raise ValueError(f"physical.{k}: must be >= 0, got {values[k]!r}")
    for k in ("m2", "l1", "l2", "gear_ratio"):
        if not values[k] > 0:
            raise ValueError(f"physical.{k}: must be > 0, got {values[k]!r}")


# ---------------------------------------------------------------------------------------
# config directory and YAML loading
# ---------------------------------------------------------------------------------------
def config_dir() -> Path:
    """The project's config directory (contains ``plants/`` and ``controller/``).

    Order: $PENDUBOT_CONFIG_DIR; the installed share dir of pendubot_bringup (only when
    ament_index_python is importable and AMENT_PREFIX_PATH is set); the first directory
    holding ``config/plants`` walking up from this file (the source tree, and a colcon
    install inside it); else the copy a pip install ships (``pendubot_model/data``).
    """
    env = os.environ.get("PENDUBOT_CONFIG_DIR")
    if env:
        return Path(env)
    if os.environ.get("AMENT_PREFIX_PATH"):
        try:
            from ament_index_python.packages import get_package_share_directory
            share = Path(get_package_share_directory("pendubot_bringup")) / "config"
            if (share / "plants").is_dir():
                return share
        except Exception:  # not importable / package not installed
            pass
    here = Path(__file__).resolve()
    for parent in here.parents:
        if (parent / "config" / "plants").is_dir():
            return parent / "config"
    shipped = here.parent / "data"
    if (shipped / "plants").is_dir():
        return shipped
    raise FileNotFoundError("no config/plants directory found; set PENDUBOT_CONFIG_DIR")


def list_plants() -> list:
    """Names of the plant YAMLs in config_dir()/plants, sorted."""
    return sorted(p.stem for p in (config_dir() / "plants").glob("*.yaml"))


def load_plant(name_or_path: str | os.PathLike) -> Plant:
    """Load a Plant from ``config/plants/<name>.yaml`` or from a YAML path.

    Raises FileNotFoundError for an unknown plant and ValueError (naming the field) for a
    malformed file.
    """
    import yaml

    text = str(name_or_path)
    is_name = not (text.endswith((".yaml", ".yml")) or "/" in text or os.sep in text)
    path = config_dir() / "plants" / f"{text}.yaml" if is_name else Path(text)
    if not path.is_file():
        hint = f" (known: {', '.join(list_plants())})" if is_name else ""
        raise FileNotFoundError(f"unknown plant {text!r}{hint}")
    with open(path, encoding="utf-8") as fh:
        try:
            data = yaml.safe_load(fh)
        except yaml.YAMLError as exc:
            raise ValueError(f"{path}: not valid YAML: {exc}") from exc
    try:
        return plant_from_dict(data, default_name=path.stem)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc


def _floats(data: Mapping, key: str, n: Optional[int] = None, required: bool = True,
            default: Any = None):
    """data[key] as one finite float (n None) or a tuple of n (a single number is repeated);
    ValueError naming the key for a missing, non-numeric (booleans too) or non-finite value."""
    if key not in data:
        if required:
            raise ValueError(f"{key}: missing")
        return default
    val = data[key]
    items = [val] if n is None else ([val] * n if isinstance(val, (int, float)) else val)
    try:
        if isinstance(items, (str, bytes, Mapping)) or any(isinstance(v, bool) for v in items):
            raise TypeError
        out = tuple(float(v) for v in items)
    except (TypeError, ValueError):
        what = "a number" if n is None else f"{n} numbers"
        raise ValueError(f"{key}: expected {what}, got {val!r}") from None
    if n is not None and len(out) != n:
        raise ValueError(f"{key}: expected {n} numbers, got {len(out)}")
    if not all(math.isfinite(v) for v in out):
        raise ValueError(f"{key}: must be finite, got {val!r}")
    return out[0] if n is None else out


def _check_keys(data: Mapping, allowed: Sequence[str], where: str = "") -> None:
    unknown = sorted(str(k) for k in set(data) - set(allowed))
    if unknown:
        raise ValueError(f"{where}{unknown[0]}: unknown key (allowed: {', '.join(allowed)})")


def _joint_to_com(ph: Mapping, i: int) -> float:
    """I_i about link i's centre of mass from ``Ii`` (that already) or ``Ii_joint`` (about
    the joint axis, parallel-axis theorem: I = J - m lc^2)."""
    com, joint = f"I{i}", f"I{i}_joint"
    if (com in ph) == (joint in ph):
        raise ValueError(f"physical.{com}/{joint}: give exactly one of them ({com} about the "
                         f"link's centre of mass, {joint} about the joint axis)")
    if com in ph:
        return _floats(ph, com)
    J, m, lc = _floats(ph, joint), _floats(ph, f"m{i}"), _floats(ph, f"lc{i}")
    if J < m * lc * lc:
        raise ValueError(f"physical.{joint}: {J:.6g} < m{i}*lc{i}^2 = {m * lc * lc:.6g}; an "
                         f"inertia about the joint is at least that (if {J:.6g} is about "
                         f"the centre of mass, write it as {com})")
    return J - m * lc * lc


def plant_from_dict(data: Any, default_name: str = "plant") -> Plant:
    """Build a Plant from a parsed YAML mapping (schema: docs/library.md, "Plant files").

    ``convention: horizontal`` (q1 from the horizontal) or ``down_vertical`` only changes
    how the angle-valued entries are read; the lumped/physical parameters are the same
    in both, because g(q) in the horizontal convention, cos(q1_h), equals sin(q1) with
    q1 = q1_h + pi/2 (Block eq. 3.8). ``length_unit: in`` converts theta4/theta5 given per
    inch (and a gravity in in/s^2) to per metre.
    """
    if not isinstance(data, Mapping):
        raise ValueError("top level: expected a mapping")
    _check_keys(data, PLANT_KEYS)
    conv = data.get("convention", "down_vertical")
    if conv not in _CONVENTIONS:
        raise ValueError(f"convention: must be one of {_CONVENTIONS}, got {conv!r}")
    unit = data.get("input_unit", "N*m")
    if unit not in _INPUT_UNITS:
        raise ValueError(f"input_unit: must be one of {_INPUT_UNITS}, got {unit!r}")
    input_gain = _floats(data, "input_gain", required=unit != "N*m", default=1.0)
    if unit == "N*m" and input_gain != 1.0:
        raise ValueError("input_gain: must be 1.0 for an N*m plant")
    kw: dict = dict(
        name=str(data.get("name", default_name)),
        source=str(data.get("source", "")),
        convention=f"given as {conv}; converted to project convention at load",
        input_unit=unit, input_gain=input_gain,
        u_max=_floats(data, "u_max"),
        sample_period=_floats(data, "sample_period", required=False,
                              default=DEFAULT_SAMPLE_PERIOD),
    )
    if not kw["u_max"] > 0 or kw["u_max"] * input_gain > U_MAX_NM_CAP:
        raise ValueError(f"u_max: {kw['u_max']:g} {unit} is {kw['u_max'] * input_gain:g} N*m; it must "
                         f"be positive and at most {U_MAX_NM_CAP:g} N*m (the supervisor's "
                         "effort_limit range)")
    kw["counts_per_rev"] = _floats(data, "counts_per_rev", 2, required=False,
                                   default=DEFAULT_COUNTS_PER_REV)
    assumed = data.get("assumed", []) or []
    if not isinstance(assumed, (list, tuple)) or not all(isinstance(a, str) for a in assumed):
        raise ValueError("assumed: expected a list of field names")
    fields = {f.name for f in dataclasses.fields(Plant)}
    bad = [a for a in assumed if a not in fields and a not in ("lumped", "physical", "gravity")]
    if bad:
        raise ValueError(f"assumed: unknown field name {bad[0]!r}")
    omitted = [k for k in ("counts_per_rev", "sample_period") if k not in data and k not in assumed]
    kw["assumed"] = tuple(assumed) + tuple(omitted)
    fr = data.get("friction") or {}
    if not isinstance(fr, Mapping):
        raise ValueError("friction: expected a mapping with fv, fc")
    _check_keys(fr, FRICTION_KEYS, "friction.")
    kw["fv"] = _floats(fr, "fv", 2, required=False, default=(0.0, 0.0))
    kw["fc"] = _floats(fr, "fc", 2, required=False, default=(0.0, 0.0))
    if "eps" in fr:
        kw["friction_eps"] = _floats(fr, "eps")

    has_l, has_p = "lumped" in data, "physical" in data
    if has_l == has_p:
        raise ValueError("lumped/physical: give exactly one of them")
    if has_l:
        lp = data["lumped"]
        if not isinstance(lp, Mapping):
            raise ValueError("lumped: expected a mapping theta1..theta5, gravity")
        _check_keys(lp, LUMPED_KEYS, "lumped.")
        th = [_floats(lp, f"theta{i}") for i in range(1, 6)]
        grav = _floats(lp, "gravity")
        lu = lp.get("length_unit", "m")
        if lu not in ("m", "in"):
            raise ValueError(f"lumped.length_unit: must be 'm' or 'in', got {lu!r}")
        if lu == "in":  # theta4,5 per inch -> per metre; gravity in/s^2 -> m/s^2
            th[3] /= INCH
            th[4] /= INCH
            grav *= INCH
        if lp.get("includes_gravity", False):  # a4, a5 given as a*g
            th[3] /= grav
            th[4] /= grav
        ll = _floats(data, "link_lengths", 2)
        return Plant(theta=tuple(th), gravity=grav, link_lengths=ll, **kw)
    ph = data["physical"]
    if not isinstance(ph, Mapping):
        raise ValueError("physical: expected a mapping m1, l1, lc1, I1, m2, l2, lc2, I2")
    _check_keys(ph, PHYSICAL_KEYS, "physical.")
    vals = {k: _floats(ph, k) for k in ("m1", "l1", "lc1", "m2", "l2", "lc2")}
    vals["I1"], vals["I2"] = _joint_to_com(ph, 1), _joint_to_com(ph, 2)
    grav = _floats(ph, "gravity", required=False, default=9.81)
    if "gear_ratio" in ph and "motor_inertia" not in ph:
        raise ValueError("physical.gear_ratio: given without motor_inertia (it only reflects "
                         "the rotor's inertia to the shoulder)")
    motor = {"motor_inertia": _floats(ph, "motor_inertia", required=False, default=0.0),
             "gear_ratio": _floats(ph, "gear_ratio", required=False, default=1.0)}
    if "link_lengths" in data:
        raise ValueError("link_lengths: implied by physical.l1/l2, do not repeat")
    return Plant.from_physical(**vals, gravity=grav, **motor, **kw)
