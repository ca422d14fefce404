"""Ctrl-C that stops a run cleanly: one line, no traceback, nothing half-written.

Two parts. `deferred_interrupts` holds a SIGINT back while a C library runs (CasADi turns a KeyboardInterrupt
raised inside IPOPT into a failed solve and carries on, so an interrupt would silently change an NMPC result) and
raises it once the library has returned. `exit_on_interrupt` turns a KeyboardInterrupt at the top of a command into
one line on stderr and exit status 130 (the shell's for SIGINT).
"""
from __future__ import annotations

import contextlib
import functools
import signal
import sys
import threading
from typing import Callable, Iterator


@contextlib.contextmanager
def deferred_interrupts() -> Iterator[None]:
    """Within the block a SIGINT is only noted; leaving the block raises KeyboardInterrupt if one came. Off the
    main thread (where Python cannot install signal handlers) the block runs as it is."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if caught:
        raise KeyboardInterrupt


def exit_on_interrupt(prog: str, what: str = "nothing was written") -> Callable:
    """Decorator of a command's main(): a KeyboardInterrupt ends it with `prog: interrupted; <what>`."""
    def wrap(main: Callable) -> Callable:
        @functools.wraps(main)
        def run(*args, **kwargs):
            try:
                return main(*args, **kwargs)
            except KeyboardInterrupt:
                print(f"{prog}: interrupted; {what}", file=sys.stderr)
                raise SystemExit(130) from None
        return run
    return wrap
