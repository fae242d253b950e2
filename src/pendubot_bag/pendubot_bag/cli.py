"""``pendubot bag {record,play,info,reindex}``.

The project's ``pendubot`` dispatcher calls ``main(argv)`` with everything after
``bag``; ``python -m pendubot_bag.cli ...`` works too.
"""

import argparse
import json
import sys


def build_parser():
    from . import player, recorder
    from .writer import available_compressions
    parser = argparse.ArgumentParser(prog='pendubot bag',
                                     description='record, play and inspect MCAP bags')
    sub = parser.add_subparsers(dest='command', required=True)
    recorder.add_arguments(sub.add_parser('record', help='record topics to a bag'))
    player.add_arguments(sub.add_parser('play', help='replay a bag'))
    p = sub.add_parser('info', help='summarise a bag')
    p.add_argument('bag')
    p.add_argument('--json', action='store_true', help='machine-readable output')
    p = sub.add_parser('reindex', help='rebuild summary and metadata.yaml of a bag')
    p.add_argument('bag')
    p.add_argument('--compression', choices=available_compressions(), default=None)
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    if args.command == 'record':
        from . import recorder
        return recorder.run_from_args(args)
    if args.command == 'play':
        from . import player
        return player.run_from_args(args)
    from .reader import BagError
    try:
        if args.command == 'info':
            from .info import bag_info, format_info
            info = bag_info(args.bag)
            if args.json:
                print(json.dumps(info, default=str, indent=2))
            else:
                print(format_info(info))
            return 0
        if args.command == 'reindex':
            from .reader import reindex
            n = reindex(args.bag, compression=args.compression)
            print(f'reindexed {args.bag}: {n} messages kept'
                  + (f', {len(n.damaged)} damaged record(s) skipped' if n.damaged else ''))
            for off in n.damaged:
                print(f'  skipped {off[0]} at byte {off[1]}: {off[2]}')
            for b in n.backups:
                print(f'  original kept as {b}')
            return 0
    except (BagError, OSError, ValueError, KeyError, TypeError) as exc:
        # a damaged or hostile bag: one line naming the problem, never a traceback
        print(f'pendubot bag {args.command}: {args.bag}: {exc}', file=sys.stderr)
        return 2
    return 2


if __name__ == '__main__':
    sys.exit(main())
