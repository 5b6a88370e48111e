"""`python -m fmrc` and the `fmrc` command (both call ``entry``)."""

import sys

from .launch import guard_startup


def entry() -> int:
    guard_startup()  # first: a signal during the imports below must never be lost (see guard_startup)
    from .cli import main

    return main()


if __name__ == "__main__":
    sys.exit(entry())
