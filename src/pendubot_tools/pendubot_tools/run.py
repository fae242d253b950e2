"""``pendubot run PKG EXE [ARGS...]``: what ``ros2 run`` does, for machines without ros2cli.

It replaces this process with the installed executable, passing the arguments through
unchanged, so ``--ros-args -p name:=value --params-file f.yaml -r from:=to`` work as usual.
"""
import argparse
import os
import sys

from pendubot_bringup.paths import find_executable, list_executables


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if len(argv) < 2 or argv[0] in ('-h', '--help'):
        parser = argparse.ArgumentParser(prog='pendubot run', description=__doc__.splitlines()[0])
        parser.add_argument('package')
        parser.add_argument('executable')
        parser.add_argument('args', nargs=argparse.REMAINDER)
        parser.print_help()
        if len(argv) == 1:
            print(f'\nexecutables of {argv[0]}: {" ".join(list_executables(argv[0])) or "(none)"}')
        return 0 if argv[:1] in (['-h'], ['--help']) else 2
    package, executable, rest = argv[0], argv[1], argv[2:]
    try:
        path = find_executable(package, executable)
    except FileNotFoundError as exc:
        print(f'pendubot run: {exc}', file=sys.stderr)
        return 2
    os.execv(str(path), [str(path)] + rest)
    return 0  # not reached


if __name__ == '__main__':
    sys.exit(main())
