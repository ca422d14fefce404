"""Ctrl-C (or `kill`) that stops a run cleanly: one line, no traceback, nothing half-written.

Two parts. `deferred_interrupts` holds a SIGINT or SIGTERM back while a C library runs (CasADi turns a
KeyboardInterrupt raised inside IPOPT into a failed solve and carries on, so an interrupt would silently change an
NMPC result) and delivers it once the library has returned. `exit_on_interrupt` turns a KeyboardInterrupt at the top
of a command into one line on stderr and exit status 130 (the shell's for SIGINT), and a SIGTERM into the same clean
stop with status 143: a job started in the background from a script has SIGINT ignored, so `kill PID` is how such
a job is stopped.
"""
from __future__ import annotations

import contextlib
import functools
import signal
import sys
import threading
from typing import Callable, Iterator


class Terminated(KeyboardInterrupt):
    """A SIGTERM inside a command wrapped by exit_on_interrupt: raised like Ctrl-C, so that the same clean-up runs."""


def _raise_terminated(signum, frame):
    raise Terminated


@contextlib.contextmanager
def deferred_interrupts() -> Iterator[None]:
    """Within the block a SIGINT or SIGTERM is only noted; leaving the block raises KeyboardInterrupt for a SIGINT
    and delivers a SIGTERM to the handler that was there before (exit_on_interrupt's raises Terminated; the default
    ends the process). Off the main thread (where Python cannot install signal handlers) the block runs as it is."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught = []
    previous = {sig: signal.signal(sig, lambda signum, frame: caught.append(signum))
                for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if signal.SIGTERM in caught:  # (ignored, if it was ignored before)
        signal.raise_signal(signal.SIGTERM)
    if signal.SIGINT in caught:
        raise KeyboardInterrupt


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Within the block a SIGTERM raises Terminated (a KeyboardInterrupt), so that `kill PID` takes the same clean
    way out as Ctrl-C; the previous handler is restored on leaving. Off the main thread the block runs as it is."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextlib.contextmanager
def handlers_kept() -> Iterator[None]:
    """SIGINT's and SIGTERM's handlers as they were before the block, put back after it. For a library that installs
    its own: after `ray.init` a SIGTERM prints a C stack dump and aborts the process, past the sweep's clean
    stop (and its one line). Off the main thread the block runs as it is."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    saved = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in saved.items():
            if handler is not None:  # (None: installed outside Python; nothing to put back)
                signal.signal(sig, handler)


def exit_on_interrupt(prog: str, what: str = "nothing was written") -> Callable:
    """Decorator of a command's main(): a KeyboardInterrupt ends it with `prog: interrupted; <what>` (status 130),
    a SIGTERM with `prog: terminated; <what>` (status 143)."""
    def wrap(main: Callable) -> Callable:
        @functools.wraps(main)
        def run(*args, **kwargs):
            try:
                with sigterm_as_interrupt():
                    return main(*args, **kwargs)
            except Terminated:
                print(f"{prog}: terminated; {what}", file=sys.stderr)
                raise SystemExit(143) from None
            except KeyboardInterrupt:
                print(f"{prog}: interrupted; {what}", file=sys.stderr)
                raise SystemExit(130) from None
        return run
    return wrap
