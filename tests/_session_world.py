"""In-process world for tests of pendubot_driver.session: the firmware model
(pendubot_sim.virtual_arduino.Device) on a simulated clock, wired to a Session through a
Transport that moves bytes directly (no process, no pty, no DDS, no thread).

Time moves only when the host waits: a read with nothing pending advances the clock to the
device's next sample (at most the serial read timeout), and ``World.advance`` stands for
the host being busy elsewhere.  Everything is deterministic."""
import random

from _serial_common import P  # noqa: F401  (sets up the import path)
from pendubot_driver.link import SEED001_KA, SEED001_KT, effort_to_mv, gains_from_plant
from pendubot_driver.session import Session, SessionConfig, SessionEvents
from pendubot_model import TorqueGate, load_plant
from pendubot_model.torque_gate import Enable
from pendubot_sim.virtual_arduino import Device

READ_TIMEOUT = 0.01   # s, as SerialTransport's
PLANT = 'block1996_energy'


class World:
    def __init__(self, x0=(0.0, 0.0, 0.0, 0.0)):
        plant = load_plant(PLANT)
        self.kt, self.ka = gains_from_plant(plant, SEED001_KT, SEED001_KA)
        self.cpr = tuple(plant.counts_per_rev)
        self.device = Device(plant, self.kt, self.ka, self.cpr, (1, 1), x0)
        self.t = 0.0
        self.next_tick = self.device.period
        self.plugged = True
        self.host_open = False
        self.rx = bytearray()        # device -> host, not read yet
        self.corrupt_samples = 0     # the next n SAMPLE frames get a bad CRC
        self.mute = False            # the device reads but never answers
        self.ticks = 0

    def clock(self):
        return self.t

    def wall(self):
        return 1000.0 + self.t

    def _deliver(self, data):
        if self.plugged and self.host_open and not self.mute:
            self.rx += data

    def advance(self, dt):
        """Let ``dt`` s pass: the device samples, answers and integrates on its own."""
        end = self.t + dt
        while self.next_tick <= end:
            self.t = self.next_tick
            frame = self.device.tick()
            self.ticks += 1
            if self.corrupt_samples:
                self.corrupt_samples -= 1
                frame = frame[:-1] + bytes([frame[-1] ^ 0x5A])
            self._deliver(frame)
            for r in self.device.idle_flush():
                self._deliver(r)
            self.next_tick += self.device.period
        self.t = end

    def unplug(self, reset=False):
        self.plugged = False
        if reset:
            self.device.enabled = False   # power is gone with the cable

    def replug(self, reset=False):
        if reset:
            self.device.power_up()
            self.next_tick = self.t + self.device.period
        self.plugged = True


class Wire:
    """The Transport between a Session and a World."""

    def __init__(self, world):
        self.w = world

    def open(self):
        if not self.w.plugged:
            raise OSError(2, 'No such file or directory')
        self.w.host_open = True

    def close(self):
        self.w.host_open = False

    def discard_input(self):
        self.w.rx.clear()

    def read(self):
        w = self.w
        if not w.plugged:
            raise OSError(5, 'Input/output error')
        if not w.rx:
            w.advance(min(READ_TIMEOUT, max(0.0, w.next_tick - w.t)))
        data = bytes(w.rx)
        w.rx.clear()
        return data

    def write(self, data):
        w = self.w
        if not w.plugged:
            raise OSError(5, 'Input/output error')
        for reply in w.device.receive(data):
            w._deliver(reply)


class Owner(SessionEvents):
    """Stands in for the node and, on the gate, for the supervisor and the controller:
    after each answered sample it sends ``effort`` (N*m, None = nothing) stamped with
    that sample."""

    def __init__(self):
        self.logs = []           # (level, text)
        self.samples = []        # JointSample
        self.answers = []        # (now, effort sent)
        self.zero_losses = 0
        self.rezeros = 0
        self.effort = None
        self.session = None

    def log(self, level, text):
        self.logs.append((level, text))

    def logged(self, part, level=None):
        return any(part in text and level in (None, lv) for lv, text in self.logs)

    def joint_sample(self, js):
        self.samples.append(js)
        return True

    def applied(self, js, effort):
        self.answers.append((js.now, effort))
        if self.effort is not None:
            s = self.session
            with s.glock:
                s.gate.command(js.now, self.effort, js.stamp)

    def zero_lost(self):
        self.zero_losses += 1

    def rezeroed(self):
        self.rezeros += 1


def config(**over):
    w = dict(port='sim', rate=500, wd_ms=50, cpr=None, sign=(1, 1), kt=None, ka=None,
             v_limit=10.0, rest_time=0.2, rest_tolerance=2, link_timeout=0.25,
             reconnect_period=0.5, ping_period=1.0)
    w.update(over)
    return w


class Rig:
    """A World, a Session on it and its Owner; ``run`` is the reader thread's loop."""

    def __init__(self, x0=(0.0, 0.0, 0.0, 0.0), seed=1, **cfg):
        self.world = World(x0)
        self.owner = Owner()
        self.gate = TorqueGate(command_timeout=0.012, require_enable=True)
        self.session = Session(self.gate, self.owner, clock=self.world.clock,
                               wall=self.world.wall, rng=random.Random(seed))
        self.owner.session = self.session
        c = config(**cfg)
        c['cpr'] = c['cpr'] or self.world.cpr
        c['kt'] = c['kt'] or self.world.kt
        c['ka'] = c['ka'] or self.world.ka
        self.cfg = SessionConfig(**c)

    def configure(self):
        return self.session.configure(self.cfg, Wire(self.world))

    def grant(self, effort_limit=1.0, arm_id=1):
        with self.session.glock:
            self.gate.enable(self.world.t, Enable(enabled=True, lease=1e6,
                                                  effort_limit=effort_limit,
                                                  max_command_age=1.0, arm_id=arm_id))

    def withdraw(self):
        with self.session.glock:
            self.gate.enable(self.world.t, Enable(enabled=False, lease=1e6))

    def run(self, seconds):
        end = self.world.t + seconds
        while self.world.t < end:
            wait = self.session.poll()
            if wait > 0:
                self.world.advance(min(wait, end - self.world.t))

    def applying(self, effort):
        """Configured, active, enabled, and ``effort`` commanded for 0.1 s."""
        self.configure()
        self.grant()
        assert self.session.activate()
        self.owner.effort = effort
        self.run(0.1)

    def expected_mv(self, effort):
        """What the device applies for ``effort``: the 12-bit DAC's value of the mV sent."""
        mv = effort_to_mv(effort, self.world.kt, self.world.ka, self.cfg.v_limit)
        return P.dac_to_mv_int(P.mv_to_dac(mv)[0])
