"""A CasADi function called through preallocated numpy buffers.

``Function.__call__`` from Python converts every argument to a ``DM`` and every result back
(for the real-time step's data, 0.3 ms of conversions around a 0.06 ms compiled call).
``Function.buffer`` evaluates into memory that numpy owns instead; this wraps it for the
functions the real-time step calls every control period.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from asv.errors import ConfigurationError

__all__ = ["BufferedFunction"]


class BufferedFunction:
    """``function`` with numpy vectors in and out, without DM conversions.

    Each argument is given as the vector of its nonzeros (a dense input: all its entries,
    column-major); each result comes back as a new array of its nonzeros (a copy: the
    buffers are reused by the next call).

    Parameters
    ----------
    function : casadi.Function

    Raises
    ------
    ConfigurationError
        An argument of the wrong size.
    """

    def __init__(self, function: ca.Function) -> None:
        self.function = function
        self._args = [np.zeros(function.nnz_in(i)) for i in range(function.n_in())]
        self._res = [np.zeros(function.nnz_out(i)) for i in range(function.n_out())]
        self._buffer: Any = None

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        """The results (nonzeros, copied) for ``args`` (nonzeros, in order; fewer than the
        function takes leaves the rest zero)."""
        for i, (dst, src) in enumerate(zip(self._args, args, strict=False)):
            src = np.asarray(src, dtype=float).reshape(-1)
            if src.size != dst.size:
                raise ConfigurationError(
                    f"{self.function.name()}: argument {i} needs {dst.size} values, got {src.size}"
                )
            dst[:] = src
        # A new buffer (and so a new memory of the function) for every call: a QP solver's
        # memory, evaluated again through the same buffer, kept state from the last solve
        # (HPIPM returned another solution from the second call on: test_mpc_rti.py's
        # test_converged_rti_iterates_equal_ipopts_solution fails).
        # Allocating one costs about 10 us.
        self._buffer, trigger = self.function.buffer()
        for i, arg in enumerate(self._args):
            self._buffer.set_arg(i, memoryview(arg))
        for i, res in enumerate(self._res):
            self._buffer.set_res(i, memoryview(res))
        trigger()
        return [res.copy() for res in self._res]

    def stats(self) -> dict:
        """The statistics of the last call (a solver's success and iterations)."""
        return {} if self._buffer is None else self._buffer.stats()
