"""Stopping long runs cleanly: Ctrl-C ends a solve within one IPOPT iteration.

CasADi calls Python's signal check while IPOPT runs and swallows the
KeyboardInterrupt that the default handler raises there, so a solve would
run on, and a run would go on to the next one.  `install()` replaces the
handler: outside a solve it raises KeyboardInterrupt at once; inside one it
only sets a flag, which `StopCallback` (IPOPT's iteration callback) reads to
stop IPOPT at its next iteration, and `check()` then raises.  A solve that
was stopped therefore never returns a result, and nothing is cached for it.

Worker processes forked from the parent inherit the handler.  They also ask
the kernel to kill them when their parent dies (`die_with_parent`), so a
SIGKILL of the parent leaves no orphans.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys

import casadi as ca

from climbot.runtime.errors import Interrupted

_state = {"requested": False, "solving": 0, "heartbeat": None}


def _handler(signum, frame):
    _state["requested"] = True
    if not _state["solving"]:
        raise Interrupted("interrupted")


def install() -> None:
    """Route SIGINT through this module (the command line calls it once)."""
    _state["requested"] = False
    signal.signal(signal.SIGINT, _handler)


def requested() -> bool:
    """Whether an interrupt arrived since `install()`."""
    return _state["requested"]


def check() -> None:
    """Raise Interrupted (a KeyboardInterrupt) if an interrupt arrived."""
    if _state["requested"]:
        raise Interrupted("interrupted")


@contextlib.contextmanager
def solving(heartbeat=None):
    """Mark a solver call: an interrupt inside it stops IPOPT instead of raising.

    `heartbeat(objective)`, if given, is called at every IPOPT iteration of the solves
    whose callback is a `StopCallback` (a long solve's progress)."""
    _state["solving"] += 1
    outer, _state["heartbeat"] = _state["heartbeat"], heartbeat or _state["heartbeat"]
    try:
        yield
    finally:
        _state["solving"] -= 1
        _state["heartbeat"] = outer
    check()


class StopCallback(ca.Callback):
    """IPOPT iteration callback that ends the solve when an interrupt has arrived
    (IPOPT then returns User_Requested_Stop)."""

    def __init__(self, nx: int, ng: int, np_: int):
        ca.Callback.__init__(self)
        self._sizes = {"x": nx, "lam_x": nx, "g": ng, "lam_g": ng, "lam_p": np_, "f": 1}
        self.construct("stop_on_interrupt", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self._sizes.get(ca.nlpsol_out(i), 0), 1)

    def eval(self, arg):
        beat = _state["heartbeat"]
        if beat is not None and not _state["requested"]:
            beat(float(arg[ca.nlpsol_out().index("f")]))
        return [1 if _state["requested"] else 0]  # nonzero: stop


def die_with_parent() -> None:
    """In a worker: be killed (SIGKILL) when the parent process dies (Linux; elsewhere a
    no-op)."""
    if not sys.platform.startswith("linux"):
        return
    libc = ctypes.CDLL(None, use_errno=True)
    pr_set_pdeathsig = 1
    libc.prctl(pr_set_pdeathsig, signal.SIGKILL, 0, 0, 0)
    if os.getppid() == 1:  # the parent died before the request took effect
        os._exit(1)
