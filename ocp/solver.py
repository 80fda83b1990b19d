"""The solver layer: which NLP solver runs a Transcription, and its statistics in one shape.

The transcription (ocp.transcription) builds f, g and their bounds; this module
says how they are solved and reports every solve the same way, whatever
solver produced it.  Today one solver is offered: IPOPT with MUMPS, exact
Hessian, as casadi ships them.

Why not fatrop (casadi's structure-exploiting interior point, also shipped):
its structure detection needs a stage-wise OCP, each constraint depending on
one interval's states and controls.  Our Hermite-Simpson defects couple a
node to its neighbour's states, which it rejects ("Constraint found
depending on a state of the previous interval"), and the cycle's shared
switch points link stages through q only.  In multiple-shooting form with
per-node inverse-dynamics equalities it needed inertia corrections at every
iteration and failed even from IPOPT's optimum (as measured and reported in
issue 10).  SPRAL instead of MUMPS took the same iterations at 3.6-3.9
times the time per iteration.  Both are therefore not offered.
"""

from __future__ import annotations

import functools
import os
import re
from dataclasses import asdict, dataclass
from pathlib import Path

import casadi as ca

MUMPS_OPTIONS = {"ipopt.mumps_pivot_order": 0, "ipopt.mumps_permuting_scaling": 0,
                 "ipopt.mumps_scaling": 0}
"""MUMPS with the AMD ordering and without its own scalings (IPOPT scales the NLP).
MUMPS's automatic choices (order 7, scalings 7 and 77) took about twice as long per
iteration on the cycle at N = 40 for the same iterates (docs/performance.md, "The
linear solver")."""

DEFAULT_OPTIONS = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                   "ipopt.tol": 1e-8, "ipopt.constr_viol_tol": 1e-10, "ipopt.max_iter": 1000,
                   "ipopt.linear_solver": "mumps", **MUMPS_OPTIONS}
"""IPOPT's options for every climbot OCP (callers add to them, never remove)."""


QUIET = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"}
"""IPOPT's options that silence it, and nothing else."""


def ipopt_solver(name: str, nlp, options: dict | None = None, stop=None,
                 defaults: bool = True) -> tuple[ca.Function, dict]:
    """The one place an NLP solver of `ocp` is built: IPOPT on `nlp` (a dict of SX or MX
    x, p, f, g, or the path of a compiled NLP library).

    Args:
        options: IPOPT options over DEFAULT_OPTIONS (or over QUIET alone, with
            defaults False, for a solver built only to generate code).
        stop: an `interrupts.StopCallback`, IPOPT's iteration callback (the caller keeps
            a reference: IPOPT holds only a pointer).

    Returns (solver, its options without the callback, for the statistics).
    """
    opts = {**(DEFAULT_OPTIONS if defaults else QUIET), **(options or {})}
    if stop is not None:
        opts["iteration_callback"] = stop
    solver = ca.nlpsol(name, "ipopt", nlp if isinstance(nlp, dict) else str(nlp), opts)
    return solver, {k: v for k, v in opts.items() if k != "iteration_callback"}


@functools.lru_cache(maxsize=1)
def versions() -> dict:
    """Versions of casadi and of the IPOPT and MUMPS libraries it loads (from their file
    names in casadi's folder; "unknown" where a name carries none)."""
    folder = Path(ca.__file__).parent
    out = {"casadi": ca.__version__}
    for name, pattern in (("ipopt", r"libipopt\.so\.(\d+\.\d+\.\d+)$"),
                          ("mumps", r"libcoinmumps\.so\.(\d+\.\d+\.\d+)$")):
        found = [m.group(1) for f in folder.iterdir() if (m := re.match(pattern, f.name))]
        out[name] = max(found) if found else "unknown"
    return out


@dataclass(frozen=True)
class SolverStats:
    """One solve's statistics, normalised.

    Attributes:
        solver: "ipopt".
        status: the solver's own return status (IPOPT's return_status).
        success: the solver's own success flag (climbot's checks are separate:
            OCPResult.valid).
        iterations: iterations taken.
        solve_time_s: wall time of the solve, s.
        function_time_s: of which in NLP function evaluations (f, g, derivatives), s.
        linear_solver: the sparse linear solver ("mumps").
        backend: how the functions were evaluated ("sx", "mx" or "compiled").
        threads: OMP_NUM_THREADS as set for the process ("" when unset: MUMPS's
            default); the solve itself runs in one process.
        versions: casadi, ipopt and mumps versions.
    """

    solver: str
    status: str
    success: bool
    iterations: int
    solve_time_s: float
    function_time_s: float
    linear_solver: str
    backend: str
    threads: str
    versions: dict

    def as_dict(self) -> dict:
        return asdict(self)


def ipopt_stats(raw: dict, solve_time_s: float, options: dict, backend: str) -> SolverStats:
    """Normalise casadi's nlpsol stats of an IPOPT solve."""
    function_time_s = sum(v for k, v in raw.items()
                     if k.startswith("t_wall_nlp_") and isinstance(v, (int, float)))
    return SolverStats("ipopt", str(raw.get("return_status", "unknown")),
                       bool(raw.get("success", False)), int(raw.get("iter_count", 0)),
                       float(solve_time_s), float(function_time_s),
                       str(options.get("ipopt.linear_solver", "mumps")), backend,
                       os.environ.get("OMP_NUM_THREADS", ""), versions())
