"""``pendubot demo``: the main job. Swing up the thesis rig (block1996_energy) to the top,
balance, cycle three setpoints off the upright, record a bag to runs/demo-<timestamp>/ and
plot it. Prints the JSON summary last.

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
from pendubot_tools import plot

SETPOINTS = (math.pi - 0.25, math.pi + 0.25, math.pi - 0.15)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='pendubot demo', description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=25.0)
    ap.add_argument('--cycle-period', type=float, default=4.0)
    ap.add_argument('--setpoint-step', type=float, default=0.05,
                    help='rad per step toward the next setpoint (the thesis moves 5 deg at a time)')
    ap.add_argument('--out', help='run directory (default runs/demo-<timestamp>)')
    ap.add_argument('--domain-id', type=int)
    a = ap.parse_args(list(sys.argv[1:] if argv is None else argv))
    out = a.out or os.path.join('runs', time.strftime('demo-%Y%m%d-%H%M%S'))
    args = ['--headless', '--plant', 'block1996_energy', '--target', 'top',
            '--duration', str(a.duration), '--cycle-period', str(a.cycle_period),
            '--setpoint-step', str(a.setpoint_step),
            '--setpoints', ','.join(f'{v:.4f}' for v in SETPOINTS), '--record', out]
    if a.domain_id is not None:
        args += ['--domain-id', str(a.domain_id)]
    summary = up.run(up.build_parser().parse_args(args))
    summary['plot'] = None
    if summary.get('bag'):
        png = os.path.join(out, 'demo.png')
        rc = plot.main([summary['bag'], '-o', png])
        summary['plot'] = png if rc == 0 and os.path.exists(png) else None
    summary['run_dir'] = out
    with open(os.path.join(out, 'summary.json'), 'w') as fh:
        json.dump(summary, fh, indent=1)
    print(json.dumps(summary), flush=True)
    ok = not summary['dead'] and summary['bag'] and summary['plot'] and summary['balanced']
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
