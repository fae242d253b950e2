"""Heavy work off the control loop: a child process that runs jobs one at a time (pure; no
ROS).

    w = Worker(preload=("pendubot_control.controller",))  # python -m pendubot_control.worker
    job = w.submit(fn, *args)          # fn, args and the result picklable
    ...
    if job.done():                     # never blocks: reads what the child has sent
        value = job.result()           # or the job's exception

The controller node hands it the model adaptation's fits and designs, the rebuilds of a
live parameter change and the gain scheduler's designs along a setpoint slew; the loop
adopts each result at a step boundary. Why a process and not a thread: a job is 5-30 ms of
numpy/scipy, mostly Python, and under the GIL a thread beside the loop would hold the
interpreter for up to the switch interval each time the loop wants it, at every step of
the job. The child runs at normal scheduling (SCHED_OTHER, nice 0: ``NICE``) even when the
loop's process is SCHED_FIFO: the loop preempts it, and it shares the rest of the machine
as any program does (at nice 19 a busy core beside it left it 1.5 % of that core, and a
30 ms build took seconds).

The loop's side never waits: ``submit`` queues the job, ``poll`` pickles what is queued,
writes what the pipe takes and reads the replies without blocking. With ``io_in_done``
(default) ``done`` polls; the controller node makes it False and polls after each step's
command is published, so no step's answer waits for pickling or the pipe.
"""
from __future__ import annotations

import os
import pickle
import signal
import struct
import subprocess
import sys
import traceback
from collections import deque
from typing import Any, Callable, Deque, Dict, Optional, Sequence

NICE = 0
_HEADER = struct.Struct("<Q")


class WorkerDied(RuntimeError):
    """The child process ended; every job not answered fails with this."""


class Job:
    """One submitted job; ``done()`` and ``result()`` as concurrent.futures.Future's (but
    ``done()`` also does the worker's I/O when ``io_in_done``, and nothing ever blocks)."""

    __slots__ = ("_worker", "_state", "_value")

    def __init__(self, worker: "Worker"):
        self._worker, self._state, self._value = worker, None, None

    def done(self) -> bool:
        if self._state is None and self._worker.io_in_done:
            self._worker.poll()
        return self._state is not None

    def result(self) -> Any:
        if not self.done():
            raise RuntimeError("job not done")
        if self._state == "error":
            raise self._value
        return self._value

    def _set(self, ok: bool, value) -> None:
        self._state, self._value = ("ok" if ok else "error"), value


class Worker:
    """The child process and its pipes (see the module docstring). ``python``: the
    interpreter to run it with (default: this one). ``preload``: modules the child imports
    as it starts, before it reads a job, so that the first job does not wait for them (the
    controller's jobs need scipy: about 1.5 s of imports here)."""

    def __init__(self, python: Optional[str] = None, io_in_done: bool = True,
                 preload: Sequence[str] = ()):
        env = dict(os.environ)
        env.pop("PYTHONSTARTUP", None)
        self.proc = subprocess.Popen(
            [python or sys.executable, "-m", "pendubot_control.worker", *preload],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env, close_fds=True)
        for f in (self.proc.stdin, self.proc.stdout):
            os.set_blocking(f.fileno(), False)
        self.io_in_done = io_in_done
        self._queued: Deque[tuple] = deque()  # (fn, args) submitted, not yet pickled
        self._out = bytearray()           # bytes still to write to the child
        self._in = bytearray()            # bytes read, not yet a whole reply
        self._jobs: Deque[Job] = deque()  # submitted, not answered, in order
        self.submitted = 0
        self.answered = 0

    def submit(self, fn: Callable, *args) -> Job:
        job = Job(self)
        if self.proc.poll() is not None:
            job._set(False, WorkerDied(f"worker exited with {self.proc.returncode}"))
            return job
        self._queued.append((fn, args))
        self._jobs.append(job)
        self.submitted += 1
        if self.io_in_done:
            self.poll()
        return job

    @property
    def pending(self) -> int:
        return len(self._jobs)

    def poll(self) -> None:
        """Pickle the queued jobs, write what the pipe takes, read what the child sent,
        settle answered jobs. Nothing to do (no job outstanding) costs nothing."""
        if not self._jobs:
            return
        while self._queued:
            data = pickle.dumps(self._queued.popleft(), protocol=pickle.HIGHEST_PROTOCOL)
            self._out += _HEADER.pack(len(data)) + data
        if self._out:
            try:
                n = os.write(self.proc.stdin.fileno(), self._out)
                del self._out[:n]
            except BlockingIOError:
                pass
            except (BrokenPipeError, OSError):
                self._fail_all()
                return
        while True:
            try:
                chunk = os.read(self.proc.stdout.fileno(), 1 << 16)
            except BlockingIOError:
                break
            except OSError:
                chunk = b""
            if not chunk:  # end of file: the child is gone
                self._fail_all()
                return
            self._in += chunk
        while len(self._in) >= _HEADER.size:
            (n,) = _HEADER.unpack_from(self._in)
            if len(self._in) < _HEADER.size + n:
                break
            ok, value = pickle.loads(bytes(self._in[_HEADER.size:_HEADER.size + n]))
            del self._in[:_HEADER.size + n]
            self.answered += 1
            if self._jobs:
                self._jobs.popleft()._set(ok, value)

    def _fail_all(self) -> None:
        rc = self.proc.poll()
        while self._jobs:
            self._jobs.popleft()._set(False, WorkerDied(f"worker exited with {rc}"))

    def close(self, timeout: float = 2.0) -> None:
        """End the child: at the end of its input when it is idle (up to ``timeout`` s),
        at once when a job is still out (its answer would not be read)."""
        try:
            self.proc.stdin.close()
        except OSError:
            pass
        if self._jobs and self.proc.poll() is None:
            self.proc.kill()
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._fail_all()


def _lower_priority() -> None:
    """Normal scheduling at nice NICE (a SCHED_FIFO parent's policy is inherited, and
    its nice value)."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (AttributeError, OSError):
        pass
    try:
        os.nice(NICE - os.nice(0))
    except OSError:
        pass


def _read_exact(f, n: int) -> Optional[bytes]:
    buf = bytearray()
    while len(buf) < n:
        chunk = f.read(n - len(buf))
        if not chunk:
            return None
        buf += chunk
    return bytes(buf)


def main() -> int:
    """The child: run each job from stdin, answer (ok, value) on stdout, until stdin ends.
    A Ctrl-C reaches the whole process group: the child ignores SIGINT (its parent ends it
    by closing stdin, after the parent's own teardown)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _lower_priority()
    import importlib

    for name in sys.argv[1:]:  # Worker(preload=)
        importlib.import_module(name)
    stdin, stdout = sys.stdin.buffer, sys.stdout.buffer
    sys.stdout = sys.stderr  # a job's prints must not corrupt the replies
    while True:
        head = _read_exact(stdin, _HEADER.size)
        if head is None:
            return 0
        data = _read_exact(stdin, _HEADER.unpack(head)[0])
        if data is None:
            return 0
        try:
            fn, args = pickle.loads(data)
            reply = (True, fn(*args))
        except Exception as exc:  # noqa: BLE001 - the job's failure goes back to the caller
            exc.__traceback__ = None
            reply = (False, exc)
        try:
            out = pickle.dumps(reply, protocol=pickle.HIGHEST_PROTOCOL)
        except Exception as exc:  # noqa: BLE001 - an unpicklable result
            out = pickle.dumps((False, RuntimeError(
                f"job result not picklable: {exc}\n{traceback.format_exc(limit=3)}")))
        stdout.write(_HEADER.pack(len(out)) + out)
        stdout.flush()


def info() -> Dict[str, Any]:
    """What the child would run as (for tests): its pid, policy and nice value."""
    return {"pid": os.getpid(), "policy": os.sched_getscheduler(0), "nice": os.nice(0)}


if __name__ == "__main__":
    sys.exit(main())
