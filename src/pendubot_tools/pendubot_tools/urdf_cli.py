"""``pendubot urdf --plant NAME [-o FILE]``: the plant's robot description (URDF).

Prints it (or writes FILE): for robot_state_publisher's ``robot_description`` parameter, RViz
or Foxglove; the same text the sim and the driver publish on ``robot_description``
(docs/description.md). Errors print "pendubot urdf: error: ..." and exit with code 2.
"""
from __future__ import annotations

import argparse
import sys


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='pendubot urdf', description=__doc__.splitlines()[0])
    parser.add_argument('--plant', required=True,
                        help='plant parameter set: config/plants/<name>.yaml or a path')
    parser.add_argument('-o', '--output', help='write the URDF to this file (default: stdout)')
    args = parser.parse_args(argv)
    from pendubot_model import load_plant
    from pendubot_model.urdf import urdf
    try:
        text = urdf(load_plant(args.plant))
    except (OSError, ValueError) as exc:
        print(f'pendubot urdf: error: {exc}', file=sys.stderr)
        return 2
    if args.output:
        with open(args.output, 'w', encoding='utf-8') as fh:
            fh.write(text)
    else:
        sys.stdout.write(text)
    return 0
