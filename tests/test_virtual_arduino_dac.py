"""The virtual Arduino's DAC health monitor behaves as the firmware's (firmware/src/device.c,
host-tested in firmware/test/test_device.c): a DAC that takes no write is not reported as
applied, three failing ticks drop the enable and latch DAC_FAULT, ENABLE is refused with NAK
DAC_FAULT while it fails and clears the latch once it works, and the plant then gets no
torque from the stale output."""
import pytest

from pendubot_driver import protocol as P
from pendubot_model import load_plant
from pendubot_sim.virtual_arduino import DAC_FAULT_TICKS, Device


def make_device():
    return Device(load_plant('block1996_energy'), 0.141, 1.25, (8192, 4096), (1, 1),
                  (0.0, 0.0, 0.0, 0.0))


@pytest.fixture
def dev():
    return make_device()


class Host:
    def __init__(self, dev):
        self.dev, self.seq, self.dec = dev, 0, P.FrameDecoder(accept=P.DEVICE_TO_HOST)

    def send(self, msg):
        self.seq += 1
        return [f.msg for f in self.dec.feed(b''.join(self.dev.receive(msg.encode(self.seq))))]

    def period(self, mv=None):
        if mv is not None:
            self.send(P.Command(mv))
        return self.dec.feed(self.dev.tick())[0].msg


def applied(mv):
    return P.dac_to_mv_int(P.mv_to_dac(mv)[0])


def test_dac_failure_trips_and_latches(dev):
    h = Host(dev)
    held = Host(make_device())  # a working DAC that is sent what the failing one holds
    for host in (h, held):
        assert host.send(P.Enable()) == [P.Ack(P.T_ENABLE, 1)]
        host.period(1234)
        s = host.period(1234)
    assert s.out_mv == applied(1234) and s.enabled and not s.dac_fault
    dev.dac_fail = True
    s = h.period(3000)  # the first failing write: its outcome is known one tick later
    held.period(1234)
    assert s.out_mv == applied(3000) and s.enabled
    for _ in range(DAC_FAULT_TICKS - 1):
        s = h.period(3000)
        held.period(1234)
        assert s.enabled and not s.dac_fault
        assert s.out_mv == applied(1234)  # what the DAC holds, not the command
        assert dev.x == held.dev.x        # and what drives the arm
    s = h.period(3000)
    assert s.dac_fault and not s.enabled and s.out_mv == 0 and not dev.enabled

    unpowered = make_device()  # the same arm with the output stage never enabled
    unpowered.x = dev.x
    for _ in range(20):  # no torque from the 1234 mV the DAC still holds
        s = h.period(3000)
        unpowered.tick()
        assert s.dac_fault and not s.enabled
    assert dev.x == unpowered.x
    [nak] = h.send(P.Enable())
    assert isinstance(nak, P.Nak) and nak.code == P.NAK_DAC_FAULT and not dev.enabled

    dev.dac_fail = False
    h.period()
    s = h.period()
    assert s.dac_fault and not s.enabled  # latched until ENABLE
    assert h.send(P.Enable()) == [P.Ack(P.T_ENABLE, h.seq)]
    h.period(500)
    s = h.period(500)
    assert s.enabled and not s.dac_fault and s.out_mv == applied(500)


def test_isolated_failures_do_not_trip(dev):
    h = Host(dev)
    h.send(P.Enable())
    for k in range(30):
        dev.dac_fail = k % DAC_FAULT_TICKS != DAC_FAULT_TICKS - 1
        s = h.period(800)
    assert s.enabled and not s.dac_fault


def test_dead_dac_at_power_up(dev):
    dev.dac_fail = True
    dev.power_up()
    h = Host(dev)
    assert h.period().dac_fault
    [nak] = h.send(P.Enable())
    assert nak.code == P.NAK_DAC_FAULT
