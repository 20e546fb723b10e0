"""HHT-alpha time integration of linear systems M a + C v + K x = f(t).

Hilber, Hughes & Taylor (1977), with the equation of motion taken at t_{n+1+alpha}:

    M a_{n+1} + (1 + alpha)(C v_{n+1} + K x_{n+1}) - alpha (C v_n + K x_n)
        = (1 + alpha) f_{n+1} - alpha f_n,
    x_{n+1} = x_n + dt v_n + dt^2 ((1/2 - beta) a_n + beta a_{n+1}),
    v_{n+1} = v_n + dt ((1 - gamma) a_n + gamma a_{n+1}),

-1/3 <= alpha <= 0, beta = (1 - alpha)^2 / 4, gamma = 1/2 - alpha (second order, unconditionally
stable, spectral radius at infinity rho_inf = (1 + alpha) / (1 - alpha)).  The paper uses
alpha = -0.05, beta = 0.275625, gamma = 0.55.  The effective matrix
M + (1 + alpha)(gamma dt C + beta dt^2 K) is factorised once.
"""
from __future__ import annotations

import ctypes
import functools
import glob
import importlib.util
import os
import sys
import threading

import numba
import numpy as np
import scipy.sparse as sp

from ..errors import SubsystemDiverged


def mkl_runtime() -> ctypes.CDLL:
    """MKL's runtime library ``mkl_rt``, which pypardiso installs (ImportError without it)."""
    if importlib.util.find_spec("pypardiso") is None:
        raise ImportError("pypardiso is not installed")
    return _mkl_runtime()


@functools.cache
def _mkl_runtime() -> ctypes.CDLL:
    """``$PYPARDISO_MKL_RT``, else the environment's own ``lib/libmkl_rt*`` (pip's and conda's
    place), else pypardiso's search, which walks all of ``sys.prefix/lib`` for each solver it
    makes (0.3-0.7 s each in a full environment)."""
    env = os.environ.get("PYPARDISO_MKL_RT")
    found = [env] if env else sorted(
        glob.glob(os.path.join(sys.prefix, "lib", "libmkl_rt*"))
        + glob.glob(os.path.join(sys.prefix, "Library", "bin", "mkl_rt*.dll")), key=len)
    for path in found:
        try:
            return ctypes.CDLL(path)
        except OSError:
            continue
    from pypardiso.pardiso_wrapper import PyPardisoSolver
    return PyPardisoSolver().libmkl


class _PardisoCholesky:
    """MKL PARDISO factorisation of a symmetric positive definite matrix (mtype 2, upper part).

    ``ordering``: a fill-reducing permutation (PARDISO's, 1-based) to use instead of METIS's
    (about 0.4 s of the analysis at 80k DOFs), e.g. the :attr:`ordering` of a factorisation of
    a matrix with the same sparsity pattern; without one, METIS's is kept in :attr:`ordering`.
    """

    def __init__(self, A: sp.spmatrix, ordering: np.ndarray | None = None):
        n = A.shape[0]
        if ordering is not None and not np.array_equal(np.sort(ordering), np.arange(1, n + 1)):
            raise ValueError(f"ordering is not a permutation of 1..{n}")
        self._pardiso = mkl_runtime().pardiso
        self._pardiso.restype = None
        self._pt = np.zeros(64, dtype=np.int64)  # PARDISO's handle (64-bit platforms)
        self.n = n
        # own settings (iparm[0] = 1): METIS ordering, its OpenMP version (iparm[1] = 3, threaded:
        # the same permutation as the serial 2 at 80k DOFs), returned in perm (iparm[4] = 2)
        # or the given one (1); iparm[24] = 0 (forward/backward substitution): threaded,
        # 104 ms at 189k DOFs on 2 cores, where 1 takes 205 ms and 2 112 ms.
        # Threaded solves are not bitwise reproducible (last-bit differences in ~1 of 40 solves);
        # the CNR mode iparm[33] = n_threads is, at twice the substitution time (213 ms).
        self._iparm = np.zeros(64, dtype=np.int32)
        self._iparm[[0, 1, 4, 24]] = (1, 3, 2 if ordering is None else 1, 0)
        # PARDISO reads the permutation from it, or writes METIS's into it
        self.ordering = np.zeros(n, np.int32) if ordering is None else np.array(ordering, np.int32)
        U = sp.triu(A, format="csr")
        U.sort_indices()
        self._data = np.ascontiguousarray(U.data, dtype=np.float64)
        self._ia = (U.indptr + 1).astype(np.int32)
        self._ja = (U.indices + 1).astype(np.int32)
        self._call(12, np.zeros(self.n))

    def _call(self, phase: int, b: np.ndarray) -> np.ndarray:
        b = np.asfortranarray(b, dtype=np.float64)
        x = np.zeros_like(b)
        err = ctypes.c_int32(0)
        i32, f64 = ctypes.POINTER(ctypes.c_int32), ctypes.POINTER(ctypes.c_double)
        self._pardiso(
            self._pt.ctypes.data_as(ctypes.POINTER(ctypes.c_int64)),
            ctypes.byref(ctypes.c_int32(1)),
            ctypes.byref(ctypes.c_int32(1)), ctypes.byref(ctypes.c_int32(2)),
            ctypes.byref(ctypes.c_int32(phase)), ctypes.byref(ctypes.c_int32(self.n)),
            self._data.ctypes.data_as(f64), self._ia.ctypes.data_as(i32),
            self._ja.ctypes.data_as(i32), self.ordering.ctypes.data_as(i32),
            ctypes.byref(ctypes.c_int32(1 if b.ndim == 1 else b.shape[1])),
            self._iparm.ctypes.data_as(i32), ctypes.byref(ctypes.c_int32(0)),
            b.ctypes.data_as(f64), x.ctypes.data_as(f64), ctypes.byref(err))
        if err.value != 0:
            raise RuntimeError(f"PARDISO error {err.value} (phase {phase})")
        return x

    def __call__(self, b: np.ndarray) -> np.ndarray:
        return self._call(33, b)

    def __del__(self):
        try:
            self._call(-1, np.zeros(self.n))
        except (AttributeError, TypeError, RuntimeError, OSError, ImportError):  # at shutdown
            pass


def sparse_backend() -> str:
    """The library :func:`factorize` uses here: MKL PARDISO (pypardiso, x86-64 only), else
    CHOLMOD (scikit-sparse, optional), else SciPy's SuperLU (everywhere; slower, more memory)."""
    try:
        mkl_runtime()
        return "MKL PARDISO"
    except (ImportError, OSError):
        pass
    try:
        __import__("sksparse.cholmod")
        return "CHOLMOD"
    except ImportError:
        return "SuperLU (scipy)"


def factorize(A: sp.spmatrix, ordering: np.ndarray | None = None):
    """Factorise a sparse symmetric positive definite ``A`` once; returns ``solve(b)``.

    MKL PARDISO (pypardiso) when available, else CHOLMOD (scikit-sparse), else SuperLU
    (:func:`sparse_backend` names the one in use).  With PARDISO, ``solve.ordering`` is its
    fill-reducing permutation, which ``ordering`` gives back to a later factorisation of the
    same pattern (the others ignore it).
    """
    try:
        return _PardisoCholesky(A, ordering)
    except ImportError:
        pass
    try:
        from sksparse.cholmod import cholesky
    except ImportError:
        import scipy.sparse.linalg as spla
        return spla.splu(sp.csc_matrix(A)).solve
    return cholesky(sp.csc_matrix(A))


class _Pending:
    """``solve(b)`` of ``make(*args)`` (a factorisation) run in a background thread, waited for
    at the first solve, where its error, if any, is raised: the caller's other set-up work
    (another subsystem's, the static start) overlaps the factorisation."""

    def __init__(self, make, *args):
        self._solve, self._error = None, None
        self._thread = threading.Thread(target=self._run, args=(make, args), daemon=True,
                                        name="factorize")
        self._thread.start()

    def _run(self, make, args) -> None:
        try:
            self._solve = make(*args)
        except Exception as exc:  # noqa: BLE001 - re-raised by the first solve
            self._error = exc

    def __call__(self, b: np.ndarray) -> np.ndarray:
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        if self._error is not None:
            raise self._error
        return self._solve(b)


class _MKLMatrix:
    """y = A x with MKL sparse BLAS (inspector-executor, multithreaded) for a CSR matrix A.

    ``symmetric``: only the upper triangle is stored and read (half the memory traffic of this
    memory-bound product: 6.6 vs 8.0 ms at 189k DOFs, 7.8 M non-zeros).
    """

    _OP, _GENERAL, _SYMMETRIC, _UPPER, _NON_UNIT = 10, 20, 21, 41, 50  # MKL enums

    class _Descr(ctypes.Structure):
        _fields_ = [("type", ctypes.c_int), ("mode", ctypes.c_int), ("diag", ctypes.c_int)]

    def __init__(self, A: sp.csr_matrix, symmetric: bool = False):
        self._lib = mkl_runtime()
        self._lib.mkl_sparse_d_mv.argtypes = [ctypes.c_int, ctypes.c_double, ctypes.c_void_p,
                                              self._Descr, ctypes.c_void_p, ctypes.c_double,
                                              ctypes.c_void_p]
        A = sp.csr_matrix(sp.triu(A) if symmetric else A)
        A.sort_indices()
        self._ptr, self._ind = A.indptr.astype(np.int32), A.indices.astype(np.int32)
        self._val = np.ascontiguousarray(A.data, dtype=np.float64)
        self._handle, i32 = ctypes.c_void_p(), ctypes.POINTER(ctypes.c_int32)
        status = self._lib.mkl_sparse_d_create_csr(
            ctypes.byref(self._handle), 0, A.shape[0], A.shape[1],
            self._ptr.ctypes.data_as(i32), self._ptr[1:].ctypes.data_as(i32),
            self._ind.ctypes.data_as(i32),
            self._val.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))
        self._descr = self._Descr(self._SYMMETRIC if symmetric else self._GENERAL, self._UPPER,
                                  self._NON_UNIT)
        if status == 0:
            self._lib.mkl_sparse_set_mv_hint(self._handle, self._OP, self._descr, 10 ** 6)
            status = self._lib.mkl_sparse_optimize(self._handle)
        if status != 0:
            raise ImportError(f"MKL sparse BLAS unavailable (status {status})")
        self.shape = A.shape

    def __matmul__(self, x: np.ndarray) -> np.ndarray:
        x = np.ascontiguousarray(x, dtype=np.float64)
        y = np.empty(self.shape[0])
        status = self._lib.mkl_sparse_d_mv(self._OP, 1.0, self._handle, self._descr,
                                           x.ctypes.data, 0.0, y.ctypes.data)
        if status != 0:
            raise RuntimeError(f"mkl_sparse_d_mv failed (status {status})")
        return y

    def __del__(self):
        try:
            self._lib.mkl_sparse_destroy(self._handle)
        except (AttributeError, TypeError, OSError):  # at interpreter shutdown
            pass


def fast_matvec(A: sp.spmatrix, min_size: int = 20000, symmetric: bool = False):
    """An object with ``A @ x``: MKL sparse BLAS (multithreaded, 1.5x scipy on 2 cores at 200k
    DOFs; ``symmetric`` A: upper triangle only, 1.2x more) for matrices of at least ``min_size``
    rows when available, else the scipy CSR matrix (faster for small matrices, where MKL's
    per-call overhead dominates)."""
    if A.shape[0] < min_size:
        return sp.csr_matrix(A)
    try:
        return _MKLMatrix(A, symmetric)
    except (ImportError, OSError, AttributeError):
        return sp.csr_matrix(A)


@numba.njit(cache=True)
def _scatter_add(out, rows, values):
    """``out[rows] += values`` (``rows`` unique), without numpy's fancy-indexing temporaries."""
    for k in range(rows.size):
        out[rows[k]] += values[k]


def check_finite(x: np.ndarray, t: float, name: str, quantity: str, limit: float) -> None:
    """Raise SubsystemDiverged when ``x`` has a non-finite entry or one above ``limit``."""
    peak = float(np.max(np.abs(x))) if x.size else 0.0
    if not peak < limit:
        raise SubsystemDiverged(name, t, f"max |{quantity}|", peak)


class LinearIntegrator:
    """State (t, x, v, a, f) and the common API of the linear step integrators.

    The damping matrix is ``C + rayleigh_beta * K`` (the Rayleigh part is applied through K,
    saving a matrix product).  ``limit`` is the largest |x| accepted before SubsystemDiverged.
    """

    def __init__(self, C, K, dt: float, rayleigh_beta: float, name: str, limit: float):
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt!r}")
        self.C, self.K, self.dt = sp.csr_matrix(C), sp.csr_matrix(K), float(dt)
        self.rayleigh_beta, self.name, self.limit = float(rayleigh_beta), name, float(limit)
        self.C.sum_duplicates()
        self.K.sum_duplicates()
        self._c_rows = np.flatnonzero(np.diff(self.C.indptr))  # boundary dashpots: few rows
        self._c_sub = self.C[self._c_rows]
        self._K_mv = fast_matvec(self.K, symmetric=True)  # K is symmetric (see the classes)
        n = self.K.shape[0]
        self.set_state(*(np.zeros(n) for _ in range(4)), t=0.0)

    def internal_force(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """C v + K x with C = C_extra + beta K: K (x + beta v) + C_extra v."""
        return self._force(x + self.rayleigh_beta * v, v)

    def _force(self, z: np.ndarray, v: np.ndarray) -> np.ndarray:
        """K z + C_extra v."""
        out = self._K_mv @ z
        _scatter_add(out, self._c_rows, self._c_sub @ v)
        return out

    def set_state(self, x, v, a, f, t: float) -> None:
        """Set displacement, velocity, acceleration and load at time ``t`` (copies)."""
        self.x, self.v, self.a, self.f = (np.array(q, dtype=float) for q in (x, v, a, f))
        self.t = float(t)

    def state(self) -> np.ndarray:
        """[t, x, v, a, f] as one array."""
        return np.concatenate([[self.t], self.x, self.v, self.a, self.f])

    def restore(self, state: np.ndarray) -> None:
        """Inverse of :meth:`state`."""
        self.set_state(*np.split(np.asarray(state[1:], float), 4), t=state[0])

    def _check(self) -> None:
        check_finite(self.x, self.t, self.name, "x", self.limit)


class HHTAlpha(LinearIntegrator):
    """HHT-alpha integrator (see module docstring); ``step(f_next)`` advances by ``dt``.

    Parameters
    ----------
    M, C, K : sparse (n, n)
        Mass [kg], damping [N s/m] and stiffness [N/m], symmetric, M + K positive definite.
    dt : float
        Time step [s].
    alpha, beta, gamma : float
        HHT parameters; beta and gamma default to (1 - alpha)^2 / 4 and 1/2 - alpha.
    rayleigh_beta : float
        Extra stiffness-proportional damping [s]: total damping C + rayleigh_beta K.
    ordering : array or None
        Fill-reducing permutation of the effective matrix (:func:`factorize`), e.g. that of a
        factorisation of K, whose pattern it shares; None: METIS's.
    background : bool
        Factorise the effective matrix in a background thread, waited for at the first step.
    """

    def __init__(self, M, C, K, dt: float, alpha: float = -0.05, beta: float | None = None,
                 gamma: float | None = None, *, rayleigh_beta: float = 0.0, name: str = "hht",
                 limit: float = np.inf, ordering: np.ndarray | None = None,
                 background: bool = False):
        super().__init__(C, K, dt, rayleigh_beta, name, limit)
        if not -1.0 / 3.0 <= alpha <= 0.0:
            raise ValueError(f"alpha must be in [-1/3, 0], got {alpha!r}")
        self.alpha = float(alpha)
        self.beta = (1.0 - alpha) ** 2 / 4.0 if beta is None else float(beta)
        self.gamma = 0.5 - alpha if gamma is None else float(gamma)
        self.M = sp.csr_matrix(M)
        c1 = (1.0 + alpha) * self.gamma * self.dt
        k1 = (1.0 + alpha) * self.beta * self.dt ** 2
        effective = self.M + c1 * (self.C + self.rayleigh_beta * self.K) + k1 * self.K
        args = (effective.tocsr(), ordering)
        self.solve = _Pending(factorize, *args) if background else factorize(*args)

    def consistent_acceleration(self) -> None:
        """a = M^-1 (f - C v - K x) (factorises M once; for small systems and tests)."""
        self.a = factorize(self.M)(self.f - self.internal_force(self.x, self.v))

    def set_load(self, f: np.ndarray) -> None:
        """Replace the load at the current time (inputs changed at a macro-step boundary)."""
        self.f = np.array(f, dtype=float)

    def step(self, f_next: np.ndarray) -> None:
        """Advance from t to t + dt with the load ``f_next`` at t + dt."""
        al, dt = self.alpha, self.dt
        x_pred = self.x + dt * self.v + (0.5 - self.beta) * dt ** 2 * self.a
        v_pred = self.v + (1.0 - self.gamma) * dt * self.a
        # C v + K x is linear: one product for both of its evaluations
        rhs = ((1.0 + al) * f_next - al * self.f
               - self.internal_force((1.0 + al) * x_pred - al * self.x,
                                     (1.0 + al) * v_pred - al * self.v))
        a_next = self.solve(rhs)
        self.x = x_pred + self.beta * dt ** 2 * a_next
        self.v = v_pred + self.gamma * dt * a_next
        self.a, self.f = a_next, np.array(f_next, dtype=float)
        self.t += dt
        self._check()
