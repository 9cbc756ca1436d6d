"""Which solver runs the NMPC's NLP, and one solve of it.

* :func:`solver_options`: the CasADi ``nlpsol`` plugin and options for a
  :class:`~mpc.config.SolverConfig` (IPOPT, fatrop or sqpmethod, warm-start settings);
* :func:`compiled_functions`: the NLP's derivative functions compiled to C, cached on disk;
* :class:`NlpSolver`: the solver functions built once per controller (a cold-start one and,
  with ``warm_max_iter``, a warm-start one) and :meth:`NlpSolver.solve`, which returns a
  :class:`SolveResult` with a status: converged, accepted at ``max_iter``, or failed.

What is caught, and what is not: a solve that fails (the solver's status, an error CasADi
raises from inside the solver call, a non-finite solution) is a result with
``status == STATUS_FAILED`` and a reason; the controller decides what to do with it. Ctrl-C
during a solve raises ``KeyboardInterrupt`` (CasADi on its own turns it into an ordinary
failed solve and the interrupt is lost). Nothing else is caught here.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import signal
import subprocess
import tempfile
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from asv.errors import ConfigurationError
from mpc.config import SolverConfig, check_jit_flags
from mpc.problem import NlpProblem

__all__ = [
    "STATUS_FAILED",
    "STATUS_MAX_ITER",
    "STATUS_OK",
    "NlpSolver",
    "SolveResult",
    "cache_dir",
    "compiled_functions",
    "solver_options",
]

#: Status of a solve in the controller's diagnostics: converged, accepted at max_iter, failed.
STATUS_OK, STATUS_MAX_ITER, STATUS_FAILED = 0, 1, 2

#: The NLP functions a solver evaluates; with ``jit`` they are compiled to C (see below).
_NLP_FUNCTIONS = {"grad_f": "nlp_grad_f", "jac_g": "nlp_jac_g", "hess_lag": "nlp_hess_l"}

#: Return statuses that mean "stopped at the iteration limit", by plugin.
_MAX_ITER_STATUSES = (
    "Maximum_Iterations_Exceeded",
    "Maximum iterations reached",
    "SOLVER_RET_LIMITED",
    "MAX_ITER",
)


# ------------------------------------------------------------------------- options, jit


def cache_dir() -> Path:
    """Where compiled NLP functions are kept (``ASV_DOCKING_CACHE`` overrides)."""
    root = os.environ.get("ASV_DOCKING_CACHE")
    return Path(root) if root else Path.home() / ".cache" / "asv-docking" / "nmpc"


def compiled_functions(solver: ca.Function, flags: tuple[str, ...]) -> dict[str, ca.Function]:
    """The solver's derivative functions compiled to a shared library, cached on disk.

    The C code of ``nlp_grad_f``, ``nlp_jac_g`` and ``nlp_hess_l`` is generated (about 1 s)
    and compiled once by :func:`compile_functions` (tens of seconds to minutes: the
    expressions are unrolled over the horizon); later builds of the same problem structure
    load the cached library at once. Weights and maps are parameters, so they never change
    the code.
    """
    flags = check_jit_flags(flags)  # before anything else: they reach a command line
    names = list(_NLP_FUNCTIONS.values())
    compiled = compile_functions([solver.get_function(n) for n in names], flags, "nmpc")
    return dict(zip(_NLP_FUNCTIONS, compiled, strict=True))


def compiler_available() -> bool:
    """Whether the C compiler of ``solver.jit`` (``$CC``, else gcc) is on the PATH."""
    return shutil.which(os.environ.get("CC", "gcc")) is not None


def compile_functions(
    functions: list[ca.Function], flags: tuple[str, ...], stem: str
) -> list[ca.Function]:
    """``functions`` compiled to C in one shared library, cached on disk (:func:`cache_dir`).

    The generated code is hashed with the compiler flags and the CasADi version: the same
    functions load the cached library at once, any change compiles anew. The compiled
    functions evaluate the same expression graphs (the tests compare them with the SX ones).

    Raises
    ------
    ConfigurationError
        A flag not in :data:`mpc.config.JIT_FLAGS`, no compiler, or a failed compilation.
    """
    flags = check_jit_flags(flags)  # they reach the compiler's command line: allow-listed
    cc = os.environ.get("CC", "gcc")
    if not compiler_available():
        raise ConfigurationError(f"solver.jit needs a C compiler; {cc!r} was not found (set CC)")
    with tempfile.TemporaryDirectory() as tmp:
        source_file = f"{stem}_functions.c"
        gen = ca.CodeGenerator(source_file, {"with_header": False})
        for function in functions:
            gen.add(function)
        gen.generate(tmp + os.sep)
        source = Path(tmp, source_file).read_bytes()
        key = hashlib.sha256(source + repr((flags, ca.__version__)).encode()).hexdigest()[:20]
        lib = cache_dir() / f"{stem}_{key}.so"
        if not lib.is_file():
            lib.parent.mkdir(parents=True, exist_ok=True)
            partial = Path(tmp, lib.name)
            cmd = [cc, *flags, "-fPIC", "-shared", str(Path(tmp, source_file)), "-o"]
            result = subprocess.run([*cmd, str(partial)], capture_output=True, text=True)
            if result.returncode != 0:
                raise ConfigurationError(f"compiling the NLP failed: {result.stderr[-500:]}")
            shutil.move(str(partial), lib.with_suffix(".tmp"))
            os.replace(lib.with_suffix(".tmp"), lib)  # atomic: another process may race us
    return [ca.external(function.name(), str(lib)) for function in functions]


def solver_options(cfg: SolverConfig, equality: list[bool]) -> tuple[str, dict]:
    """The ``nlpsol`` plugin name and its options for ``cfg``.

    ``equality`` says which constraint rows are equalities (fatrop's structure detection
    needs it). ``cfg.options`` are applied last (allow-listed and typed by
    :class:`~mpc.config.SolverConfig`, see :data:`mpc.config.SOLVER_OPTIONS`).
    """
    common: dict[str, Any] = {"print_time": False, "error_on_fail": False}
    if cfg.name == "ipopt":
        opts = {
            **common,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.max_iter": cfg.max_iter,
            "ipopt.tol": cfg.tol,
            "ipopt.acceptable_tol": 10 * cfg.tol,
            "ipopt.acceptable_iter": 3,
            "ipopt.hessian_approximation": cfg.hessian,
        }
        if cfg.warm_start:
            opts.update(
                {
                    "ipopt.warm_start_init_point": "yes",
                    "ipopt.mu_init": cfg.mu_init,
                    "ipopt.warm_start_bound_push": 1e-6,
                    "ipopt.warm_start_slack_bound_push": 1e-6,
                    "ipopt.warm_start_mult_bound_push": 1e-6,
                }
            )
    elif cfg.name == "fatrop":
        opts = {
            **common,
            "structure_detection": "auto",
            "equality": equality,
            "fatrop.print_level": 0,
            "fatrop.max_iter": cfg.max_iter,
            "fatrop.tol": cfg.tol,
            # Warm start is the initial guess and mu_init alone: CasADi 3.8's fatrop refuses
            # "warm_start_init_point" at the first solve ("option not supported").
            "fatrop.mu_init": cfg.mu_init if cfg.warm_start else 1e-1,
        }
    else:  # sqpmethod
        opts = {
            **common,
            "qpsol": "qrqp",
            "qpsol_options": {"print_iter": False, "print_header": False, "error_on_fail": False},
            "max_iter": cfg.max_iter,
            "tol_du": cfg.tol,
            "tol_pr": cfg.tol,
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
            "hessian_approximation": "exact" if cfg.hessian == "exact" else "limited-memory",
        }
    opts.update(dict(cfg.options))
    return cfg.name, opts


# --------------------------------------------------------------------------------- solve


@contextmanager
def _interrupts_noted() -> Iterator[list[BaseException]]:
    """A list that gets what SIGINT's Python handler raised during the block.

    CasADi looks for Ctrl-C during a solve by running Python's signal handlers; the
    KeyboardInterrupt (or whatever a user's handler raises) stops the solver, which then
    reports an ordinary failure (IPOPT: ``NonIpopt_Exception_Thrown``) and the exception is
    gone. Wrapping the handler for the solve keeps it. Python runs signal handlers in the main
    thread only, so elsewhere (and with no Python handler installed) nothing is wrapped.
    """
    noted: list[BaseException] = []
    previous = signal.getsignal(signal.SIGINT)
    if threading.current_thread() is not threading.main_thread() or not callable(previous):
        yield noted
        return

    def handler(signum: int, frame: Any) -> None:
        try:
            previous(signum, frame)
        except BaseException as exc:
            noted.append(exc)
            raise

    signal.signal(signal.SIGINT, handler)
    try:
        yield noted
    finally:
        signal.signal(signal.SIGINT, previous)


@dataclass(frozen=True)
class SolveResult:
    """One solve: its status and, unless it failed, the solution.

    Attributes
    ----------
    status : int
        ``STATUS_OK``, ``STATUS_MAX_ITER`` (stopped at the limit, primal feasible, accepted)
        or ``STATUS_FAILED``.
    message : str
        The solver's return status, or why the solve counts as failed.
    w, lam_x, lam_g : ndarray or None
        Primal solution and multipliers (None when failed).
    cost : float
        Objective at ``w`` (NaN when failed).
    iterations : int
    seconds : float
        Wall time of the solver call.
    """

    status: int
    message: str
    w: np.ndarray | None = None
    lam_x: np.ndarray | None = None
    lam_g: np.ndarray | None = None
    cost: float = float("nan")
    iterations: int = 0
    seconds: float = 0.0

    @property
    def failed(self) -> bool:
        return self.status == STATUS_FAILED


class NlpSolver:
    """The solver functions of one NLP, built once, and single solves of it.

    Parameters
    ----------
    nlp : NlpProblem
    cfg : SolverConfig

    Attributes
    ----------
    cold, warm : casadi.Function
        The ``nlpsol`` used for a solve without and with a previous plan (the same function
        unless ``warm_max_iter`` gives warm-started solves their own iteration limit).
    """

    def __init__(self, nlp: NlpProblem, cfg: SolverConfig) -> None:
        self.nlp = nlp
        self.config = cfg
        plugin, opts = solver_options(cfg, list(nlp.lbg == nlp.ubg))
        problem = {"x": nlp.w, "p": nlp.p, "f": nlp.f, "g": nlp.g}
        self.cold = ca.nlpsol("nmpc", plugin, problem, opts)
        if cfg.jit:
            opts = {**opts, **compiled_functions(self.cold, cfg.jit_flags)}
            self.cold = ca.nlpsol("nmpc", plugin, problem, opts)
        # A warm-started solve may get its own, smaller iteration limit (a real-time-iteration
        # flavour): the first solve of an episode, from a cold guess, keeps max_iter.
        self.warm = self.cold
        if cfg.warm_max_iter is not None and cfg.warm_max_iter != cfg.max_iter:
            key = {"ipopt": "ipopt.max_iter", "fatrop": "fatrop.max_iter"}.get(plugin, "max_iter")
            self.warm = ca.nlpsol("nmpc_warm", plugin, problem, {**opts, key: cfg.warm_max_iter})
        self._last = self.cold

    def stats(self) -> dict[str, Any]:
        """The statistics of the last solve (CasADi's ``stats()``)."""
        return self._last.stats()

    def solve(
        self,
        x0: np.ndarray,
        p: np.ndarray,
        lbx: np.ndarray,
        ubx: np.ndarray,
        lam_x0: np.ndarray,
        lam_g0: np.ndarray,
        warm: bool,
    ) -> SolveResult:
        """One solve from the initial guess ``x0`` and multipliers, with parameters ``p``.

        Raises
        ------
        KeyboardInterrupt
            Ctrl-C (SIGINT) arrived during the solve (or what a SIGINT handler installed by
            the caller raised then).
        """
        function = self.warm if warm else self.cold
        self._last = function
        nlp = self.nlp
        start = time.perf_counter()
        with _interrupts_noted() as interrupted:
            try:
                sol = function(
                    x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=nlp.lbg, ubg=nlp.ubg, lam_x0=lam_x0,
                    lam_g0=lam_g0,
                )  # fmt: skip
                error = ""
            except RuntimeError as exc:  # CasADi's errors from inside the solver call
                sol, error = None, f"{type(exc).__name__}: {exc}"
        seconds = time.perf_counter() - start
        stats = function.stats()
        ret = str(stats.get("return_status", ""))
        if interrupted and not isinstance(interrupted[0], KeyboardInterrupt):
            raise interrupted[0]  # a user's SIGINT handler raised something else
        if interrupted or "KeyboardInterrupt" in ret or "KeyboardInterrupt" in error:
            raise KeyboardInterrupt(f"interrupted during the NMPC solve ({ret or error})")
        iterations = int(stats.get("iter_count", 0))
        if sol is None:
            return SolveResult(STATUS_FAILED, error, iterations=iterations, seconds=seconds)
        w = np.asarray(sol["x"]).reshape(-1)
        g = np.asarray(sol["g"]).reshape(-1)
        status, message = self._judge(stats, w, g, lbx, ubx)
        if status == STATUS_FAILED:
            return SolveResult(status, message, iterations=iterations, seconds=seconds)
        return SolveResult(
            status,
            message,
            w=w,
            lam_x=np.asarray(sol["lam_x"]).reshape(-1),
            lam_g=np.asarray(sol["lam_g"]).reshape(-1),
            cost=float(sol["f"]),
            iterations=iterations,
            seconds=seconds,
        )

    def _judge(self, stats: dict, w: np.ndarray, g: np.ndarray, lbx, ubx) -> tuple[int, str]:
        """Status of a solve: success, accepted at max_iter, or failed (with a reason)."""
        ret = str(stats.get("return_status", ""))
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(g))):
            return STATUS_FAILED, f"non-finite solution ({ret})"
        if stats.get("success", False):
            return STATUS_OK, ret
        cfg = self.config
        if ret in _MAX_ITER_STATUSES and cfg.accept_max_iter:
            viol = max(
                float(np.max(np.maximum(self.nlp.lbg - g, 0.0), initial=0.0)),
                float(np.max(np.maximum(g - self.nlp.ubg, 0.0), initial=0.0)),
                float(np.max(np.maximum(lbx - w, 0.0), initial=0.0)),
                float(np.max(np.maximum(w - ubx, 0.0), initial=0.0)),
            )
            if viol <= cfg.feasibility_tol:
                return STATUS_MAX_ITER, ret
            return STATUS_FAILED, f"{ret} with constraint violation {viol:.3g}"
        return STATUS_FAILED, ret or "solver failed"
