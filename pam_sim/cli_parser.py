"""An argparse parser whose usage errors are one line on stderr and exit code 2."""

from __future__ import annotations

import argparse
import sys
from typing import NoReturn

__all__ = ['EXIT_BAD_INPUT', 'OneLineParser']

#: Exit code of every pam_manipulator command line for bad input (argparse's own).
EXIT_BAD_INPUT = 2


class OneLineParser(argparse.ArgumentParser):
    """
    ``argparse.ArgumentParser`` that reports a usage error as ``PROG: error: MESSAGE`` only.

    argparse prints the whole usage block before the message (eleven lines for
    ``pam_identify``); ``--help`` still shows it.
    """

    def error(self, message: str) -> NoReturn:
        """Print ``PROG: error: MESSAGE`` on stderr and exit with code 2."""
        print(f'{self.prog}: error: {message}', file=sys.stderr)
        raise SystemExit(EXIT_BAD_INPUT)
