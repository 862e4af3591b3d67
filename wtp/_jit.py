"""The compiler of the control cycle's numeric kernels.

The cycle's arithmetic (forward and inverse kinematics, the motion
estimator, the compensation, the admittance, the joint map) runs in
functions compiled by numba, so that a whole control step costs a few
microseconds instead of tens: a cycle of small vectors in the interpreter
is dominated by the interpreter, not by the arithmetic.

Every kernel is decorated with :func:`kernel`:

- ``cache=True``: the machine code is written next to the module
  (``__pycache__``) on the first call and loaded from there afterwards, so
  only the first run on a machine pays the compilation (seconds); a
  read-only installation compiles again in each process instead.
- ``nogil=True``: a kernel releases the interpreter lock, so the recorder's
  thread cannot delay it.
- ``error_model="numpy"``: division by zero gives ``inf``/``nan`` as in
  numpy instead of raising inside the kernel; kernels report problems by a
  status code they return, never by exceptions.

Kernels take only float64/int64 numpy arrays and scalars, write results
into output arrays given by the caller and return a status ``int`` (0: ok)
or a float; they never allocate in the cycle. The Python classes around them
(:class:`~wtp.runtime.kalman.MotionEstimator`, ...) own the arrays and keep
their documented interfaces; :mod:`wtp.runtime.controller` calls the same
kernels from one fused kernel.
"""

from __future__ import annotations

import numba

__all__ = ["kernel"]


def kernel(fn=None, **options):
    """Compile ``fn`` as a cycle kernel (see the module docstring).

    Usable bare (``@kernel``) or with extra numba options
    (``@kernel(inline="always")``).
    """
    opts = {"cache": True, "nogil": True, "error_model": "numpy", "fastmath": False}
    opts.update(options)
    if fn is None:
        return lambda f: numba.njit(**opts)(f)
    return numba.njit(**opts)(fn)
