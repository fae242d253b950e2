"""Recording benchmark: a publisher process sends joint states + a command + a
String at a given rate; ``pendubot bag record`` runs in a second process; prints
sent / received / written / dropped counts and the CPU time of both processes.

    python -m pendubot_tools.bench.bagbench --duration 60 --rate 1000
    python -m pendubot_tools.bench.bagbench --duration 600        # the 10-minute run
"""

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from pendubot_bringup.graph import isolated_env


def _pump(stream, lines, echo):
    for line in stream:
        lines.append(line.rstrip('\n'))
        if echo:
            print(line.rstrip('\n'), file=sys.stderr, flush=True)


def _start(args, env, echo=False):
    p = subprocess.Popen([sys.executable] + args, env=env, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    out, err = [], []
    threads = [threading.Thread(target=_pump, args=(p.stdout, out, False), daemon=True),
               threading.Thread(target=_pump, args=(p.stderr, err, echo), daemon=True)]
    for t in threads:
        t.start()
    return p, out, err, threads


def _wait4(p):
    """Wait for a child; returns (returncode, cpu seconds user+system)."""
    _, status, usage = os.wait4(p.pid, 0)
    p.returncode = os.waitstatus_to_exitcode(status)
    return p.returncode, usage.ru_utime + usage.ru_stime


def main(argv=None):
    ap = argparse.ArgumentParser(prog='pendubot_tools.bench.bagbench')
    ap.add_argument('--duration', type=float, default=60.0, help='seconds of publishing')
    ap.add_argument('--rate', type=float, default=1000.0, help='Hz per topic')
    ap.add_argument('--output', help='bag folder (default: a temporary one, deleted)')
    ap.add_argument('--keep', action='store_true', help='keep the temporary bag')
    ap.add_argument('--compression', default=None)
    ap.add_argument('--executor', choices=['events', 'single'], default='events')
    args = ap.parse_args(argv)

    env = isolated_env()
    pkg_root = str(Path(__file__).resolve().parents[2])
    env['PYTHONPATH'] = os.pathsep.join([pkg_root] + ([env['PYTHONPATH']]
                                                      if env.get('PYTHONPATH') else []))
    tmp = None
    if args.output:
        bag = Path(args.output)
    else:
        tmp = Path(tempfile.mkdtemp(prefix='bag_bench_'))
        bag = tmp / 'bench'
    report_file = bag.parent / (bag.name + '_report.json')

    rec_cmd = ['-m', 'pendubot_bag.cli', 'record', '-o', str(bag), '/joint_states',
               '/command', '/chatter', '--report', str(report_file),
               '--executor', args.executor]
    if args.compression:
        rec_cmd += ['--compression', args.compression]
    rec, rec_out, rec_err, rec_threads = _start(rec_cmd, env, echo=True)
    t_wait = time.monotonic() + 60
    while not any('recording to' in l for l in rec_err) and time.monotonic() < t_wait:
        time.sleep(0.05)
    pub, pub_out, pub_err, pub_threads = _start(
        ['-m', 'pendubot_tools.bench.bag_publisher', '--rate', str(args.rate),
         '--duration', str(args.duration), '--kinds', 'js,str,cmd',
         '--wait-subscribers', '1', '--wait-timeout', '60'], env)
    t_start = time.monotonic()
    pub_rc, pub_cpu = _wait4(pub)
    wall_pub = time.monotonic() - t_start
    for t in pub_threads:
        t.join(timeout=5)
    time.sleep(1.0)
    rec.send_signal(signal.SIGINT)
    rec_rc, rec_cpu = _wait4(rec)
    wall_rec = time.monotonic() - t_start
    for t in rec_threads:
        t.join(timeout=5)

    sent = None
    for line in pub_out:
        try:
            sent = json.loads(line).get('sent', sent)
        except ValueError:
            pass
    try:
        report = json.loads(report_file.read_text())
    except (OSError, ValueError):
        report = {}
    from pendubot_bag.reader import BagReader
    stats = BagReader(bag).stats() if bag.exists() else {}
    size = sum(f.stat().st_size for f in bag.glob('*.mcap')) if bag.exists() else 0
    result = {
        'rate_hz_per_topic': args.rate, 'duration_s': args.duration, 'topics': 3,
        'sent_per_topic': sent, 'sent_total': (sent or 0) * 3,
        'received': report.get('received'), 'written': report.get('written'),
        'dropped_queue': report.get('dropped'),
        'lost_before_recorder': ((sent or 0) * 3 - report['received']) if report else None,
        'messages_in_bag': stats.get('message_count'), 'bag_bytes': size,
        'recorder_cpu_s': round(rec_cpu, 2),
        'recorder_cpu_percent': round(100 * rec_cpu / wall_rec, 1),
        'publisher_cpu_s': round(pub_cpu, 2),
        'publisher_cpu_percent': round(100 * pub_cpu / wall_pub, 1),
        'recorder_rc': rec_rc, 'publisher_rc': pub_rc,
        'per_topic': report.get('topics'),
    }
    print(json.dumps(result, indent=2))
    if tmp is not None and not args.keep:
        shutil.rmtree(tmp, ignore_errors=True)
    elif tmp is not None:
        print(f'bag kept at {bag}', file=sys.stderr)
    return 0 if rec_rc in (0, 1) and pub_rc == 0 else 1


if __name__ == '__main__':
    sys.exit(main())
