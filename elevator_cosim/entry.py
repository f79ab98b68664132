"""The ``elevator-cosim`` console script: :func:`elevator_cosim.cli.console_main`, with a Ctrl-C or
SIGTERM that lands while the CLI itself is being imported one line too (exit 130 or 143, no traceback).

Only :mod:`signal` and :mod:`sys` are imported before the handlers are in place.
"""

import signal
import sys


class _Terminated(KeyboardInterrupt):
    signum = signal.SIGTERM


def _terminated(signum, frame):  # noqa: ANN001 -- a signal handler
    raise _Terminated("terminated")


def main() -> None:
    """Entry point of the console script."""
    signal.signal(signal.SIGTERM, _terminated)
    try:
        from elevator_cosim.cli import console_main
    except KeyboardInterrupt as exc:  # the import was cut short: nothing ran yet
        terminated = isinstance(exc, _Terminated)
        sys.stderr.write(f"elevator-cosim: error: {'terminated' if terminated else 'interrupted'}\n")
        for sig in (signal.SIGINT, signal.SIGTERM):  # the shutdown's default actions would kill us instead
            signal.signal(sig, signal.SIG_IGN)
        sys.exit(143 if terminated else 130)
    console_main()


if __name__ == "__main__":
    main()
