"""``start_trial``: the start-up sequence of a trial as a one-shot process, for launch files.

    start_trial [--namespace NS] [--start-mode swingup] [--reset-to 0,0,0,0]
                [--subscribers 1] [--timeout 60]

Waits until the rig's graph is connected, resets the sim (``--reset-to``; left out on a
rig), arms the supervisor and switches the controller to ``--start-mode``: exactly what
``pendubot up`` does before its trial (``up.Monitor.start_trial``; the arguments are
``graph_spec.Startup.args``). Exits 0 once the controller has switched, 1 with the failed
step on stderr.
"""
from __future__ import annotations

import argparse
import sys

from pendubot_bringup.graph_spec import START_MODE, Startup


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='start_trial', description=__doc__.splitlines()[0])
    p.add_argument('--namespace', '-n', default='', help="the rig's namespace")
    p.add_argument('--start-mode', default=START_MODE, help='controller mode to switch to')
    p.add_argument('--reset-to', default=None, metavar='Q1,Q2,DQ1,DQ2',
                   help='reset the sim to this state first (left out on a rig)')
    p.add_argument('--subscribers', type=int, default=1,
                   help='joint_states subscribers to wait for (controller, recorder)')
    p.add_argument('--timeout', type=float, default=60.0, help='s to wait for each step')
    return p


def main(argv=None) -> int:
    args, _ros = build_parser().parse_known_args(list(sys.argv[1:] if argv is None else argv))
    reset_to = None
    if args.reset_to:
        reset_to = tuple(float(v) for v in args.reset_to.split(','))
    startup = Startup(start_mode=args.start_mode, reset_to=reset_to,
                      subscribers=args.subscribers, namespace=args.namespace)
    import signal
    from pendubot_bringup.up import Monitor
    mon = Monitor(name='start_trial', namespace=startup.namespace)
    for s in (signal.SIGINT, signal.SIGTERM):   # a launch shut down before the trial began
        signal.signal(s, mon.request_stop)

    def log(msg):
        print(f'[start_trial] {msg}', file=sys.stderr, flush=True)
    try:
        mon.start(startup, args.timeout, log=log)
    except RuntimeError as exc:
        log(str(exc))
        return 1
    except KeyboardInterrupt:
        log('interrupted before the trial started')
        return 1
    finally:
        mon.close()
    log(f'trial started: {startup.start_mode}' + (f' in {startup.namespace}' if startup.namespace else ''))
    return 0


if __name__ == '__main__':
    sys.exit(main())
