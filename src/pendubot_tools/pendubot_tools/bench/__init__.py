"""``pendubot bench``: loop, sim, cpu, quality and robustness benchmarks (docs/benchmarks.md).

The ``pendubot`` dispatcher imports this module and calls ``main(argv)``.
"""


def main(argv=None) -> int:
    from .cli import main as _main

    return _main(argv)
