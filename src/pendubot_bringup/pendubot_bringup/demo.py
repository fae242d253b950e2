"""``pendubot demo``: the main job. Swing up the thesis rig (block1996_energy) to the top,
balance, cycle three setpoints off the upright, record a bag to runs/demo-<timestamp>/ and
plot it when the bag/plot modules are available. Prints the JSON summary last.

    pendubot demo [--duration S] [--out DIR]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

from pendubot_bringup import up

SETPOINTS = (math.pi - 0.25, math.pi + 0.25, math.pi - 0.15)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='pendubot demo', description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=25.0)
    ap.add_argument('--cycle-period', type=float, default=4.0)
    ap.add_argument('--out', help='run directory (default runs/demo-<timestamp>)')
    ap.add_argument('--domain-id', type=int)
    a = ap.parse_args(list(sys.argv[1:] if argv is None else argv))
    out = a.out or os.path.join('runs', time.strftime('demo-%Y%m%d-%H%M%S'))
    record = True
    try:
        import pendubot_bringup.bag  # noqa: F401
    except ImportError:
        record = False
    args = ['--headless', '--plant', 'block1996_energy', '--target', 'top',
            '--duration', str(a.duration), '--cycle-period', str(a.cycle_period),
            '--setpoints', ','.join(f'{v:.4f}' for v in SETPOINTS)]
    if record:
        args += ['--record', out]
    else:
        os.makedirs(out, exist_ok=True)
    if a.domain_id is not None:
        args += ['--domain-id', str(a.domain_id)]
    summary = up.run(up.build_parser().parse_args(args))
    summary['plot'] = None
    if not record:
        summary['bag'] = None
    if summary.get('bag'):
        try:
            from pendubot_bringup import plot
        except ImportError:
            print('[demo] pendubot_bringup.plot not available: no plot', file=sys.stderr)
        else:
            png = os.path.join(out, 'demo.png')
            try:
                rc = plot.main([summary['bag'], '-o', png])
                summary['plot'] = png if os.path.exists(png) and not rc else None
            except (Exception, SystemExit) as exc:  # noqa: BLE001 - report, don't fail the run
                print(f'[demo] plot failed: {exc}', file=sys.stderr)
    summary['run_dir'] = out
    with open(os.path.join(out, 'summary.json'), 'w') as fh:
        json.dump(summary, fh, indent=1)
    print(json.dumps(summary), flush=True)
    return 1 if summary['dead'] else 0


if __name__ == '__main__':
    sys.exit(main())
